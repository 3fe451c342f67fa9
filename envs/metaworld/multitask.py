"""Several Meta-World scenes as one task set (MT5): each scene batched on its own, task-major.

Scenes have different models, so one instance cannot switch scenes under
`vmap`; instead the batch holds one vmapped sub-batch per scene and
concatenates their outputs. Task k's episodes are block k of the batch, as
`envs.wrappers.BatchedEnv` lays them out for single-scene envs.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from envs.base import Env, EnvState, TaskSet
from envs.metaworld.sawyer import MAX_PATH_LENGTH, SawyerEnv
from envs.wrappers import AutoReset, EpisodeLimit


@struct.dataclass
class SceneBatchState:
    """One batched EnvState per scene; the fields the trainer reads are concatenated views."""

    parts: tuple[EnvState, ...]

    def _cat(self, name: str) -> jax.Array:
        return jnp.concatenate([getattr(p, name) for p in self.parts], axis=0)

    @property
    def obs(self) -> jax.Array:
        return self._cat("obs")

    @property
    def reward(self) -> jax.Array:
        return self._cat("reward")

    @property
    def terminated(self) -> jax.Array:
        return self._cat("terminated")

    @property
    def truncated(self) -> jax.Array:
        return self._cat("truncated")

    @property
    def success(self) -> jax.Array:
        return self._cat("success")


@dataclass(frozen=True)
class SceneBatch:
    """The batched form of `MultiSceneTasks` (same interface as wrappers.BatchedEnv)."""

    scenes: tuple[Env, ...]  # each AutoReset(EpisodeLimit(SawyerEnv))
    n_variations: tuple[int, ...]
    tasks: TaskSet
    episodes_per_task: int
    max_episode_steps: int

    @property
    def n_envs(self) -> int:
        return len(self.scenes) * self.episodes_per_task

    @property
    def task_ids(self) -> jax.Array:
        return jnp.repeat(jnp.arange(len(self.scenes), dtype=jnp.int32), self.episodes_per_task)

    def reset(self, key: jax.Array) -> SceneBatchState:
        parts = []
        for scene, n_var, k in zip(self.scenes, self.n_variations, jax.random.split(key, len(self.scenes))):
            k_var, k_reset = jax.random.split(k)
            variation = jax.random.randint(k_var, (self.episodes_per_task,), 0, n_var)  # the scene's "task id" is its variation
            parts.append(jax.vmap(scene.reset)(jax.random.split(k_reset, self.episodes_per_task), variation))
        return SceneBatchState(tuple(parts))

    def step(self, state: SceneBatchState, action: jax.Array) -> SceneBatchState:
        actions = action.reshape(len(self.scenes), self.episodes_per_task, -1)
        return SceneBatchState(tuple(jax.vmap(s.step)(p, a) for s, p, a in zip(self.scenes, state.parts, actions)))


@dataclass(frozen=True)
class MultiSceneTasks:
    """A task set of Sawyer tasks, one scene each; each episode draws one of its task's variations.

    Not a single-instance Env (scenes differ): it is batched by `compose`,
    which `envs.wrappers.compose` calls.
    """

    scenes: tuple[SawyerEnv, ...]
    max_episode_steps: int = MAX_PATH_LENGTH
    obs_size: int = 39
    action_size: int = 4

    @property
    def tasks(self) -> TaskSet:
        return TaskSet(tuple(s.task.name for s in self.scenes))

    def compose(self, episodes_per_task: int, auto_reset: bool = True) -> SceneBatch:
        wrapped = []
        for scene in self.scenes:
            env: Env = EpisodeLimit(scene, self.max_episode_steps)
            wrapped.append(AutoReset(env) if auto_reset else env)
        return SceneBatch(tuple(wrapped), tuple(s.n_variations for s in self.scenes), self.tasks, episodes_per_task, self.max_episode_steps)
