"""Four-goal PointMass (garage's PointEnv as used by TE-PPO / ATE-PPO).

A point starts at the origin; task k's goal is the k-th of four points at
radius 3. Actions are position deltas clipped to +-action_limit. The episode
terminates when the point is within |action_limit * (1, 1)| of the goal.

Variants (REFERENCE.md):
  paper      sparse reward: only the completion bonus (the paper calls the task sparse)
  reference  dense reward: -distance to goal, plus the completion bonus (garage)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp
from flax import struct

from envs.base import EnvState, TaskSet

VARIANTS = ("paper", "reference")


@struct.dataclass
class PointMassMetrics:
    distance: jax.Array  # [] distance to the goal after the step
    reached: jax.Array  # [] bool


@dataclass(frozen=True)
class PointMass:
    variant: Literal["paper", "reference"] = "paper"
    goal_radius: float = 3.0
    action_limit: float = 0.1
    completion_bonus: float = 10.0
    arena_size: float = 5.0
    max_episode_steps: int = 100

    tasks = TaskSet(("up", "right", "down", "left"))
    obs_size = 3
    action_size = 2

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"pointmass variant {self.variant!r}: expected one of {VARIANTS}")

    @property
    def goals(self) -> jax.Array:
        """[4, 2] goal positions, indexed by task id: (0,3), (3,0), (0,-3), (-3,0)."""
        r = self.goal_radius
        return jnp.array([[0.0, r], [r, 0.0], [0.0, -r], [-r, 0.0]], jnp.float32)

    @property
    def coverage_arena(self) -> tuple[float, float]:
        return (-self.arena_size, self.arena_size)

    @property
    def action_bound(self) -> float:
        return self.action_limit

    def position(self, obs: jax.Array) -> jax.Array:
        return obs[..., :2]

    @property
    def goal_tolerance(self) -> float:
        return math.sqrt(2.0) * self.action_limit

    def _observe(self, point: jax.Array, distance: jax.Array) -> jax.Array:
        return jnp.concatenate([point, distance[None]])

    def reset(self, key: jax.Array, task_id: jax.Array) -> EnvState:
        del key  # the start is deterministic
        point = jnp.zeros(2, jnp.float32)
        distance = jnp.linalg.norm(point - self.goals[task_id])
        return EnvState(
            sim=point,
            obs=self._observe(point, distance),
            reward=jnp.zeros((), jnp.float32),
            terminated=jnp.zeros((), bool),
            truncated=jnp.zeros((), bool),
            success=jnp.zeros((), bool),
            metrics=PointMassMetrics(distance=distance, reached=jnp.zeros((), bool)),
            task_id=jnp.asarray(task_id, jnp.int32),
            steps=jnp.zeros((), jnp.int32),
        )

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        delta = jnp.clip(action, -self.action_limit, self.action_limit)
        point = jnp.clip(state.sim + delta, -self.arena_size, self.arena_size)
        distance = jnp.linalg.norm(point - self.goals[state.task_id])
        reached = distance < self.goal_tolerance
        bonus = jnp.where(reached, self.completion_bonus, 0.0)
        reward = bonus - distance if self.variant == "reference" else bonus
        return state.replace(
            sim=point,
            obs=self._observe(point, distance),
            reward=reward.astype(jnp.float32),
            terminated=reached,
            success=reached,
            metrics=PointMassMetrics(distance=distance, reached=reached),
            steps=state.steps + 1,
        )
