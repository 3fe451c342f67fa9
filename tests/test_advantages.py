"""Advantages, returns, centring and the augmented reward against numpy."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
from absl.testing import parameterized

from ate_jax import advantages

T = 12


def np_discounted_returns(r, valid, gamma):
    g = np.zeros_like(r)
    acc = 0.0
    for t in reversed(range(len(r))):
        acc = (r[t] + gamma * acc) * valid[t]
        g[t] = acc
    return g


def np_gae(r, v, valid, gamma, lam):
    """Textbook loop: no bootstrap past the last valid step."""
    n = len(r)
    adv = np.zeros_like(r)
    last = 0.0
    for t in reversed(range(n)):
        if not valid[t]:
            last = 0.0
            adv[t] = 0.0
            continue
        next_v = v[t + 1] if t + 1 < n and valid[t + 1] else 0.0
        delta = r[t] + gamma * next_v - v[t]
        last = delta + gamma * lam * last
        adv[t] = last
    return adv


def np_center(adv, valid, eps=1e-8):
    out = np.zeros_like(adv)
    for t in range(adv.shape[1]):
        m = valid[:, t] > 0
        if not m.any():
            continue
        x = adv[m, t]
        out[m, t] = (x - x.mean()) / np.sqrt(x.var() + eps)
    return out


def softplus(x):
    return np.log1p(np.exp(x))


def _episode(seed, length):
    rng = np.random.default_rng(seed)
    r = rng.normal(size=T).astype(np.float32)
    v = rng.normal(size=T).astype(np.float32)
    valid = (np.arange(T) < length).astype(np.float32)
    return r, v, valid


class AdvantagesTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    @parameterized.named_parameters(("ends_early", 7), ("full", T), ("one_step", 1))
    def test_gae_matches_numpy(self, length):
        r, v, valid = _episode(length, length)
        # garbage in the padding must not leak into the valid part
        r_pad = np.where(valid > 0, r, 100.0).astype(np.float32)
        v_pad = np.where(valid > 0, v, -50.0).astype(np.float32)
        gae = self.variant(advantages.gae, static_argnums=(3, 4))
        got = gae(jnp.asarray(r_pad), jnp.asarray(v_pad), jnp.asarray(valid), 0.99, 0.95)
        want = np_gae(r, v, valid, 0.99, 0.95)
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
        np.testing.assert_array_equal(np.asarray(got)[valid == 0], 0.0)

    @chex.variants(with_jit=True, without_jit=True)
    def test_gae_lambda_one_is_return_minus_value(self):
        r, v, valid = _episode(3, 9)
        got = self.variant(advantages.gae, static_argnums=(3, 4))(r, v, valid, 0.9, 1.0)
        want = (np_discounted_returns(r, valid, 0.9) - v) * valid
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)

    @chex.variants(with_jit=True, without_jit=True)
    def test_gae_batched_by_vmap(self):
        eps = [_episode(s, L) for s, L in ((0, 4), (1, T), (2, 9))]
        r, v, valid = (np.stack(x) for x in zip(*eps))
        fn = self.variant(jax.vmap(lambda a, b, c: advantages.gae(a, b, c, 0.99, 0.98)))
        got = fn(r, v, valid)
        for i in range(3):
            np.testing.assert_allclose(got[i], np_gae(r[i], v[i], valid[i], 0.99, 0.98), rtol=1e-5, atol=1e-5)

    @chex.variants(with_jit=True, without_jit=True)
    @parameterized.named_parameters(("ends_early", 5), ("full", T))
    def test_discounted_returns_matches_numpy(self, length):
        r, _, valid = _episode(10 + length, length)
        r_pad = np.where(valid > 0, r, 7.0).astype(np.float32)
        got = self.variant(advantages.discounted_returns, static_argnums=2)(r_pad, valid, 0.99)
        np.testing.assert_allclose(got, np_discounted_returns(r, valid, 0.99), rtol=1e-5, atol=1e-5)

    @chex.variants(with_jit=True, without_jit=True)
    def test_augmented_reward_hand_computed(self):
        reward = np.array([1.0, -2.0, 0.5, 3.0], np.float32)
        ce = np.array([-10.0, 0.5, 10.0, 2.0], np.float32)  # clipped to -3 / kept / clipped to 3 / kept
        neg_logp = np.array([0.3, -1.0, 2.0, 5.0], np.float32)
        valid = np.array([1.0, 1.0, 1.0, 0.0], np.float32)
        c_inf, c_pol = 0.05, 0.01
        fn = self.variant(advantages.augmented_reward, static_argnums=(4, 5))
        got = fn(reward, ce, neg_logp, valid, c_inf, c_pol)
        clipped = np.array([-3.0, 0.5, 3.0, 2.0])
        want = (reward - c_inf * softplus(clipped) + c_pol * softplus(neg_logp)) * valid
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
        # the clip bounds the penalty: ce = 10 is worth the same as ce = 3
        np.testing.assert_allclose(
            got[2], 0.5 - c_inf * np.log1p(np.exp(3.0)) + c_pol * np.log1p(np.exp(2.0)), rtol=1e-6
        )
        assert float(got[3]) == 0.0

    @chex.variants(with_jit=True, without_jit=True)
    def test_explained_variance(self):
        rng = np.random.default_rng(0)
        target = rng.normal(size=(3, T)).astype(np.float32)
        valid = np.ones((3, T), np.float32)
        valid[1, 5:] = 0.0
        ev = self.variant(advantages.explained_variance)
        np.testing.assert_allclose(ev(target, target, valid), 1.0, atol=1e-6)
        # garbage in invalid entries of the prediction does not matter
        pred = np.where(valid > 0, target, 1e3).astype(np.float32)
        np.testing.assert_allclose(ev(pred, target, valid), 1.0, atol=1e-6)
        # predicting the (valid) mean explains nothing
        mean = target[valid > 0].mean()
        np.testing.assert_allclose(ev(np.full_like(target, mean), target, valid), 0.0, atol=1e-5)


def _center_inputs():
    rng = np.random.default_rng(4)
    adv = rng.normal(size=(5, T)).astype(np.float32) * 3 + 1
    lengths = np.array([T, 8, 3, 1, 10])
    valid = (np.arange(T)[None, :] < lengths[:, None]).astype(np.float32)
    adv = np.where(valid > 0, adv, 1e4).astype(np.float32)  # padding garbage
    return adv, valid


class CenterTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_center_per_timestep_matches_numpy(self):
        adv, valid = _center_inputs()
        got = np.asarray(self.variant(advantages.center_per_timestep)(adv, valid))
        want = np_center(adv, valid)
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5)
        np.testing.assert_array_equal(got[valid == 0], 0.0)
        # standardised at every step with >= 2 valid episodes
        for t in range(T):
            m = valid[:, t] > 0
            if m.sum() >= 2:
                np.testing.assert_allclose(got[m, t].mean(), 0.0, atol=1e-5)
                np.testing.assert_allclose(got[m, t].std(), 1.0, atol=1e-4)
        # a single valid episode at a step is centred to 0
        np.testing.assert_allclose(got[0, 10:], 0.0, atol=1e-6)


def test_center_per_timestep_no_rank_promotion():
    """Regression: [E, T] in, [E, T] out, under jax_numpy_rank_promotion='raise'."""
    assert jax.config.jax_numpy_rank_promotion == "raise"
    adv, valid = _center_inputs()
    out = advantages.center_per_timestep(jnp.asarray(adv), jnp.asarray(valid))
    assert out.shape == adv.shape
