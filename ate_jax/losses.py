"""Small pure losses. Shapes in docstrings; `mask` folds validity and minibatch weights.

Each returns (loss, metrics) where metrics is a typed pytree.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

MAX_LOG_RATIO = 20.0


def masked_mean(x: jax.Array, mask: jax.Array) -> jax.Array:
    return (x * mask).sum() / jnp.maximum(mask.sum(), 1e-8)


@struct.dataclass
class SurrogateMetrics:
    objective: jax.Array  # mean clipped surrogate (to be maximised by the protagonist)
    clip_fraction: jax.Array
    ratio_mean: jax.Array


def clipped_surrogate(
    logp: jax.Array,
    old_logp: jax.Array,
    adv: jax.Array,
    mask: jax.Array,
    clip_eps: float,
    clamp_log_ratio: bool = False,
) -> tuple[jax.Array, SurrogateMetrics]:
    """PPO objective E[min(r A, clip(r, 1-eps, 1+eps) A)], r = exp(logp - old_logp).

    All [..] (same shape). `clamp_log_ratio` reproduces the reference code's
    r = exp(min(log r, log(1+eps))) before the clip. Returns the objective
    (higher is better for the protagonist), not a loss.
    """
    # Numerical guard: the loss feeds the encoder *mean* while actions were taken
    # with a sampled latent, so a few actions can have log-probs of -300 and
    # their ratio can overflow float32 within one update. |log r| > 20 is far
    # outside any clip range; clipping it there only zeroes those gradients.
    log_ratio = jnp.clip(logp - jax.lax.stop_gradient(old_logp), -MAX_LOG_RATIO, MAX_LOG_RATIO)
    if clamp_log_ratio:
        log_ratio = jnp.minimum(log_ratio, jnp.log1p(clip_eps))
    ratio = jnp.exp(log_ratio)
    clipped = jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps)
    objective = masked_mean(jnp.minimum(ratio * adv, clipped * adv), mask)
    clip_fraction = masked_mean((jnp.abs(ratio - 1.0) > clip_eps).astype(jnp.float32), mask)
    return objective, SurrogateMetrics(objective, clip_fraction, masked_mean(ratio, mask))


def adversary_surrogate(
    logp: jax.Array,
    old_logp: jax.Array,
    adv: jax.Array,
    mask: jax.Array,
    clip_eps: float,
    clamp_log_ratio: bool = False,
    trust_region: bool = True,
) -> tuple[jax.Array, SurrogateMetrics]:
    """The protagonist's surrogate as the adversary minimises it. [..] -> [].

    PPO's min(r A, clip(r) A) bounds a *maximiser*'s gain; a minimiser can
    drive it to -inf by growing r where A < 0. With `trust_region` the
    adversary minimises E[max(r A, clip(r) A)] instead (PPO on -A: its gain is
    bounded inside the same clip range). Without it, the protagonist's own
    objective is minimised, as the reference code does.
    """
    if not trust_region:
        return clipped_surrogate(logp, old_logp, adv, mask, clip_eps, clamp_log_ratio)
    objective, metrics = clipped_surrogate(logp, old_logp, -adv, mask, clip_eps, clamp_log_ratio)
    return -objective, metrics.replace(objective=-objective)


def _bhattacharyya(mean_a, log_std_a, mean_b, log_std_b) -> jax.Array:
    """Bhattacharyya distance between diagonal Gaussians, [D] each -> []."""
    var_a, var_b = jnp.exp(2 * log_std_a), jnp.exp(2 * log_std_b)
    var = 0.5 * (var_a + var_b)
    return jnp.sum(0.125 * (mean_a - mean_b) ** 2 / var + 0.5 * (jnp.log(var) - log_std_a - log_std_b))


def task_latent_mutual_information(mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """H(z) - H(z | task) for the uniform mixture of the per-task encoder Gaussians.

    mean, log_std [K, D] -> []. H(z) of a Gaussian mixture has no closed form;
    this is the pairwise-distance estimator of Kolchinsky & Tracey (2017) with
    the Bhattacharyya distance: I = -sum_i c_i log sum_j c_j exp(-D_B(i, j)),
    c = 1/K. It is a lower bound, 0 when all tasks share one Gaussian and log K
    when they are far apart, deterministic and differentiable.
    """
    k = mean.shape[0]
    pair = jax.vmap(lambda ma, sa: jax.vmap(lambda mb, sb: _bhattacharyya(ma, sa, mb, sb))(mean, log_std))(
        mean, log_std
    )
    return -jnp.mean(jax.nn.logsumexp(-pair, axis=1) - math.log(k))


@struct.dataclass
class ProtagonistMetrics:
    loss: jax.Array
    surrogate: SurrogateMetrics
    encoder_entropy: jax.Array


def protagonist_loss(
    surrogate_objective: jax.Array,
    surrogate_metrics: SurrogateMetrics,
    encoder_entropy: jax.Array,
    enc_ent_coeff: float,
) -> tuple[jax.Array, ProtagonistMetrics]:
    """-E[clipped surrogate] - enc_ent_coeff * mean_task H(E(task)).

    The entropy term moves only a learnable encoder std (the reference code
    stop-gradients it; with the std pinned it is constant there too).
    """
    loss = -surrogate_objective - enc_ent_coeff * encoder_entropy
    return loss, ProtagonistMetrics(loss, surrogate_metrics, encoder_entropy)


@struct.dataclass
class AdversaryMetrics:
    loss: jax.Array
    surrogate: SurrogateMetrics
    mutual_information: jax.Array


def adversary_loss(
    surrogate_objective: jax.Array,
    surrogate_metrics: SurrogateMetrics,
    mutual_information: jax.Array,
    mi_coeff: float,
    mi_stop_gradient: bool,
) -> tuple[jax.Array, AdversaryMetrics]:
    """L_adv = E[clipped surrogate] - alpha' (H(z) - H(z|task)) (paper eq. tract_3), minimised.

    The adversary lowers the protagonist's objective while keeping skill and
    task mutually informative. `mi_stop_gradient` reproduces the reference code,
    where the MI term has no effect.
    """
    mi = jax.lax.stop_gradient(mutual_information) if mi_stop_gradient else mutual_information
    loss = surrogate_objective - mi_coeff * mi
    return loss, AdversaryMetrics(loss, surrogate_metrics, mutual_information)


def inference_loss(latent_logp: jax.Array, mask: jax.Array, discount: float) -> tuple[jax.Array, jax.Array]:
    """-mean_t gamma^t log q(z | w_t) over valid steps. latent_logp, mask [E, T]."""
    t = latent_logp.shape[-1]
    weights = jnp.broadcast_to(discount ** jnp.arange(t, dtype=latent_logp.dtype), latent_logp.shape)
    loss = -masked_mean(weights * latent_logp, mask)
    return loss, masked_mean(latent_logp, mask)


def value_loss(prediction: jax.Array, target: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Mean squared error over valid steps. [..] -> []."""
    loss = masked_mean((prediction - target) ** 2, mask)
    return loss, loss
