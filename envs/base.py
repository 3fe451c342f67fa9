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
    max_episode_steps: int

    def reset(self, key: jax.Array, task_id: jax.Array) -> EnvState: ...

    def step(self, state: EnvState, action: jax.Array) -> EnvState: ...


@runtime_checkable
class PlanarGoals(Protocol):
    """A 2-D task whose position is read from the observation, with one goal per task (PointMass,
    navigation): what the exploration measures (`ate_jax.exploration`) need."""

    goals: jax.Array  # [n_tasks, 2]
    coverage_arena: tuple[float, float]  # the square [lo, hi]^2 whose cells the coverage counts

    def position(self, obs: jax.Array) -> jax.Array: ...  # [..., obs_size] -> [..., 2]
