"""Evaluation separate from training: N episodes per task in the JAX env."""
from __future__ import annotations

import functools
import multiprocessing
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from ate_jax.networks import Networks, Params
from ate_jax.programs import compile_in_order
from ate_jax.rollout import Batch, concatenate, rollout
from envs.base import Env
from envs.wrappers import compose


@struct.dataclass
class EvalResult:
    return_mean: jax.Array  # [K] mean episode return per task
    return_std: jax.Array  # [K]
    success: jax.Array  # [K] fraction of episodes with success at any step
    episode_length: jax.Array  # [K]


def summarise(batch: Batch, n_tasks: int) -> EvalResult:
    per_task = lambda x: x.reshape(n_tasks, -1)
    return summarise_episodes(per_task(batch.rewards.sum(axis=1)), per_task(batch.success.any(axis=1)), per_task(batch.valid.sum(axis=1)))


def summarise_episodes(returns, success, lengths) -> EvalResult:
    """[K, E] per-episode return, success flag and length (jax or numpy arrays) -> per-task EvalResult."""
    return EvalResult(
        return_mean=returns.mean(axis=1),
        return_std=returns.std(axis=1),
        success=success.astype(returns.dtype).mean(axis=1),
        episode_length=lengths.mean(axis=1),
    )


def evaluation_rollout(networks: Networks, batched, params: Params, key: jax.Array, deterministic, members: bool = False) -> Batch:
    """One episode per slot of `batched` (a composed batch, or one of its parts); deterministic (a
    bool, may be traced: one compile serves both modes): encoder mean and policy mean action;
    otherwise latent and actions are sampled as in training. `members`: as `rollout`'s (a leading
    members axis of params, key and the Batch; the env steps every member's episodes as one batch)."""
    sample = jnp.logical_not(deterministic)
    return rollout(networks, params, batched, key, sample_latent=sample, sample_action=sample, members=members)


def _summary(members: bool):
    return jax.vmap(summarise, in_axes=(0, None)) if members else summarise


def make_evaluate(networks: Networks, env: Env, episodes_per_task: int, members: bool = False):
    """A jittable `evaluate(params, key, deterministic) -> (EvalResult, Batch)` (`evaluation_rollout`);
    `members`: equal to `jax.vmap` of it over params and key, with the env traced once, unbatched."""
    batched = compose(env, episodes_per_task)

    def evaluate(params: Params, key: jax.Array, deterministic) -> tuple[EvalResult, Batch]:
        batch = evaluation_rollout(networks, batched, params, key, deterministic, members)
        return _summary(members)(batch, env.tasks.n_tasks), batch

    return evaluate


def evaluate_program(networks: Networks, env: Env, episodes_per_task: int, members: bool = False):
    """`make_evaluate` compiled: `evaluate(params, key, deterministic)`, over a leading members
    axis of params and keys where `members` (as `jax.vmap` of it, the env traced once). Where the batch has several parts (MT5's physics batches),
    each part's rollout is a program of its own, the parts compile as `ate_jax.programs.compile_in_order`
    does on the first call with new argument shapes, and run in turn (as split chunks); the result is the one program's."""
    parts = compose(env, episodes_per_task).parts
    if len(parts) == 1:
        return jax.jit(make_evaluate(networks, env, episodes_per_task, members))
    rollouts = [jax.jit(functools.partial(evaluation_rollout, networks, part, members=members)) for part in parts]
    summary = jax.jit(_summary(members), static_argnums=1)
    compiled: dict = {}  # the parts' compiled rollouts, by the arguments' shapes, dtypes and shardings

    def evaluate(params: Params, key: jax.Array, deterministic) -> tuple[EvalResult, Batch]:
        args = (params, key, jnp.asarray(deterministic))  # compiled programs take arrays, not Python bools
        signature = tuple((x.shape, x.dtype, getattr(x, "sharding", None)) for x in jax.tree.leaves(args)), jax.tree.structure(args)
        if signature not in compiled:
            compiled[signature], _ = compile_in_order([(str(i), lambda done, r=r: r.lower(*args)) for i, r in enumerate(rollouts)])
        batch = concatenate([program(*args) for program in compiled[signature]], axis=int(members))
        return summary(batch, env.tasks.n_tasks), batch

    return evaluate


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
        return dist.mean + dist.std * jax.random.normal(jax.random.fold_in(episode_key, step + 1), dist.mean.shape) * scale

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
            jnp.asarray(mask)[:, None], jax.vmap(jax.random.fold_in)(self._slot_keys, jnp.asarray(self._episodes)), self._keys
        )
        self._episodes += mask
        self._steps[mask] = 0

    def eval_action(self, observations) -> np.ndarray:
        actions = self._policy(jnp.asarray(observations, jnp.float32), self.task_ids, self._keys, jnp.asarray(self._steps))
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
