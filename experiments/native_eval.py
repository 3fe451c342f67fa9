"""Native metaworld evaluation, host side: one env at a time, over host processes.

A trained policy (`ate_jax.networks`) acting in metaworld's own (MuJoCo C) envs through the bridge
(`envs.metaworld.native`), as `python -m experiments.evaluate --backend native` runs it: the host
policy acts as the MJX rollout does, `PolicyAgent` is its `metaworld.evaluation` Agent, and
`evaluate_native` runs the episodes, in this process or a spawn-context pool of CPU workers, into
the per-task `ate_jax.evaluate.EvalResult`.
"""

from __future__ import annotations

import functools
import multiprocessing
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ate_jax.evaluate import EvalResult, summarise_episodes
from ate_jax.networks import Networks, Params

# ---------------------------------------------------------------- host side: one env at a time (native metaworld)


def make_host_policy(networks: Networks, params: Params, stochastic: bool = False):
    """A jitted `policy(obs [O], task_id, episode_key, step) -> action [A]` as the MJX rollout acts.

    Deterministic (default): encoder mean latent, policy mean action; the key
    and step are ignored. Stochastic: the latent is drawn from `episode_key`
    (once per episode, as in training) and each step's action noise from
    (episode_key, step), so an episode depends only on its own key.
    """
    scale = 1.0 if stochastic else 0.0

    def policy(obs: jax.Array, task_id: jax.Array, episode_key: jax.Array, step: jax.Array) -> jax.Array:
        embedding = networks.embed(params.encoder, task_id)
        latent = embedding.mean + embedding.std * jax.random.normal(episode_key, embedding.mean.shape) * scale
        dist = networks.act(params.policy, obs.astype(jnp.float32), latent)
        return (
            dist.mean + dist.std * jax.random.normal(jax.random.fold_in(episode_key, step + 1), dist.mean.shape) * scale
        )

    return jax.jit(policy)


class PolicyAgent:
    """metaworld.evaluation's Agent around a host policy: slot i of the (vector) env runs task id `task_ids[i]`.

    reset(mask) starts a new episode in the masked slots: step 0 and a fresh
    episode key (the n-th episode of slot i uses fold_in(fold_in(key, i), n)).
    """

    def __init__(self, policy, task_ids, key: jax.Array):
        self._policy = _batched(policy)
        self.task_ids = jnp.asarray(task_ids, jnp.int32)
        n = self.task_ids.shape[0]
        self._slot_keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(n))
        self._episodes = np.zeros(n, np.int64)
        self._steps = np.zeros(n, np.int64)
        self._keys = self._slot_keys

    def reset(self, env_mask) -> None:
        mask = np.asarray(env_mask, bool)
        self._keys = jnp.where(
            jnp.asarray(mask)[:, None],
            jax.vmap(jax.random.fold_in)(self._slot_keys, jnp.asarray(self._episodes)),
            self._keys,
        )
        self._episodes += mask
        self._steps[mask] = 0

    def eval_action(self, observations) -> np.ndarray:
        actions = self._policy(
            jnp.asarray(observations, jnp.float32), self.task_ids, self._keys, jnp.asarray(self._steps)
        )
        self._steps += 1
        return np.asarray(actions, np.float64)


@functools.lru_cache(maxsize=8)
def _batched(policy):
    """One compile of the vmapped policy per host policy, however many agents use it."""
    return jax.jit(jax.vmap(policy))


# ---------------------------------------------------------------- native metaworld evaluation over host processes

_WORKER: dict = {}  # a worker process's host policy, base key and native envs


def episode_key(key: jax.Array, task_id: int, episode: int) -> jax.Array:
    """The key of one native episode: the same whichever worker runs it."""
    return jax.random.fold_in(jax.random.fold_in(key, task_id), episode)


def _init_worker(networks: Networks, params: Params, stochastic: bool, key: np.ndarray, cpu_only: bool) -> None:
    if cpu_only:  # before any jax computation: workers never take the accelerator the parent may hold
        jax.config.update("jax_platforms", "cpu")
    from envs.metaworld.native import NativeEnvs

    _WORKER.clear()
    _WORKER.update(policy=make_host_policy(networks, params, stochastic), key=jnp.asarray(key), envs=NativeEnvs())


def _run_job(job):
    from envs.metaworld.native import run_episode

    task_id, episode, task = job
    agent = PolicyAgent(_WORKER["policy"], [task_id], episode_key(_WORKER["key"], task_id, episode))
    return task_id, episode, run_episode(_WORKER["envs"](task), agent)


def evaluate_native(
    networks: Networks,
    params: Params,
    tasks: list,
    n_tasks: int,
    episodes: int,
    workers: int = 1,
    stochastic: bool = False,
    key: jax.Array | None = None,
    on_episode: Callable[[], None] | None = None,
) -> EvalResult:
    """`episodes` native metaworld episodes per task id (tasks: envs.metaworld.native.tasks_of's list)
    -> per-task EvalResult (numpy). workers > 1: a spawn-context process pool, each
    worker with its own host policy on the CPU; 1: in this process."""
    from envs.metaworld.native import episode_tasks

    jobs = [(k, e, t) for k in range(n_tasks) for e, t in enumerate(episode_tasks(tasks, k, episodes))]
    key = jax.random.PRNGKey(0) if key is None else key
    init_args = (networks, jax.device_get(params), stochastic, np.asarray(jax.device_get(key)))
    out = np.zeros((3, n_tasks, episodes))  # return, success, length
    pool = None
    if workers == 1:
        _init_worker(*init_args, cpu_only=False)
        results = map(_run_job, jobs)
    else:
        pool = multiprocessing.get_context("spawn").Pool(min(workers, len(jobs)), _init_worker, (*init_args, True))
        results = pool.imap_unordered(_run_job, jobs)
    try:
        for task_id, episode, ep in results:
            out[:, task_id, episode] = ep.ret, ep.success, ep.length
            if on_episode is not None:
                on_episode()
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
    return summarise_episodes(out[0], out[1] > 0, out[2])
