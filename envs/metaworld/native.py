"""Native metaworld envs for the same tasks and variations as the MJX ports: the host bridge.

A trained run's task ids (what its encoder sees) map to metaworld MT1 tasks:

* a single task (`push`, ...): task id i is goal variation i (MT1 train task i
  of seed `variation_seed`);
* `mt5`: task id k is catalog.MT5[k]; each episode runs one of its first
  `n_variations` variations (MJX draws one at random, the bridge cycles them).

`native_tasks` lists them in task-id order; `check_reset_obs` holds native reset
observations against the MJX env's before a policy is evaluated natively, so a
run is never scored on envs that differ from those it trained on.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

RESET_OBS_TOL = 1e-3  # abs; envs.metaworld.parity measures < 1e-4 for every port


def make_native_env(metaworld_name: str, variation: int = 0, seed: int = 0):
    """metaworld's own env for `metaworld_name` (e.g. "push-v3") set to MT1 task `variation`.

    The same MT1 tasks (seed `seed`) give the MJX ports their variation table,
    so variation i starts from the same state in both. Not reset yet.
    """
    mt1 = _mt1(metaworld_name, seed)
    env = mt1.train_classes[metaworld_name]()
    env.set_task(mt1.train_tasks[variation])
    return env


@functools.lru_cache(maxsize=None)
def _mt1(metaworld_name: str, seed: int):
    """metaworld's MT1 benchmark (its 50 train tasks), built once per process: it takes most of a second."""
    import metaworld

    from envs.metaworld import compat

    compat.apply()
    return metaworld.MT1(metaworld_name, seed=seed)


@dataclass(frozen=True)
class NativeTask:
    """One (task id, variation) of a trained env, natively. Picklable: worker processes build their own env."""

    task_id: int  # the encoder's task id in the trained env
    name: str  # the trained env's name for that task id (e.g. "push/3", or "push" in mt5)
    metaworld_name: str  # e.g. "push-v3"
    variation: int  # MT1 train task index
    variation_seed: int  # MT1 seed

    def make_env(self):
        return make_native_env(self.metaworld_name, self.variation, self.variation_seed)


class NativeEnvs:
    """One native env per (metaworld name, seed), switched between variations with set_task (as
    metaworld's own task-select wrappers do) rather than rebuilt per episode."""

    def __init__(self):
        self._envs: dict[tuple[str, int], Any] = {}

    def __call__(self, task: NativeTask):
        key = (task.metaworld_name, task.variation_seed)
        if key not in self._envs:
            self._envs[key] = task.make_env()
        else:
            self._envs[key].set_task(_mt1(*key).train_tasks[task.variation])
        return self._envs[key]


def has_native(env_name: str) -> bool:
    from envs.metaworld import catalog

    return env_name == "mt5" or env_name in catalog.TASKS


def check_native(env_name: str) -> None:
    """ValueError unless `env_name` is a Meta-World env (pointmass and navigation have no native backend)."""
    from envs.metaworld import catalog

    if not has_native(env_name):
        raise ValueError(
            f"env {env_name!r} has no native metaworld backend: only mt5 and {', '.join(catalog.TASKS)} do"
        )


def _is_multi_scene(env) -> bool:
    """mt5 (MultiSceneTasks): one scene per task id; otherwise one SawyerEnv whose task ids are variations."""
    from envs.metaworld.multitask import MultiSceneTasks

    return isinstance(env, MultiSceneTasks)


def _scenes(env) -> tuple[Any, ...]:
    return env.scenes if _is_multi_scene(env) else (env,)


def tasks_of(env) -> list[NativeTask]:
    """The native tasks of a built Meta-World env (SawyerEnv or MultiSceneTasks), in task-id order."""
    names = env.tasks.names
    if _is_multi_scene(env):  # mt5: task id = scene, variations drawn per episode
        return [
            NativeTask(k, names[k], s.task.metaworld_name, v, s.variation_seed)
            for k, s in enumerate(env.scenes)
            for v in range(s.n_variations)
        ]
    s = env
    return [NativeTask(v, names[v], s.task.metaworld_name, v, s.variation_seed) for v in range(s.n_variations)]


