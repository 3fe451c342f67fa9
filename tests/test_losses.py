"""Surrogates, the MI estimator, adversary / inference losses, rollout masks and windows."""

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from absl.testing import parameterized

from ate_jax import losses
from ate_jax.rollout import observation_windows, valid_mask

EPS = 0.2


def _logps(ratios):
    """logp, old_logp giving the requested ratios exactly (old_logp = 0)."""
    return jnp.log(jnp.asarray(ratios, jnp.float32)), jnp.zeros(len(ratios), jnp.float32)


class SurrogateTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    @parameterized.named_parameters(
        ("r1.5_pos", 1.5, 1.0, 1.2),
        ("r0.5_neg", 0.5, -1.0, -0.8),
        ("r0.5_pos", 0.5, 1.0, 0.5),
        ("r1.5_neg", 1.5, -1.0, -1.5),
        ("r1.1_pos", 1.1, 2.0, 2.2),
        ("r2.0_neg", 2.0, -1.0, -2.0),
    )
    def test_clipped_surrogate_hand_values(self, ratio, adv, expected):
        logp, old = _logps([ratio])
        fn = self.variant(losses.clipped_surrogate, static_argnums=(4, 5))
        obj, metrics = fn(logp, old, jnp.array([adv]), jnp.ones(1), EPS, False)
        np.testing.assert_allclose(obj, expected, rtol=1e-5)
        np.testing.assert_allclose(metrics.objective, expected, rtol=1e-5)
        np.testing.assert_allclose(metrics.ratio_mean, ratio, rtol=1e-5)
        np.testing.assert_allclose(metrics.clip_fraction, float(abs(ratio - 1) > EPS))

    @chex.variants(with_jit=True, without_jit=True)
    def test_clipped_surrogate_mask(self):
        logp, old = _logps([1.5, 0.5, 0.5, 3.0])
        adv = jnp.array([1.0, -1.0, 1.0, 100.0])
        mask = jnp.array([1.0, 1.0, 1.0, 0.0])
        fn = self.variant(losses.clipped_surrogate, static_argnums=(4, 5))
        obj, metrics = fn(logp, old, adv, mask, EPS, False)
        np.testing.assert_allclose(obj, (1.2 - 0.8 + 0.5) / 3, rtol=1e-5)
        np.testing.assert_allclose(metrics.clip_fraction, 1.0, rtol=1e-6)
        np.testing.assert_allclose(metrics.ratio_mean, (1.5 + 0.5 + 0.5) / 3, rtol=1e-5)
        # minibatch weights: a weight of 2 counts the entry twice
        obj_w, _ = fn(logp, old, adv, jnp.array([2.0, 1.0, 1.0, 0.0]), EPS, False)
        np.testing.assert_allclose(obj_w, (2 * 1.2 - 0.8 + 0.5) / 4, rtol=1e-5)

    @chex.variants(with_jit=True, without_jit=True)
    def test_clamp_log_ratio(self):
        logp, old = _logps([2.0, 0.5, 1.5])
        adv = jnp.array([-1.0, 1.0, 1.0])
        fn = self.variant(losses.clipped_surrogate, static_argnums=(4, 5))
        clamped, _ = fn(logp[:1], old[:1], adv[:1], jnp.ones(1), EPS, True)
        plain, _ = fn(logp[:1], old[:1], adv[:1], jnp.ones(1), EPS, False)
        np.testing.assert_allclose(clamped, -1.2, rtol=1e-5)
        np.testing.assert_allclose(plain, -2.0, rtol=1e-5)
        # below 1 the clamp does nothing
        c, _ = fn(logp[1:2], old[1:2], adv[1:2], jnp.ones(1), EPS, True)
        np.testing.assert_allclose(c, 0.5, rtol=1e-5)

    def test_surrogate_old_logp_is_stop_gradient(self):
        logp, old = _logps([1.05, 0.9])
        adv = jnp.array([1.0, -1.0])
        g_old = jax.grad(lambda o: losses.clipped_surrogate(logp, o, adv, jnp.ones(2), EPS)[0])(old)
        np.testing.assert_array_equal(g_old, 0.0)
        g = jax.grad(lambda lp: losses.clipped_surrogate(lp, old, adv, jnp.ones(2), EPS)[0])(logp)
        # d/dlogp of r*A/N = r*A/N inside the clip range
        np.testing.assert_allclose(g, np.array([1.05, -0.9]) / 2, rtol=1e-5)


class AdversaryTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_trust_region_is_mean_max(self):
        rng = np.random.default_rng(0)
        ratio = rng.uniform(0.3, 2.0, size=16).astype(np.float32)
        adv = rng.normal(size=16).astype(np.float32)
        mask = (rng.uniform(size=16) > 0.2).astype(np.float32)
        logp, old = jnp.log(ratio), jnp.zeros(16)
        fn = self.variant(losses.adversary_surrogate, static_argnums=(4, 5, 6))
        obj, metrics = fn(logp, old, adv, mask, EPS, False, True)
        r = np.exp(np.asarray(logp))
        terms = np.maximum(r * adv, np.clip(r, 1 - EPS, 1 + EPS) * adv)
        np.testing.assert_allclose(obj, (terms * mask).sum() / mask.sum(), rtol=1e-5)
        np.testing.assert_allclose(metrics.objective, obj, rtol=1e-6)
        # without the trust region it is the protagonist's own objective
        plain, _ = fn(logp, old, adv, mask, EPS, False, False)
        prot, _ = losses.clipped_surrogate(logp, old, adv, mask, EPS)
        np.testing.assert_allclose(plain, prot, rtol=1e-6)

    @parameterized.named_parameters(
        # (ratio, A, grad is zero): the adversary minimises max(rA, clip(r)A)
        ("pos_A_below_clip", 0.5, 1.0, True),  # it wants r down; already below 1-eps
        ("neg_A_above_clip", 2.0, -1.0, True),  # it wants r up; already above 1+eps
        ("pos_A_inside", 1.0, 1.0, False),
        ("neg_A_inside", 1.1, -1.0, False),
        ("pos_A_above_clip", 1.5, 1.0, False),  # it can still lower r back
        ("neg_A_below_clip", 0.5, -1.0, False),
    )
    def test_trust_region_gradient(self, ratio, adv, zero):
        old = jnp.zeros(1)
        f = lambda lp: losses.adversary_surrogate(lp, old, jnp.array([adv]), jnp.ones(1), EPS, trust_region=True)[0]
        g = float(jax.grad(f)(jnp.log(jnp.array([ratio], jnp.float32)))[0])
        if zero:
            assert g == 0.0
        else:
            np.testing.assert_allclose(g, ratio * adv, rtol=1e-5)

    def test_no_trust_region_is_unbounded_for_minimiser(self):
        old = jnp.zeros(1)
        f = lambda lp: losses.adversary_surrogate(lp, old, jnp.array([-1.0]), jnp.ones(1), EPS, trust_region=False)[0]
        assert float(jax.grad(f)(jnp.log(jnp.array([2.0])))[0]) == pytest.approx(-2.0, rel=1e-5)

    @parameterized.named_parameters(("stop", True), ("flow", False))
    def test_adversary_loss_mi_gradient(self, stop):
        surr = jnp.float32(0.7)
        metrics = losses.SurrogateMetrics(surr, jnp.float32(0.0), jnp.float32(1.0))
        f = lambda s, mi: losses.adversary_loss(s, metrics, mi, 0.5, stop)[0]
        loss = f(surr, jnp.float32(0.3))
        np.testing.assert_allclose(loss, 0.7 - 0.5 * 0.3, rtol=1e-6)
        g_s, g_mi = jax.grad(f, argnums=(0, 1))(surr, jnp.float32(0.3))
        assert float(g_s) == pytest.approx(1.0)
        if stop:
            assert float(g_mi) == 0.0
        else:
            assert float(g_mi) == pytest.approx(-0.5)

    def test_adversary_loss_mi_stop_gradient_through_encoder(self):
        """With the stop, the MI term gives the encoder means no gradient."""
        mean = jax.random.normal(jax.random.PRNGKey(0), (3, 2)) * 0.3
        log_std = jnp.full((3, 2), math.log(0.2))
        metrics = losses.SurrogateMetrics(jnp.float32(0.0), jnp.float32(0.0), jnp.float32(1.0))

        def f(m, stop):
            mi = losses.task_latent_mutual_information(m, log_std)
            return losses.adversary_loss(jnp.float32(0.0), metrics, mi, 1.0, stop)[0]

        grad = jax.jit(jax.grad(f), static_argnums=1)
        np.testing.assert_array_equal(grad(mean, True), 0.0)
        assert float(jnp.abs(grad(mean, False)).max()) > 1e-4


