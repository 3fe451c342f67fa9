"""Evaluation separate from training: N episodes per task in the JAX env."""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from ate_jax.networks import Networks, Params
from ate_jax.rollout import Batch, rollout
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
    returns = per_task(batch.rewards.sum(axis=1))
    return EvalResult(
        return_mean=returns.mean(axis=1),
        return_std=returns.std(axis=1),
        success=per_task(batch.success.any(axis=1).astype(jnp.float32)).mean(axis=1),
        episode_length=per_task(batch.valid.sum(axis=1)).mean(axis=1),
    )


def make_evaluate(networks: Networks, env: Env, episodes_per_task: int):
    """A jittable `evaluate(params, key, deterministic) -> (EvalResult, Batch)`.

    deterministic (a bool, may be traced: one compile serves both modes):
    encoder mean and policy mean action; otherwise latent and actions are
    sampled as in training.
    """
    batched = compose(env, episodes_per_task)

    def evaluate(params: Params, key: jax.Array, deterministic) -> tuple[EvalResult, Batch]:
        sample = jnp.logical_not(deterministic)
        batch = rollout(networks, params, batched, key, sample_latent=sample, sample_action=sample)
        return summarise(batch, env.tasks.n_tasks), batch

    return evaluate
