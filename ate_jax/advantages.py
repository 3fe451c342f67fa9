"""Augmented reward, discounted returns, GAE (reverse scans) and per-step centring.

All functions take one trajectory ([T]) unless said otherwise; callers vmap.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def augmented_reward(
    reward: jax.Array,
    inference_ce: jax.Array,
    policy_neg_logp: jax.Array,
    valid: jax.Array,
    inf_ent_coeff: float,
    policy_ent_coeff: float,
) -> jax.Array:
    """r' = r - c_inf softplus(clip(-log q(z'|w), -3, 3)) + c_pol softplus(-log pi(a|s, mu)).

    All [T]; the bonus terms are reward shaping (callers pass stop-gradient values).
    """
    ce = jax.nn.softplus(jnp.clip(inference_ce, -3.0, 3.0))
    ent = jax.nn.softplus(policy_neg_logp)
    return (reward - inf_ent_coeff * ce + policy_ent_coeff * ent) * valid


def discounted_returns(reward: jax.Array, valid: jax.Array, discount: float) -> jax.Array:
    """G_t = r_t + gamma G_{t+1}, zero past the end. [T] -> [T]."""

    def back(g_next, x):
        r, v = x
        g = (r + discount * g_next) * v
        return g, g

    _, g = jax.lax.scan(back, jnp.zeros((), reward.dtype), (reward, valid), reverse=True)
    return g


def gae(reward: jax.Array, value: jax.Array, valid: jax.Array, discount: float, lam: float) -> jax.Array:
    """Generalised advantage estimates, no bootstrap past the episode end (finite horizon). [T] -> [T]."""
    value = value * valid
    next_value = jnp.concatenate([value[1:], jnp.zeros((1,), value.dtype)])
    delta = (reward + discount * next_value - value) * valid

    def back(a_next, x):
        d, v = x
        a = (d + discount * lam * a_next) * v
        return a, a

    _, adv = jax.lax.scan(back, jnp.zeros((), reward.dtype), (delta, valid), reverse=True)
    return adv


def center_per_timestep(adv: jax.Array, valid: jax.Array, eps: float = 1e-8) -> jax.Array:
    """Standardise across episodes at each time step, over valid entries. [E, T] -> [E, T]."""
    count = jnp.maximum(valid.sum(axis=0, keepdims=True), 1.0)
    mean = (adv * valid).sum(axis=0, keepdims=True) / count
    var = (((adv - mean) ** 2) * valid).sum(axis=0, keepdims=True) / count
    return (adv - mean) / jnp.sqrt(var + eps) * valid


def explained_variance(prediction: jax.Array, target: jax.Array, valid: jax.Array) -> jax.Array:
    """1 - Var[target - prediction] / Var[target] over valid entries."""
    n = jnp.maximum(valid.sum(), 1.0)

    def var(x):
        m = (x * valid).sum() / n
        return (((x - m) ** 2) * valid).sum() / n

    return 1.0 - var(target - prediction) / jnp.maximum(var(target), 1e-8)
