"""Exploration measures of a task-major batch on a planar env (`envs.base.PlanarGoals`).

Per task: how close the episodes came to their own goal, and how much of the arena they covered, in this
batch and since training began (the cells visited so far are kept in the train state).
First discovery (the first iteration with a success) is read from the logged per-task success.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.base import PlanarGoals

CELL = 0.25  # side of a coverage cell


def n_cells_per_side(env: PlanarGoals) -> int:
    lo, hi = env.coverage_arena
    return int(round((hi - lo) / CELL))


def closest_goal_distance(env: PlanarGoals, obs: jax.Array, valid: jax.Array, task_id: jax.Array) -> jax.Array:
    """[E, T, O], [E, T], [E] -> [E]: each episode's least distance to its task's goal over the positions it observed."""
    distance = jnp.linalg.norm(env.position(obs) - env.goals[task_id][:, None], axis=-1)
    return jnp.where(valid > 0, distance, jnp.inf).min(axis=1)


def visited_cells(env: PlanarGoals, obs: jax.Array, valid: jax.Array) -> jax.Array:
    """[E, T, O], [E, T] -> [E, C*C] bool: the arena cells each episode's observed positions fell in
    (positions outside the arena count for none)."""
    lo, _ = env.coverage_arena
    side = n_cells_per_side(env)
    cell = jnp.floor((env.position(obs) - lo) / CELL).astype(jnp.int32)  # [E, T, 2]
    inside = jnp.all((cell >= 0) & (cell < side), axis=-1) & (valid > 0)
    index = jnp.where(inside, cell[..., 0] * side + cell[..., 1], side * side)  # outside -> a spill slot
    hits = jax.vmap(lambda i: jnp.zeros(side * side + 1, bool).at[i].set(True))(index)
    return hits[:, :-1]


def n_cells(env) -> int:
    """Coverage cells of the arena on a planar env; on any other one placeholder cell, never visited (a
    checkpoint holds no empty arrays)."""
    return n_cells_per_side(env) ** 2 if isinstance(env, PlanarGoals) else 1


def task_cells(env, obs: jax.Array, valid: jax.Array, n_tasks: int) -> jax.Array:
    """[E, T, O], [E, T] (task-major) -> [K, n_cells(env)] bool: the cells any episode of each task visited."""
    if not isinstance(env, PlanarGoals):
        return jnp.zeros((n_tasks, 1), bool)
    return visited_cells(env, obs, valid).reshape(n_tasks, -1, n_cells(env)).any(axis=1)


def with_cumulative_coverage(env, metrics: dict[str, jax.Array], visited: jax.Array) -> dict[str, jax.Array]:
    """The batch's exploration metrics plus `coverage_so_far` [K]: the fraction of the arena each task's
    episodes have visited since training began (`visited`: TrainState.visited). Unchanged off planar envs."""
    if not isinstance(env, PlanarGoals):
        return metrics
    return {**metrics, "coverage_so_far": visited.mean(axis=-1)}


def exploration_metrics(
    env, obs: jax.Array, valid: jax.Array, task_id: jax.Array, n_tasks: int
) -> dict[str, jax.Array]:
    """Per task [K]: mean closest distance to the goal and the fraction of arena cells this batch visited.
    Empty for an env that is not planar (Meta-World), so its metrics keep their shape."""
    if not isinstance(env, PlanarGoals):
        return {}
    per_task = lambda x: x.reshape((n_tasks, -1) + x.shape[1:])
    closest = per_task(closest_goal_distance(env, obs, valid, task_id)).mean(axis=1)
    coverage = task_cells(env, obs, valid, n_tasks).mean(axis=-1)
    return {"closest_goal_distance": closest, "coverage": coverage}
