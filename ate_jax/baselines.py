"""Value baselines: the reference code's linear feature fit and an MLP critic."""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from ate_jax.networks import MLP


def linear_features(obs: jax.Array, task_onehot: jax.Array, latent: jax.Array) -> jax.Array:
    """[obs, task, latent] each clipped to +-10, their squares, and a constant. [.., F]."""
    parts = [jnp.clip(x, -10.0, 10.0) for x in (obs, task_onehot, latent)]
    ones = jnp.ones(obs.shape[:-1] + (1,), obs.dtype)
    return jnp.concatenate(parts + [p * p for p in parts] + [ones], axis=-1)


def n_linear_features(obs_size: int, n_tasks: int, latent_size: int) -> int:
    return 2 * (obs_size + n_tasks + latent_size) + 1


def fit_linear(features: jax.Array, target: jax.Array, weight: jax.Array, reg: float) -> jax.Array:
    """Ridge least squares over weighted rows: features [N, F], target [N], weight [N] -> [F].

    As the reference, the ridge coefficient grows x10 (up to 4 times) while the
    solution is not finite.
    """
    fw = features * weight[:, None]
    gram = fw.T @ features
    rhs = fw.T @ target
    eye = jnp.eye(features.shape[-1], dtype=features.dtype)
    candidates = jnp.stack([jnp.linalg.solve(gram + reg * 10.0**k * eye, rhs) for k in range(5)])
    finite = jnp.all(jnp.isfinite(candidates), axis=1)
    first = jnp.argmax(finite)
    return jnp.where(finite.any(), candidates[first], jnp.zeros_like(rhs))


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