def native_tasks(env_name: str, env_options: str = "") -> list[NativeTask]:
    """(task id, name, variation, env factory) of each task a run of `env_name` with `env_options`
    (the config's "n_variations=2,variation_seed=0" text) trained on, in task-id order."""
    from envs import registry

    check_native(env_name)
    return tasks_of(registry.make(env_name, **registry.parse_options(env_name, env_options)))


def episode_tasks(tasks: list[NativeTask], task_id: int, episodes: int) -> list[NativeTask]:
    """Which variation each of a task id's episodes runs: its variations in turn."""
    own = [t for t in tasks if t.task_id == task_id]
    return [own[e % len(own)] for e in range(episodes)]


# ---------------------------------------------------------------- reset parity


def native_reset_obs(tasks: list[NativeTask], envs: NativeEnvs | None = None) -> np.ndarray:
    """[n, 39] each task's native observation after reset (through `envs`, as evaluation builds them)."""
    envs = NativeEnvs() if envs is None else envs
    return np.stack([envs(t).reset()[0] for t in tasks])


def mjx_reset_obs(env, tasks: list[NativeTask]) -> np.ndarray:
    """[n, 39] the MJX env's observation after reset for each task's (task id, variation).

    One vmapped reset per scene (one compile each), as envs.metaworld.parity does.
    """
    import jax
    import jax.numpy as jnp

    multi = _is_multi_scene(env)
    out = np.zeros((len(tasks), env.obs_size), np.float32)
    for k, scene in enumerate(_scenes(env)):
        rows = [i for i, t in enumerate(tasks) if not multi or t.task_id == k]
        if not rows:
            continue
        variations = jnp.asarray([tasks[i].variation for i in rows], jnp.int32)
        keys = jax.random.split(jax.random.PRNGKey(0), len(rows))  # reset ignores the key: variations are data
        out[rows] = np.asarray(_batched_reset(scene)(keys, variations).obs)
    return out


@functools.lru_cache(maxsize=16)
def _batched_reset(scene):
    """The jitted vmapped reset of a scene, kept per (equal) scene: a rebuilt env of a reloaded run does not compile again."""
    import jax

    return jax.jit(jax.vmap(scene.reset))


class ResetMismatch(ValueError):
    """Native and MJX reset observations differ: the native envs are not those the run trained on."""


def check_reset_obs(native: np.ndarray, mjx: np.ndarray, tasks: list[NativeTask], tol: float = RESET_OBS_TOL) -> float:
    """The max abs reset obs error over all tasks; ResetMismatch (one line, naming the worst task) above `tol`."""
    err = np.abs(np.asarray(native, np.float64) - np.asarray(mjx, np.float64))
    per_task = err.max(axis=1)
    worst = int(np.argmax(per_task))
    if not per_task[worst] <= tol:  # also catches NaN
        t = tasks[worst]
        raise ResetMismatch(
            f"native reset obs of {t.name} ({t.metaworld_name} variation {t.variation}, seed {t.variation_seed}) differs from "
            f"the MJX env's by {per_task[worst]:.2e} (obs index {int(np.argmax(err[worst]))}) > {tol:g}"
        )
    return float(per_task.max())


# ---------------------------------------------------------------- episodes


class Agent(Protocol):
    """metaworld.evaluation.Agent: batched observations [N, 39] -> actions [N, 4]; reset(mask) starts new episodes."""

    def eval_action(self, observations: np.ndarray) -> np.ndarray: ...

    def reset(self, env_mask: np.ndarray) -> None: ...


@dataclass(frozen=True)
class Episode:
    ret: float  # the sum of rewards over the whole episode (not cut at success: comparable with MJX)
    success: bool  # success at any step: metaworld.evaluation's count (it terminates on the first success)
    length: int
    first_success: int | None  # 1-based step of the first success


def run_episode(env, agent: Agent, max_steps: int | None = None) -> Episode:
    """One episode of `agent` (as a 1-env batch) in a native metaworld env, up to its truncation."""
    obs, _ = env.reset()
    agent.reset(np.ones(1, bool))
    total, first, steps = 0.0, None, 0
    limit = env.max_path_length if max_steps is None else max_steps
    while steps < limit:
        action = np.asarray(agent.eval_action(obs[None]))[0]
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        total += float(reward)
        if first is None and info["success"]:
            first = steps
        if terminated or truncated:
            break
    return Episode(total, first is not None, steps, first)
