"""Several Meta-World scenes as one task set (MT5): one vmapped sub-batch per model, task-major.

Scenes with different models cannot share one instance under `vmap`, so the
batch holds one vmapped sub-batch per physics model and concatenates their
outputs. Consecutive tasks with the same collision plan (window-open and
window-close: one XML, one plan) share a sub-batch through
`sawyer.SharedModelScenes`, so MT5 steps four physics batches, not five. Task
k's episodes are block k of the batch, as `envs.wrappers.BatchedEnv` lays them
out for single-scene envs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import jax
import jax.numpy as jnp
from flax import struct

from envs.base import Env, EnvState, TaskSet, concatenate_terms, task_terms
from envs.metaworld.catalog import (
    PHYSICS_BATCHES,
)  # which consecutive tasks share a physics batch: same plan, same XML, none
from envs.metaworld.sawyer import MAX_PATH_LENGTH, SawyerEnv, SharedModelScenes
from envs.metaworld.scene import union_plan
from envs.wrappers import AutoReset, EpisodeLimit, TaskMajor


def _by_member(x: jax.Array, envs: int) -> jax.Array:
    """[M * envs, ..] -> [M, envs, ..]."""
    return x.reshape((x.shape[0] // envs, envs) + x.shape[1:])


def _flat(x: jax.Array) -> jax.Array:
    """[M, E, ..] -> [M * E, ..]."""
    return x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:])


@struct.dataclass
class SceneBatchState:
    """One batched EnvState per physics batch; the fields the trainer reads are concatenated views.

    A sweep's rollout steps every member's envs as one batch (`ate_jax.rollout`: [M, E] flattened to M x E,
    member by member), so each part's leaves hold M x `sizes[i]` envs, and a view joins the parts member by
    member: member 0's envs of every part, then member 1's (without members, M = 1: the parts one after another)."""

    parts: tuple[EnvState, ...]
    sizes: tuple[int, ...] = struct.field(pytree_node=False, default=())  # each part's envs per member

    def join(self, xs: list[jax.Array]) -> jax.Array:
        """The parts' [M * sizes[i], ..] leaves as the batch's [M * sum(sizes), ..], member by member."""
        return _flat(jnp.concatenate([_by_member(x, n) for x, n in zip(xs, self.sizes)], axis=1))

    def _cat(self, name: str) -> jax.Array:
        return self.join([getattr(p, name) for p in self.parts])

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
class SceneBatch(TaskMajor):
    """The batched form of `MultiSceneTasks` (same interface as wrappers.BatchedEnv)."""

    scenes: tuple[Env, ...]  # one per physics batch: AutoReset(EpisodeLimit(SawyerEnv or SharedModelScenes))
    members: tuple[tuple[int, ...], ...]  # the task indices each physics batch steps, consecutive
    n_variations: tuple[int, ...]  # per task
    tasks: TaskSet
    episodes_per_task: int
    max_episode_steps: int

    @property
    def parts(self) -> tuple["SceneBatchPart", ...]:
        """One per physics batch: each steps on its own, so each may be rolled out, and compiled, as a
        program of its own (`ate_jax.programs`: MT5's four scene programs compile in parallel)."""
        return tuple(SceneBatchPart(self, b) for b in range(len(self.scenes)))

    def part_sizes(self) -> tuple[int, ...]:
        return tuple(len(tasks) * self.episodes_per_task for tasks in self.members)

    def reset_part(self, key: jax.Array, b: int) -> EnvState:
        """Physics batch b's share of `reset(key)`, computed from the whole batch's key."""
        keys = jax.random.split(key, self.tasks.n_tasks)
        ids, reset_keys, offset = [], [], 0
        for t in self.members[b]:  # each task's keys as when every task had its own batch
            k_var, k_reset = jax.random.split(keys[t])
            # the scene's "task id" is its variation, after those of the batch's earlier tasks
            ids.append(offset + jax.random.randint(k_var, (self.episodes_per_task,), 0, self.n_variations[t]))
            reset_keys.append(jax.random.split(k_reset, self.episodes_per_task))
            offset += self.n_variations[t]
        return jax.vmap(self.scenes[b].reset)(jnp.concatenate(reset_keys), jnp.concatenate(ids))

    def group(self, first: int, stop: int) -> "SceneBatchGroup":
        """Physics batches first .. stop - 1 stepped together, as one part (`ate_jax.programs`' groups)."""
        return SceneBatchGroup(self, first, stop)

    def reset(self, key: jax.Array) -> SceneBatchState:
        return self.group(0, len(self.scenes)).reset(key)

    def step(self, state: SceneBatchState, action: jax.Array) -> SceneBatchState:
        return self.group(0, len(self.scenes)).step(state, action)

    def terms(self, state: SceneBatchState) -> dict[str, jax.Array]:
        return self.group(0, len(self.scenes)).terms(state)


class _OfBatch:
    """What a part of a SceneBatch (`batch`) shares with the whole: the task set and the episode length."""

    batch: SceneBatch

    @property
    def tasks(self) -> TaskSet:
        return self.batch.tasks

    @property
    def max_episode_steps(self) -> int:
        return self.batch.max_episode_steps


@dataclass(frozen=True)
class SceneBatchGroup(_OfBatch):
    """Consecutive physics batches `first .. stop - 1` of a SceneBatch with the BatchPart interface: one
    step steps each of them, so a rollout scans them together (where command buffers are scheduled
    concurrently, XLA may run their steps at once); its envs are the slice of the whole batch that its
    parts' slices make, and each part resets from the whole batch's key, as on its own."""

    batch: SceneBatch
    first: int
    stop: int

    @property
    def parts(self) -> tuple["SceneBatchPart", ...]:
        return self.batch.parts[self.first : self.stop]

    @property
    def n_envs(self) -> int:
        return sum(p.n_envs for p in self.parts)

    @property
    def span(self) -> tuple[int, int]:
        return self.parts[0].span

    @property
    def label(self) -> str:
        return "+".join(p.label for p in self.parts)

    @property
    def task_ids(self) -> jax.Array:
        return jnp.concatenate([p.task_ids for p in self.parts])

    def reset(self, key: jax.Array) -> SceneBatchState:
        return SceneBatchState(tuple(p.reset(key) for p in self.parts), tuple(p.n_envs for p in self.parts))

    def step(self, state: SceneBatchState, action: jax.Array) -> SceneBatchState:
        """`action` [M * n_envs, ..], member by member (M = 1 without a sweep's members)."""
        by_member, first = _by_member(action, self.n_envs), [p.span[0] - self.span[0] for p in self.parts]
        steps = [p.step(s, _flat(by_member[:, a : a + p.n_envs])) for p, s, a in zip(self.parts, state.parts, first)]
        return state.replace(parts=tuple(steps))

    def terms(self, state: SceneBatchState) -> dict[str, jax.Array]:
        per_member = lambda tree, n: jax.tree.map(lambda x: _by_member(x, n), tree)
        terms = [per_member(p.terms(s), p.n_envs) for p, s in zip(self.parts, state.parts)]
        like = [_by_member(s.reward, p.n_envs) for p, s in zip(self.parts, state.parts)]
        return jax.tree.map(_flat, concatenate_terms(terms, like, axis=1))


@dataclass(frozen=True)
class SceneBatchPart(_OfBatch):
    """Physics batch `index` of a SceneBatch, with the BatchedEnv interface: its envs are the slice
    `span[0] : span[0] + n_envs` of the whole batch, and it resets from the whole batch's key, so a
    rollout of every part, concatenated, is the rollout of the whole batch (`ate_jax.rollout`)."""

    batch: SceneBatch
    index: int

    @property
    def n_envs(self) -> int:
        return self.batch.part_sizes()[self.index]

    @property
    def span(self) -> tuple[int, int]:
        return sum(self.batch.part_sizes()[: self.index]), self.batch.n_envs

    @property
    def label(self) -> str:
        """Its tasks' names, e.g. `window-open+window-close`."""
        return "+".join(self.tasks.names[t] for t in self.batch.members[self.index])

    @property
    def task_ids(self) -> jax.Array:
        return jnp.repeat(jnp.asarray(self.batch.members[self.index], jnp.int32), self.batch.episodes_per_task)

    def reset(self, key: jax.Array) -> EnvState:
        return self.batch.reset_part(key, self.index)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        return jax.vmap(self.batch.scenes[self.index].step)(state, action)

    def terms(self, state: EnvState) -> dict[str, jax.Array]:
        return task_terms(state.metrics, self)


def physics_batches(scenes: tuple[SawyerEnv, ...], mode: str = "plan") -> tuple[tuple[int, ...], ...]:
    """Runs of consecutive tasks that share one physics batch: with the same collision plan (`plan`),
    on the same XML under the union of their plans (`scene`), or one task per batch (`task`)."""
    if mode not in PHYSICS_BATCHES:
        raise ValueError(f"physics_batches={mode!r}: expected one of {', '.join(PHYSICS_BATCHES)}")
    if mode == "task":
        return tuple((i,) for i in range(len(scenes)))
    key = {"plan": lambda s: s.task.plan, "scene": lambda s: s.task.plan.xml}[mode]
    runs: list[list[int]] = []
    for i, scene in enumerate(scenes):
        if runs and key(scenes[runs[-1][0]]) == key(scene):
            runs[-1].append(i)
        else:
            runs.append([i])
    return tuple(tuple(r) for r in runs)


def shared_batch(members: tuple[SawyerEnv, ...]) -> SharedModelScenes:
    """The members on one model: under the union of their plans where those differ (`scene` mode)."""
    plan = union_plan(m.task.plan for m in members)
    return SharedModelScenes.of(dataclasses.replace(m, task=dataclasses.replace(m.task, plan=plan)) for m in members)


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
    action_bound: ClassVar[float] = 1.0
    physics_batches: str = "plan"  # which consecutive tasks share a physics batch (PHYSICS_BATCHES)

    def __post_init__(self):
        physics_batches(self.scenes, self.physics_batches)  # a bad mode fails here, before anything is traced

    @property
    def tasks(self) -> TaskSet:
        return TaskSet(tuple(s.task.name for s in self.scenes))

    def compose(self, episodes_per_task: int, auto_reset: bool = True) -> SceneBatch:
        members = physics_batches(self.scenes, self.physics_batches)
        wrapped = []
        for tasks in members:
            scene = self.scenes[tasks[0]] if len(tasks) == 1 else shared_batch(tuple(self.scenes[t] for t in tasks))
            env: Env = EpisodeLimit(scene, self.max_episode_steps)
            wrapped.append(AutoReset(env) if auto_reset else env)
        n_variations = tuple(s.n_variations for s in self.scenes)
        return SceneBatch(
            tuple(wrapped),
            members,
            n_variations,
            self.tasks,
            episodes_per_task,
            self.max_episode_steps,
        )
