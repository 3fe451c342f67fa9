"""Encoder, policy, inference and value networks (flax), and their Gaussians.

Each Gaussian MLP is one tanh trunk whose last layer outputs mean and log-std
together (garage's `std_share_network=True`); the log-std bias starts at
log(init_std) and the log-std is clipped to [log(min_std), log(max_std)].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from ate_jax.config import Config

LOG_2PI = math.log(2.0 * math.pi)


@struct.dataclass
class Gaussian:
    """Diagonal Gaussian; `mean`, `log_std` of shape [..., D]."""

    mean: jax.Array
    log_std: jax.Array

    @property
    def std(self) -> jax.Array:
        return jnp.exp(self.log_std)

    def log_prob(self, x: jax.Array) -> jax.Array:
        """[...]: summed over the last axis."""
        z = (x - self.mean) / self.std
        return jnp.sum(-0.5 * z * z - self.log_std - 0.5 * LOG_2PI, axis=-1)

    def entropy(self) -> jax.Array:
        return jnp.sum(self.log_std + 0.5 * (LOG_2PI + 1.0), axis=-1)

    def sample(self, key: jax.Array) -> jax.Array:
        return self.mean + self.std * jax.random.normal(key, self.mean.shape, self.mean.dtype)


_ACTIVATIONS = {"tanh": jnp.tanh, "relu": jax.nn.relu}


class GaussianMLP(nn.Module):
    """Shared trunk -> [mean, log_std].

    std_mode:
      "learned"  log-std clipped to [log min_std, log max_std]
      "tanh"     garage's tanh output layer applies to the log-std too: log-std = tanh(.),
                 then the same clip. The reference encoder's max_std 0.2 lies below e^-1, so
                 its std is pinned there, with no gradient; the inference network's has no
                 bound but tanh's, std in (e^-1, e)
    """

    hidden_sizes: Sequence[int]
    output_size: int
    init_std: float
    min_std: float | None
    max_std: float | None
    mean_tanh: bool = False
    std_mode: str = "learned"
    activation: str = "tanh"

    @nn.compact
    def __call__(self, x: jax.Array) -> Gaussian:
        act = _ACTIVATIONS[self.activation]
        for size in self.hidden_sizes:
            x = act(nn.Dense(size, kernel_init=nn.initializers.glorot_uniform())(x))
        bias = jnp.concatenate([jnp.zeros(self.output_size), jnp.full(self.output_size, math.log(self.init_std))])
        out = nn.Dense(
            2 * self.output_size,
            kernel_init=nn.initializers.glorot_uniform(),
            bias_init=lambda *_: bias,
        )(x)
        mean, log_std = jnp.split(out, 2, axis=-1)
        if self.mean_tanh:
            mean = jnp.tanh(mean)
        if self.std_mode == "tanh":
            log_std = jnp.tanh(log_std)
        lo = -jnp.inf if self.min_std is None else math.log(self.min_std)
        hi = jnp.inf if self.max_std is None else math.log(self.max_std)
        return Gaussian(mean, jnp.clip(log_std, lo, hi))


class MLP(nn.Module):
    hidden_sizes: Sequence[int]
    output_size: int
    activation: str = "tanh"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = _ACTIVATIONS[self.activation]
        for size in self.hidden_sizes:
            x = act(nn.Dense(size)(x))
        return nn.Dense(self.output_size)(x)


@struct.dataclass
class Params:
    """All learned parameters; the optimisers take the parts they own."""

    encoder: dict
    policy: dict
    inference: dict


@dataclass(frozen=True)
class Networks:
    """The three modules and the sizes that connect them."""

    encoder: GaussianMLP
    policy: GaussianMLP
    inference: GaussianMLP
    n_tasks: int
    obs_size: int
    action_size: int
    latent_size: int
    window: int

    def init(self, key: jax.Array) -> Params:
        k_enc, k_pol, k_inf = jax.random.split(key, 3)
        return Params(
            encoder=self.encoder.init(k_enc, jnp.zeros(self.n_tasks)),
            policy=self.policy.init(k_pol, jnp.zeros(self.obs_size + self.latent_size)),
            inference=self.inference.init(k_inf, jnp.zeros(self.window * self.obs_size)),
        )

    def embed(self, encoder_params: dict, task_id: jax.Array) -> Gaussian:
        """E(task): [..] int -> Gaussian [.., latent]."""
        return self.encoder.apply(encoder_params, jax.nn.one_hot(task_id, self.n_tasks))

    def act(self, policy_params: dict, obs: jax.Array, latent: jax.Array) -> Gaussian:
        """pi(. | s, z): obs [.., O], latent [.., D] -> Gaussian [.., A]."""
        return self.policy.apply(policy_params, jnp.concatenate([obs, latent], axis=-1))

    def infer(self, inference_params: dict, window: jax.Array) -> Gaussian:
        """q(z | w): window [.., W*O] -> Gaussian [.., D]."""
        return self.inference.apply(inference_params, window)


def make_networks(config: Config, n_tasks: int, obs_size: int, action_size: int) -> Networks:
    act = config.hidden_nonlinearity
    encoder = GaussianMLP(
        config.enc_hidden_sizes,
        config.latent_length,
        init_std=config.embedding_max_std if not config.learn_encoder_std else config.embedding_init_std,
        min_std=config.embedding_min_std if config.learn_encoder_std else None,
        max_std=config.embedding_max_std,
        mean_tanh=True,
        std_mode="learned" if config.learn_encoder_std else "tanh",
        activation=act,
    )
    policy = GaussianMLP(
        config.pol_hidden_sizes,
        action_size,
        config.policy_init_std,
        config.policy_min_std,
        config.policy_max_std,
        activation=act,
    )
    inference = GaussianMLP(
        config.inf_hidden_sizes,
        config.latent_length,
        config.inference_init_std,
        config.inference_min_std,
        None,
        mean_tanh=True,
        std_mode=config.inference_std,
        activation=act,
    )
    return Networks(
        encoder, policy, inference, n_tasks, obs_size, action_size, config.latent_length, config.inference_window
    )