def test_protagonist_loss():
    m = losses.SurrogateMetrics(jnp.float32(1.0), jnp.float32(0.0), jnp.float32(1.0))
    loss, metrics = losses.protagonist_loss(jnp.float32(0.4), m, jnp.float32(2.0), 0.1)
    np.testing.assert_allclose(loss, -0.4 - 0.2, rtol=1e-6)
    np.testing.assert_allclose(metrics.loss, loss)


class MutualInformationTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_identical_gaussians_zero(self):
        mean = jnp.tile(jnp.array([[0.3, -0.2, 0.1]]), (4, 1))
        log_std = jnp.full((4, 3), -1.0)
        mi = self.variant(losses.task_latent_mutual_information)(mean, log_std)
        np.testing.assert_allclose(mi, 0.0, atol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_far_apart_log_k(self):
        k = 4
        mean = 100.0 * jnp.eye(k)
        log_std = jnp.full(mean.shape, math.log(0.1))
        mi = self.variant(losses.task_latent_mutual_information)(mean, log_std)
        np.testing.assert_allclose(mi, math.log(k), rtol=1e-5)
        # the estimate grows as the means separate
        near = losses.task_latent_mutual_information(0.05 * mean / 100.0, log_std)
        mid = losses.task_latent_mutual_information(0.3 * mean / 100.0, log_std)
        assert 0.0 < float(near) < float(mid) < float(mi)

    @chex.variants(with_jit=True, without_jit=True)
    def test_random_in_range_with_gradient(self):
        fn = self.variant(losses.task_latent_mutual_information)
        grad = self.variant(jax.grad(losses.task_latent_mutual_information))
        k = 4
        for seed in range(3):
            k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
            mean = 0.3 * jax.random.normal(k1, (k, 2))
            log_std = jax.random.uniform(k2, (k, 2), minval=-2.5, maxval=-0.5)
            mi = float(fn(mean, log_std))
            assert 0.0 < mi < math.log(k)
            g = grad(mean, log_std)
            assert np.all(np.isfinite(g)) and float(jnp.abs(g).max()) > 1e-4

    def test_bhattacharyya_closed_form(self):
        rng = np.random.default_rng(1)
        ma, mb = rng.normal(size=3), rng.normal(size=3)
        sa, sb = rng.uniform(0.1, 1.0, 3), rng.uniform(0.1, 1.0, 3)
        cov = np.diag(0.5 * (sa**2 + sb**2))
        d = ma - mb
        want = d @ np.linalg.inv(cov) @ d / 8 + 0.5 * np.log(
            np.linalg.det(cov) / np.sqrt(np.prod(sa**2) * np.prod(sb**2))
        )
        got = losses._bhattacharyya(
            jnp.asarray(ma), jnp.log(jnp.asarray(sa)), jnp.asarray(mb), jnp.log(jnp.asarray(sb))
        )
        np.testing.assert_allclose(got, want, rtol=1e-5)

    def test_pairwise_estimator_formula(self):
        rng = np.random.default_rng(2)
        mean, sd = rng.normal(size=(3, 2)), rng.uniform(0.2, 0.8, (3, 2))
        var = lambda a, b: 0.5 * (sd[a] ** 2 + sd[b] ** 2)
        db = np.array(
            [
                [
                    np.sum((mean[i] - mean[j]) ** 2 / var(i, j) / 8 + 0.5 * np.log(var(i, j) / (sd[i] * sd[j])))
                    for j in range(3)
                ]
                for i in range(3)
            ]
        )
        want = -np.mean(np.log(np.mean(np.exp(-db), axis=1)))
        got = losses.task_latent_mutual_information(
            jnp.asarray(mean, jnp.float32), jnp.log(jnp.asarray(sd, jnp.float32))
        )
        np.testing.assert_allclose(got, want, rtol=1e-5)


def _inference_inputs():
    rng = np.random.default_rng(3)
    logp = rng.normal(size=(3, 6)).astype(np.float32)
    lengths = np.array([6, 4, 1])
    mask = (np.arange(6)[None, :] < lengths[:, None]).astype(np.float32)
    logp = np.where(mask > 0, logp, 1e3).astype(np.float32)
    return logp, mask


class InferenceLossTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_discount_weighting_matches_numpy(self):
        logp, mask = _inference_inputs()
        gamma = 0.9
        loss, mean_logp = self.variant(losses.inference_loss, static_argnums=2)(logp, mask, gamma)
        w = gamma ** np.arange(6)[None, :]
        np.testing.assert_allclose(loss, -(w * logp * mask).sum() / mask.sum(), rtol=1e-5)
        np.testing.assert_allclose(mean_logp, (logp * mask).sum() / mask.sum(), rtol=1e-5)

    def test_single_episode(self):
        logp, mask = _inference_inputs()
        loss, _ = losses.inference_loss(jnp.asarray(logp[1]), jnp.asarray(mask[1]), 0.5)
        want = -np.sum(0.5 ** np.arange(4) * logp[1, :4]) / 4
        np.testing.assert_allclose(loss, want, rtol=1e-5)


def test_inference_loss_no_rank_promotion():
    """Regression: [E, T] inputs under jax_numpy_rank_promotion='raise'."""
    assert jax.config.jax_numpy_rank_promotion == "raise"
    logp, mask = _inference_inputs()
    loss, _ = losses.inference_loss(jnp.asarray(logp), jnp.asarray(mask), 0.9)
    assert loss.shape == ()


def test_value_loss_masked():
    pred = jnp.array([1.0, 2.0, 3.0])
    target = jnp.array([0.0, 0.0, 100.0])
    loss, _ = losses.value_loss(pred, target, jnp.array([1.0, 1.0, 0.0]))
    np.testing.assert_allclose(loss, 2.5)


# ----------------------------------------------------------------------------- rollout helpers


def test_valid_mask():
    done = jnp.array(
        [
            [0, 0, 1, 0, 1, 0],
            [0, 0, 0, 0, 0, 1],
            [1, 0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0, 0],
        ],
        bool,
    )
    want = np.array(
        [
            [1, 1, 1, 0, 0, 0],
            [1, 1, 1, 1, 1, 1],
            [1, 0, 0, 0, 0, 0],
            [1, 1, 1, 1, 1, 1],
        ],
        np.float32,
    )
    got = valid_mask(done)
    assert got.dtype == jnp.float32
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(valid_mask(done[0]), want[0])
    np.testing.assert_array_equal(jax.jit(valid_mask)(done[None]), want[None])


def _np_windows(obs, valid, w):
    T, O = obs.shape
    out = np.zeros((T, w * O), obs.dtype)
    for t in range(T):
        rows = [obs[s] * valid[s] if s < T else np.zeros(O, obs.dtype) for s in range(t, t + w)]
        out[t] = np.concatenate(rows)
    return out


@pytest.mark.parametrize("window", [1, 3, 6])
def test_observation_windows(window):
    T, O = 8, 2
    obs = np.arange(T * O, dtype=np.float32).reshape(T, O) + 1.0
    valid = (np.arange(T) < 5).astype(np.float32)  # episode ends at t = 4
    got = np.asarray(observation_windows(jnp.asarray(obs), jnp.asarray(valid), window))
    assert got.shape == (T, window * O)
    np.testing.assert_array_equal(got, _np_windows(obs, valid, window))
    # row-major: w_0 = [obs0, obs1, ...]
    np.testing.assert_array_equal(got[0, :O], obs[0])
    if window >= 3:
        np.testing.assert_array_equal(got[0, O : 2 * O], obs[1])
        # the window at the last valid step: obs[4] then zeros (past the episode's end)
        np.testing.assert_array_equal(got[4, :O], obs[4])
        np.testing.assert_array_equal(got[4, O:], 0.0)
        # the window at t = 3 holds obs[3], obs[4], then zeros
        np.testing.assert_array_equal(got[3, : 2 * O], obs[3:5].reshape(-1))
        np.testing.assert_array_equal(got[3, 2 * O :], 0.0)


def test_observation_windows_past_array_end():
    T, O, W = 5, 3, 4
    obs = np.random.default_rng(0).normal(size=(T, O)).astype(np.float32)
    got = np.asarray(jax.jit(observation_windows, static_argnums=2)(obs, np.ones(T, np.float32), W))
    np.testing.assert_allclose(got[T - 1, :O], obs[T - 1])
    np.testing.assert_array_equal(got[T - 1, O:], 0.0)
    np.testing.assert_allclose(got[1], obs[1:5].reshape(-1))
