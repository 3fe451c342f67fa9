"""Linear baseline features / fit, and the Gaussian networks."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ate_jax import baselines
from ate_jax.config import Config
from ate_jax.networks import Gaussian, GaussianMLP, make_networks

# ----------------------------------------------------------------------------- linear baseline


def test_linear_features_layout_and_clip():
    """Layout: [obs, obs^2, latent, latent^2, task one-hot], obs / latent clipped to +-10
    before squaring (the one-hot's square and the constant are dropped: they span
    the same space as the one-hot and make the Gram matrix singular)."""
    obs = jnp.array([[1.0, -20.0, 3.0], [0.5, 0.0, 11.0]])
    task = jnp.array([[0.0, 1.0], [1.0, 0.0]])
    latent = jnp.array([[-0.3, 15.0], [2.0, -12.0]])
    f = np.asarray(baselines.linear_features(obs, task, latent))
    assert f.shape == (2, baselines.n_linear_features(3, 2, 2)) == (2, 12)
    o, z = (np.clip(np.asarray(x), -10, 10) for x in (obs, latent))
    want = np.concatenate([o, o**2, z, z**2, np.asarray(task)], axis=-1)
    np.testing.assert_allclose(f, want, rtol=1e-6)
    assert f[0, 1] == -10.0 and f[0, 4] == 100.0  # clipped, then squared
    assert f[1, 2] == 10.0 and f[1, 7] == -10.0 and f[1, 9] == 100.0
    # the task one-hots sum to one: the constant is in the span
    np.testing.assert_array_equal(f[:, -2:].sum(-1), 1.0)


def test_linear_features_batch_dims():
    obs = jnp.ones((4, 5, 3))
    f = baselines.linear_features(obs, jnp.ones((4, 5, 2)), jnp.ones((4, 5, 1)))
    assert f.shape == (4, 5, baselines.n_linear_features(3, 2, 1))


def test_fit_linear_recovers_coefficients():
    rng = np.random.default_rng(0)
    n, f = 120, 6
    x = rng.normal(size=(n, f)).astype(np.float32)
    coef = rng.normal(size=f).astype(np.float32)
    y = x @ coef
    weight = (rng.uniform(size=n) > 0.3).astype(np.float32)
    y_corrupt = np.where(weight > 0, y, 1e3 * rng.normal(size=n)).astype(np.float32)  # zero-weight rows are garbage
    got = np.asarray(baselines.fit_linear(jnp.asarray(x), jnp.asarray(y_corrupt), jnp.asarray(weight), 1e-5))
    np.testing.assert_allclose(got, coef, rtol=1e-3, atol=1e-3)
    keep = weight > 0
    lstsq = np.linalg.lstsq(x[keep].astype(np.float64), y_corrupt[keep].astype(np.float64), rcond=None)[0]
    np.testing.assert_allclose(got, lstsq, rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(baselines.predict_linear(jnp.asarray(got), jnp.asarray(x[keep])), y[keep], atol=1e-2)


def test_fit_linear_fractional_weights_match_weighted_lstsq():
    rng = np.random.default_rng(1)
    n, f = 80, 4
    x = rng.normal(size=(n, f))
    y = x @ rng.normal(size=f) + 0.3 * rng.normal(size=n)  # not exactly linear
    w = rng.uniform(0.0, 2.0, size=n) * (rng.uniform(size=n) > 0.25)
    got = baselines.fit_linear(
        jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32), jnp.asarray(w, jnp.float32), 1e-5
    )
    sw = np.sqrt(w)
    want = np.linalg.lstsq(x * sw[:, None], y * sw, rcond=None)[0]
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-3)


def test_fit_linear_on_baseline_features_predicts_returns():
    """The real feature map is rank-deficient (one-hot, its square and the constant
    coincide); the ridge must still give the least-squares predictions."""
    rng = np.random.default_rng(2)
    n_tasks, n = 3, 90
    obs = rng.normal(size=(n, 2)).astype(np.float32)
    task = np.eye(n_tasks, dtype=np.float32)[np.arange(n) % n_tasks]
    latent = rng.normal(size=(n, 2)).astype(np.float32)
    feats = baselines.linear_features(jnp.asarray(obs), jnp.asarray(task), jnp.asarray(latent))
    y = 2.0 * obs[:, 0] - obs[:, 1] ** 2 + 3.0 * task[:, 1] + 0.5 * latent[:, 0] + 1.0
    coef = baselines.fit_linear(feats, jnp.asarray(y), jnp.ones(n), 1e-5)
    assert np.all(np.isfinite(coef))
    np.testing.assert_allclose(baselines.predict_linear(coef, feats), y, atol=1e-2)


# ----------------------------------------------------------------------------- networks


def _pinned(max_std=0.2):
    return GaussianMLP((8, 8), 3, init_std=max_std, min_std=None, max_std=max_std, mean_tanh=True, std_mode="tanh")


def test_tanh_pinned_std_is_max_std_with_no_gradient():
    net = _pinned(0.2)
    x = jax.random.normal(jax.random.PRNGKey(1), (5, 4)) * 5.0
    params = jax.jit(net.init)(jax.random.PRNGKey(0), x[0])
    dist = jax.jit(net.apply)(params, x)
    assert dist.mean.shape == dist.log_std.shape == (5, 3)
    np.testing.assert_allclose(dist.std, 0.2, rtol=1e-6)
    np.testing.assert_allclose(dist.log_std, math.log(0.2), rtol=1e-6)
    assert float(jnp.abs(dist.mean).max()) <= 1.0  # mean through tanh
    grads = jax.jit(jax.grad(lambda p: net.apply(p, x).std.sum()))(params)
    for leaf in jax.tree.leaves(grads):
        np.testing.assert_array_equal(leaf, 0.0)
    # while the mean does get a gradient
    g_mean = jax.jit(jax.grad(lambda p: net.apply(p, x).mean.sum()))(params)
    assert max(float(jnp.abs(leaf).max()) for leaf in jax.tree.leaves(g_mean)) > 0.0


def test_tanh_pinned_from_config():
    nets = make_networks(Config(learn_encoder_std=False), n_tasks=4, obs_size=3, action_size=2)
    params = jax.jit(nets.init)(jax.random.PRNGKey(0))
    emb = jax.jit(nets.embed)(params.encoder, jnp.arange(4))
    assert emb.mean.shape == (4, 4)
    np.testing.assert_allclose(emb.std, 0.2, rtol=1e-6)


@pytest.mark.parametrize("init_std", [0.1, 1.0])
def test_learned_std_at_init(init_std):
    net = GaussianMLP((8,), 2, init_std=init_std, min_std=1e-6, max_std=2.0)
    params = net.init(jax.random.PRNGKey(0), jnp.zeros(3))
    # the shared trunk adds W h to the log-std bias; at a zero input h = 0 and the
    # std is exactly init_std
    dist = net.apply(params, jnp.zeros(3))
    np.testing.assert_allclose(dist.std, init_std, rtol=1e-6)
    np.testing.assert_allclose(dist.mean, 0.0, atol=1e-7)
    # the bias of the output layer carries log(init_std) for the log-std half
    bias = np.asarray(jax.tree.leaves(params["params"][sorted(params["params"])[-1]])[0])
    np.testing.assert_allclose(bias, [0.0, 0.0, math.log(init_std), math.log(init_std)], rtol=1e-6, atol=1e-7)


def test_learned_std_clip_and_gradient():
    net = GaussianMLP((), 2, init_std=1.0, min_std=0.5, max_std=1.5)
    params = net.init(jax.random.PRNGKey(0), jnp.zeros(3))
    x = jnp.array([[100.0, -100.0, 50.0], [0.01, 0.0, 0.0]])
    std = np.asarray(net.apply(params, x).std)
    assert np.all(std >= 0.5 - 1e-6) and np.all(std <= 1.5 + 1e-6)
    assert np.isclose(std[0], 0.5).any() or np.isclose(std[0], 1.5).any()
    g = jax.grad(lambda p: net.apply(p, x[1:]).log_std.sum())(params)
    assert max(float(jnp.abs(leaf).max()) for leaf in jax.tree.leaves(g)) > 0.0


def test_gaussian_log_prob_and_entropy():
    rng = np.random.default_rng(0)
    mean = rng.normal(size=(4, 3)).astype(np.float32)
    log_std = rng.uniform(-2, 1, size=(4, 3)).astype(np.float32)
    x = rng.normal(size=(4, 3)).astype(np.float32)
    g = Gaussian(jnp.asarray(mean), jnp.asarray(log_std))
    std = np.exp(log_std.astype(np.float64))
    want_lp = np.sum(-((x - mean) ** 2) / (2 * std**2) - np.log(std * np.sqrt(2 * np.pi)), axis=-1)
    np.testing.assert_allclose(g.log_prob(jnp.asarray(x)), want_lp, rtol=1e-5)
    want_h = np.sum(0.5 * np.log(2 * np.pi * np.e * std**2), axis=-1)
    np.testing.assert_allclose(g.entropy(), want_h, rtol=1e-5, atol=1e-6)
    assert g.log_prob(jnp.asarray(x)).shape == (4,)
    # entropy = -E[log p] (Monte Carlo)
    samples = jax.vmap(g.sample)(jax.random.split(jax.random.PRNGKey(0), 4000))  # [N, 4, 3]
    mc = -np.asarray(jax.vmap(g.log_prob)(samples)).mean(axis=0)
    np.testing.assert_allclose(mc, want_h, atol=0.1)


def test_gaussian_sample_moments():
    g = Gaussian(jnp.array([1.0, -2.0]), jnp.log(jnp.array([0.5, 2.0])))
    s = np.asarray(jax.vmap(g.sample)(jax.random.split(jax.random.PRNGKey(3), 5000)))
    np.testing.assert_allclose(s.mean(0), [1.0, -2.0], atol=0.1)
    np.testing.assert_allclose(s.std(0), [0.5, 2.0], rtol=0.05)
