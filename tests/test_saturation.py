"""analysis.action_saturation: how much of the policy's Gaussian lies beyond the env's action clip."""

from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import norm

from ate_jax.analysis import action_saturation
from ate_jax.networks import Gaussian


def test_share_of_means_and_mass_outside_the_box_per_task():
    # the policy's mean is the observation itself, std 1: task 0 sits inside the box, task 1 half outside
    networks = SimpleNamespace(
        embed=lambda enc, task_id: Gaussian(jnp.zeros((task_id.shape[0], 2)), jnp.zeros((task_id.shape[0], 2))),
        act=lambda pol, obs, latent: Gaussian(obs, jnp.zeros_like(obs)),
    )
    obs = np.array([[0.0, 0.5], [0.0, -0.5], [0.0, 3.0], [0.0, -3.0]], np.float32)
    out = action_saturation(networks, SimpleNamespace(encoder=None, policy=None), obs, np.array([0, 0, 1, 1]), 2)
    assert out["mean_outside"] == [0.0, 0.5]
    tail = lambda m: norm.cdf(-1 - m) + norm.sf(1 - m)
    assert out["mass_outside"] == pytest.approx([(tail(0) + tail(0.5)) / 2, (tail(0) + tail(3)) / 2], rel=1e-5)
    assert out["abs_mean_median"] == [0.25, 1.5]
