"""The environment contract shared by every env family.

An environment is a pair of pure functions over an `EnvState` pytree. Task
identity is data (an integer indexing arrays of goals), so a batch of tasks is
one `vmap`, never a Python loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import jax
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
