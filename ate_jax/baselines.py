"""Value baselines: the reference code's linear feature fit and an MLP critic."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from ate_jax.networks import MLP


def linear_features(obs: jax.Array, task_onehot: jax.Array, latent: jax.Array) -> jax.Array:
    """[obs, latent] clipped to +-10 with their squares, and the task one-hot. [.., F].

    The reference's features are [obs, task, latent], their squares and a
    constant; but onehot**2 == onehot and the constant is the one-hots' sum, so
    those columns make the Gram matrix exactly singular (float32 solves then
    return arbitrary coefficients along the null space). Dropping them leaves
    the same span, hence the same least-squares predictions.
    """
    obs, latent = jnp.clip(obs, -10.0, 10.0), jnp.clip(latent, -10.0, 10.0)
    return jnp.concatenate([obs, obs * obs, latent, latent * latent, task_onehot], axis=-1)


def n_linear_features(obs_size: int, n_tasks: int, latent_size: int) -> int:
    return 2 * (obs_size + latent_size) + n_tasks


def fit_linear(features: jax.Array, target: jax.Array, weight: jax.Array, reg: float) -> jax.Array:
    """Ridge least squares over weighted rows: features [N, F], target [N], weight [N] -> [F].

    Minimises sum_n w_n (f_n . c - y_n)^2 + reg |c|^2, solved as an augmented
    least-squares problem by SVD rather than through the normal equations,
    whose squared condition number float32 cannot afford.
    """
    root = jnp.sqrt(weight)[:, None]
    n_feat = features.shape[-1]
    a = jnp.concatenate([features * root, jnp.sqrt(reg) * jnp.eye(n_feat, dtype=features.dtype)], axis=0)
    b = jnp.concatenate([target * root[:, 0], jnp.zeros(n_feat, target.dtype)])
    coeffs = jnp.linalg.lstsq(a, b)[0]
    return jnp.where(jnp.all(jnp.isfinite(coeffs)), coeffs, jnp.zeros_like(coeffs))


def predict_linear(coeffs: jax.Array, features: jax.Array) -> jax.Array:
    return features @ coeffs


def make_critic(hidden_sizes, activation: str) -> MLP:
    return MLP(tuple(hidden_sizes), 1, activation)


@struct.dataclass
class BaselineState:
    """Both baselines' state (the unused one stays at init; it is tiny)."""

    linear: jax.Array  # [F] ridge coefficients (zeros before the first fit)
    critic: dict  # MLP critic params
    critic_opt: object  # its Adam state
