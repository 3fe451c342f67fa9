"""Episode limit, auto-reset and the (task x env) batch, each written once.

`compose(env, episodes_per_task)` is the one place an environment is batched:
AutoReset(EpisodeLimit(env)) vmapped over a flat axis of
n_tasks * episodes_per_task instances, task-major, so every batch holds the
same number of episodes of each task.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from envs import base
from envs.base import BatchesItself, Env, EnvState, TaskSet


@dataclass(frozen=True)
class Wrapper:
    env: Env

    @property
    def tasks(self) -> TaskSet:
        return self.env.tasks

    @property
    def obs_size(self) -> int:
        return self.env.obs_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    @property
    def max_episode_steps(self) -> int:
        return self.env.max_episode_steps

    @property
    def unwrapped(self) -> Env:
        return getattr(self.env, "unwrapped", self.env)

    def reset(self, key: jax.Array, task_id: jax.Array) -> EnvState:
        return self.env.reset(key, task_id)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        return self.env.step(state, action)


@dataclass(frozen=True)
class EpisodeLimit(Wrapper):
    """Sets `truncated` once `steps` reaches `max_steps` without termination."""

    max_steps: int = 0

    @property
    def max_episode_steps(self) -> int:
        return self.max_steps

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        state = self.env.step(state, action)
        return state.replace(truncated=(state.steps >= self.max_steps) & ~state.terminated)


@struct.dataclass
class ResetCache:
    """The inner simulator state plus the state it was reset to."""

    current: Any
    first_sim: Any
    first_obs: jax.Array


@dataclass(frozen=True)
class AutoReset(Wrapper):
    """On `done`, returns to the cached reset state (no reset call per step).

    The returned state keeps the step's reward / terminated / truncated /
    success / metrics, so the transition that ended the episode is reported as usual;
    its obs, sim and steps are those of the fresh episode.
    """

    def reset(self, key: jax.Array, task_id: jax.Array) -> EnvState:
        state = self.env.reset(key, task_id)
        cache = ResetCache(state.sim, state.sim, state.obs)
        return state.replace(sim=cache)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        cache: ResetCache = state.sim
        inner = self.env.step(state.replace(sim=cache.current), action)
        done = inner.done
        pick = lambda fresh, cur: jax.tree.map(lambda f, c: jnp.where(done, f, c), fresh, cur)
        return inner.replace(
            sim=cache.replace(current=pick(cache.first_sim, inner.sim)),
            obs=pick(cache.first_obs, inner.obs),
            steps=jnp.where(done, 0, inner.steps),
        )


class TaskMajor:
    """The env layout of a batch that holds `episodes_per_task` envs of each of its `tasks`, task-major."""

    @property
    def n_envs(self) -> int:
        return self.tasks.n_tasks * self.episodes_per_task

    @property
    def task_ids(self) -> jax.Array:
        """[n_envs] int32: 0,0,...,1,1,...; task k owns a contiguous block."""
        return jnp.repeat(jnp.arange(self.tasks.n_tasks, dtype=jnp.int32), self.episodes_per_task)

    @property
    def span(self) -> tuple[int, int]:
        """(first env, envs of the whole batch): the batch is all of it (a part of one narrows this)."""
        return 0, self.n_envs

    def terms(self, state: EnvState) -> dict[str, jax.Array]:
        """The step's diagnostics per task (`envs.base.task_terms`)."""
        return base.task_terms(state.metrics, self)


@dataclass(frozen=True)
class BatchedEnv(TaskMajor):
    """`env` vmapped over n_tasks * episodes_per_task instances, task-major (an `envs.base.BatchedEnv`)."""

    env: Env
    episodes_per_task: int

    @property
    def tasks(self) -> TaskSet:
        return self.env.tasks

    @property
    def max_episode_steps(self) -> int:
        return self.env.max_episode_steps

    @property
    def parts(self) -> tuple["BatchedEnv", ...]:
        """Pieces that step independently and may be rolled out as programs of their own: one here."""
        return (self,)

    def reset(self, key: jax.Array) -> EnvState:
        keys = jax.random.split(key, self.n_envs)
        return jax.vmap(self.env.reset)(keys, self.task_ids)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        return jax.vmap(self.env.step)(state, action)


def compose(env: Env | BatchesItself, episodes_per_task: int, auto_reset: bool = True) -> base.BatchedEnv:
    """The batching used everywhere: AutoReset(EpisodeLimit(env)) over tasks x envs, a `BatchedEnv` here.

    A task set of several scenes (envs.metaworld.multitask) batches each scene
    on its own: it is `BatchesItself` and provides its own `compose`, with the same layout.
    """
    if episodes_per_task < 1:
        raise ValueError(f"episodes_per_task={episodes_per_task}: must be >= 1")
    if isinstance(env, BatchesItself):
        return env.compose(episodes_per_task, auto_reset)
    wrapped: Env = EpisodeLimit(env, env.max_episode_steps)
    if auto_reset:
        wrapped = AutoReset(wrapped)
    return BatchedEnv(wrapped, episodes_per_task)
