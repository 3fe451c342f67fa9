"""2-D navigation with a corridor (Finn et al. 2017, modified as in the paper).

The agent starts at the origin and moves by a velocity action; reward is minus
the L2 distance to the task's goal, (1, 0), (0.6, 1) or (0.6, -1). Near the
start the vertical position is clipped to a corridor, so the upper and lower
goals need the agent to leave the corridor first (x >= corridor_until_x).
The episode terminates within `goal_tolerance` of the goal.

Variants (REFERENCE.md):
  paper      y clipped to +-0.2 in the corridor, velocity = action clipped to +-0.1
  reference  y clipped to +-0.1 in the corridor, velocity = 0.1 * action, clipped to +-0.1
The paper gives the corridor's width, not its length: both variants use the
reference code's x < 0.5.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp
from flax import struct

from envs.base import EnvState, TaskSet

VARIANTS = ("paper", "reference")


@struct.dataclass
class NavigationMetrics:
    distance: jax.Array  # [] distance to the goal after the step
    in_corridor: jax.Array  # [] bool, the y clip applied at this step


@dataclass(frozen=True)
class Navigation:
    variant: Literal["paper", "reference"] = "paper"
    velocity_limit: float = 0.1
    corridor_until_x: float = 0.5
    goal_tolerance: float = 0.01
    max_episode_steps: int = 100

    tasks = TaskSet(("right", "top", "bottom"))
    obs_size = 2
    action_size = 2

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"navigation variant {self.variant!r}: expected one of {VARIANTS}")

    @property
    def goals(self) -> jax.Array:
        """[3, 2] goal positions indexed by task id."""
        return jnp.array([[1.0, 0.0], [0.6, 1.0], [0.6, -1.0]], jnp.float32)

    @property
    def corridor_half_width(self) -> float:
        return 0.2 if self.variant == "paper" else 0.1

    # the goals lie within 1.2 of the start; the coverage counts the square around them
    coverage_arena = (-1.5, 1.5)

    def position(self, obs: jax.Array) -> jax.Array:
        return obs[..., :2]

    @property
    def action_scale(self) -> float:
        return 1.0 if self.variant == "paper" else 0.1

    @property
    def action_bound(self) -> float:
        return self.velocity_limit / self.action_scale

    def reset(self, key: jax.Array, task_id: jax.Array) -> EnvState:
        del key
        point = jnp.zeros(2, jnp.float32)
        distance = jnp.linalg.norm(point - self.goals[task_id])
        return EnvState(
            sim=point,
            obs=point,
            reward=jnp.zeros((), jnp.float32),
            terminated=jnp.zeros((), bool),
            truncated=jnp.zeros((), bool),
            success=jnp.zeros((), bool),
            metrics=NavigationMetrics(distance=distance, in_corridor=jnp.ones((), bool)),
            task_id=jnp.asarray(task_id, jnp.int32),
            steps=jnp.zeros((), jnp.int32),
        )

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        velocity = jnp.clip(self.action_scale * action, -self.velocity_limit, self.velocity_limit)
        point = state.sim + velocity
        in_corridor = point[0] < self.corridor_until_x
        w = self.corridor_half_width
        point = point.at[1].set(jnp.where(in_corridor, jnp.clip(point[1], -w, w), point[1]))
        distance = jnp.linalg.norm(point - self.goals[state.task_id])
        reached = distance < self.goal_tolerance
        return state.replace(
            sim=point,
            obs=point,
            reward=(-distance).astype(jnp.float32),
            terminated=reached,
            success=reached,
            metrics=NavigationMetrics(distance=distance, in_corridor=in_corridor),
            steps=state.steps + 1,
        )
