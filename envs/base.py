"""The environment contract shared by every env family.

An environment is a pair of pure functions over an `EnvState` pytree. Task
identity is data (an integer indexing arrays of goals), so a batch of tasks is
one `vmap`, never a Python loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, Sequence, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@struct.dataclass
class EnvState:
    """State of one environment instance after a reset or a step.

    `terminated` (goal reached, failure) and `truncated` (time limit) are kept
    apart; `done = terminated | truncated`.
    """

    sim: Any  # family-specific simulator state (positions, MJX data, ...)
    obs: jax.Array  # [obs_size] observation after the reset / step
    reward: jax.Array  # [] reward of the last step (0 after reset)
    terminated: jax.Array  # [] bool
    truncated: jax.Array  # [] bool, set by wrappers.EpisodeLimit
    success: jax.Array  # [] bool, the task's success flag at this step
    metrics: Any  # fixed, typed pytree of per-step diagnostics (reward terms, distances)
    task_id: jax.Array  # [] int32
    steps: jax.Array  # [] int32, steps taken in this episode

    @property
    def done(self) -> jax.Array:
        return self.terminated | self.truncated


@dataclass(frozen=True)
class TaskSet:
    """Names of the tasks an env offers; task ids index this tuple."""

    names: tuple[str, ...]

    @property
    def n_tasks(self) -> int:
        return len(self.names)


class Env(Protocol):
    """What `ate_jax` sees of an environment."""

    tasks: TaskSet
    obs_size: int
    action_size: int
    action_bound: float  # each action coordinate acts as if clipped to [-action_bound, action_bound]
    max_episode_steps: int

    def reset(self, key: jax.Array, task_id: jax.Array) -> EnvState: ...

    def step(self, state: EnvState, action: jax.Array) -> EnvState: ...


class BatchState(Protocol):
    """What `ate_jax` reads of a batched env's state: [n_envs] views of the EnvState fields (a batched
    EnvState, or a batch of parts that concatenates its parts' fields)."""

    @property
    def obs(self) -> jax.Array: ...  # [n_envs, obs_size]

    @property
    def reward(self) -> jax.Array: ...  # [n_envs]

    @property
    def terminated(self) -> jax.Array: ...  # [n_envs] bool

    @property
    def truncated(self) -> jax.Array: ...  # [n_envs] bool

    @property
    def success(self) -> jax.Array: ...  # [n_envs] bool


class BatchPart(Protocol):
    """What `ate_jax` rolls out: a batch of envs (task-major, `envs.wrappers.compose`), or one part of
    one. Its envs are the slice `span[0] : span[0] + n_envs` of the whole batch's `span[1]` envs, and it
    resets from the whole batch's key, so the rollouts of a batch's parts, concatenated, are the
    rollout of the whole batch."""

    @property
    def tasks(self) -> TaskSet: ...

    @property
    def max_episode_steps(self) -> int: ...

    @property
    def n_envs(self) -> int: ...

    @property
    def task_ids(self) -> jax.Array: ...  # [n_envs] int32, the task of each env

    @property
    def span(self) -> tuple[int, int]: ...  # (its first env in the whole batch, the whole batch's envs)

    def reset(self, key: jax.Array) -> BatchState: ...  # the key of the whole batch

    def step(self, state: BatchState, action: jax.Array) -> BatchState: ...  # action [n_envs, action_size]

    def terms(self, state: BatchState) -> dict[str, jax.Array]: ...  # `task_terms`: `<term>/<task>` -> [n_envs]


class BatchedEnv(BatchPart, Protocol):
    """What `ate_jax` sees of a batched env (`envs.wrappers.compose`'s result): a BatchPart over the
    whole batch (span (0, n_envs)) that also names its `parts`, the pieces that step independently and
    may be rolled out (and compiled) as programs of their own: `(self,)` for a single-scene batch. The
    observation and action sizes are the unbatched env's (`Env.obs_size`, `Env.action_size`)."""

    @property
    def parts(self) -> tuple[BatchPart, ...]: ...


@runtime_checkable
class BatchesItself(Protocol):
    """A task set that is not one vmappable Env (scenes with different models, e.g. MT5) and so batches
    itself: `envs.wrappers.compose` hands it the batching, with the same task-major layout."""

    def compose(self, episodes_per_task: int, auto_reset: bool = True) -> BatchedEnv: ...


@runtime_checkable
class PlanarGoals(Protocol):
    """A 2-D task whose position is read from the observation, with one goal per task (PointMass,
    navigation): what the exploration measures (`ate_jax.exploration`) need."""

    goals: jax.Array  # [n_tasks, 2]
    coverage_arena: tuple[float, float]  # the square [lo, hi]^2 whose cells the coverage counts

    def position(self, obs: jax.Array) -> jax.Array: ...  # [..., obs_size] -> [..., 2]


def metric_terms(metrics: Any) -> dict[str, jax.Array]:
    """An EnvState's `metrics` as named float terms: each leaf under its pytree path joined by '/'."""
    leaves, _ = jax.tree_util.tree_flatten_with_path(metrics)
    name = lambda path: "/".join(str(getattr(p, "name", getattr(p, "key", getattr(p, "idx", p)))) for p in path)
    return {name(path): jnp.asarray(leaf, jnp.float32) for path, leaf in leaves}


def task_terms(metrics: Any, batch: BatchPart) -> dict[str, jax.Array]:
    """The diagnostics (`metrics`, [n_envs] leaves) of `batch`'s envs as `<term>/<task>` -> [n_envs]:
    every term for every task the batch holds, except that a term under a task's name (a batch of
    tasks with different metrics, `envs.metaworld.sawyer.SharedModelScenes`) is that task's alone. An env
    of another task keeps its value under the key: readers average a task's key over its own envs."""
    with jax.ensure_compile_time_eval():  # the layout is static, also under a trace
        present = [batch.tasks.names[k] for k in np.unique(np.asarray(batch.task_ids))]
    out = {}
    for name, value in metric_terms(metrics).items():
        owner, _, rest = name.partition("/")
        if owner in present and rest:
            out[f"{rest}/{owner}"] = value
        else:
            out.update({f"{name}/{task}": value for task in present})
    return out


def concatenate_terms(terms: Sequence[dict[str, jax.Array]], like: Sequence[jax.Array], axis: int = 0):
    """Several batches' `task_terms` as one batch's: the union of their keys, each zero on the batches
    without it (`like[i]`: an array of batch i's shape)."""
    keys = list(dict.fromkeys(k for t in terms for k in t))
    return {
        k: jnp.concatenate([t[k] if k in t else jnp.zeros(x.shape, jnp.float32) for t, x in zip(terms, like)], axis)
        for k in keys
    }
