"""Evaluation separate from training: N episodes per task in the JAX env.

`summarise_episodes` also summarises episodes run elsewhere (a host-side simulator, one env at a time).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import struct

from ate_jax.networks import Networks, Params
from ate_jax.programs import compiling_in_order, launch_as_compiled
from ate_jax.rollout import Batch, concatenate, rollout
from envs.base import BatchPart, Env
from envs.wrappers import compose


@struct.dataclass
class EvalResult:
    return_mean: jax.Array  # [K] mean episode return per task
    return_std: jax.Array  # [K]
    success: jax.Array  # [K] fraction of episodes with success at any step
    episode_length: jax.Array  # [K]


def summarise(batch: Batch, n_tasks: int) -> EvalResult:
    per_task = lambda x: x.reshape(n_tasks, -1)
    return summarise_episodes(
        per_task(batch.rewards.sum(axis=1)), per_task(batch.success.any(axis=1)), per_task(batch.valid.sum(axis=1))
    )


def summarise_episodes(returns, success, lengths) -> EvalResult:
    """[K, E] per-episode return, success flag and length (jax or numpy arrays) -> per-task EvalResult."""
    return EvalResult(
        return_mean=returns.mean(axis=1),
        return_std=returns.std(axis=1),
        success=success.astype(returns.dtype).mean(axis=1),
        episode_length=lengths.mean(axis=1),
    )


def evaluation_rollout(
    networks: Networks, batched: BatchPart, params: Params, key: jax.Array, deterministic, members: bool = False
) -> Batch:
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
    each part's rollout is a program of its own, the parts compile as `ate_jax.programs.compiling_in_order`
    does on the first call with new argument shapes, each launched once it has compiled (`launch_as_compiled`),
    and run in turn (as split chunks); the result is the one program's."""
    parts = compose(env, episodes_per_task).parts
    if len(parts) == 1:
        return jax.jit(make_evaluate(networks, env, episodes_per_task, members))
    rollouts = [jax.jit(functools.partial(evaluation_rollout, networks, part, members=members)) for part in parts]
    summary = jax.jit(_summary(members), static_argnums=1)
    compiled: dict = {}  # the parts' compiled rollouts, by the arguments' shapes, dtypes and shardings

    def evaluate(params: Params, key: jax.Array, deterministic) -> tuple[EvalResult, Batch]:
        args = (params, key, jnp.asarray(deterministic))  # compiled programs take arrays, not Python bools
        signature = (
            tuple((x.shape, x.dtype, getattr(x, "sharding", None)) for x in jax.tree.leaves(args)),
            jax.tree.structure(args),
        )
        if signature not in compiled:
            compiled[signature], _ = compiling_in_order(
                [(str(i), lambda done, r=r: r.lower(*args)) for i, r in enumerate(rollouts)]
            )
        batches = launch_as_compiled(compiled[signature], lambda i, program: program(*args))
        batch = concatenate(batches, axis=int(members))
        return summary(batch, env.tasks.n_tasks), batch

    return evaluate
