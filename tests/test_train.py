"""The trainer: adversary / protagonist separation, MI gradient, determinism, traces, vmap, learning."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ate_jax import train as train_mod
from ate_jax.config import preset
from ate_jax.rollout import observation_windows, rollout
from ate_jax.train import PolicyData, make_train, make_trainer
from envs import make
from envs.registry import build_env

TINY = dict(batch_size=800, n_epochs=3, opt_epochs=2, log_every=3, pr_batch_size=4, ad_batch_size=4, inf_batch_size=4)


def tiny(name="pointmass/ate-ppo", **changes):
    return preset(name).replace(**{**TINY, **changes})


def _policy_data(trainer, state, key):
    """One rollout turned into PolicyData, as `Trainer.iteration` does."""
    from ate_jax import advantages

    c = trainer.config
    batch = rollout(trainer.networks, state.params, trainer.env, key)
    windows = jax.vmap(observation_windows, in_axes=(0, 0, None))(batch.obs, batch.valid, c.inference_window)
    reward = trainer.augmented_rewards(state.hyper, state.params, batch, windows, key)
    values = trainer.predict_values(state.baseline, trainer.value_features(batch))
    adv = jax.vmap(advantages.gae, in_axes=(0, 0, 0, None, None))(reward, values, batch.valid, c.discount, c.gae_lambda)
    adv = advantages.center_per_timestep(adv, batch.valid)
    p = state.params
    old = trainer.policy_logp(p.encoder, p.policy, batch.obs, batch.actions, batch.task_id, batch.latent_noise)
    return PolicyData(batch.obs, batch.actions, batch.task_id, batch.latent_noise, adv, old, batch.valid)


def _protagonist_objective(trainer, params, data):
    from ate_jax.losses import clipped_surrogate

    logp = trainer.policy_logp(params.encoder, params.policy, data.obs, data.actions, data.task_id, data.latent_noise)
    return clipped_surrogate(logp, data.old_logp, data.advantage, data.valid, trainer.config.lr_clip_range)[0]


@pytest.fixture(scope="module")
def ate_trainer():
    return make_trainer(tiny(ad_lr=1e-2, ad_mi_coeff=0.0), make("pointmass", variant="reference"))


def test_adversary_lowers_surrogate_and_leaves_policy_untouched(ate_trainer):
    trainer = ate_trainer
    state = trainer.init(jax.random.PRNGKey(0))
    data = _policy_data(trainer, state, jax.random.PRNGKey(1))
    before = _protagonist_objective(trainer, state.params, data)
    params, _, _ = jax.jit(trainer.adversary_update)(
        state.hyper, state.params, state.ad_opt, data, jax.random.PRNGKey(2)
    )
    after = _protagonist_objective(trainer, params, data)
    assert float(after) < float(before) - 1e-3
    for a, b in zip(jax.tree.leaves(params.policy), jax.tree.leaves(state.params.policy)):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(jax.tree.leaves(params.inference), jax.tree.leaves(state.params.inference)):
        np.testing.assert_array_equal(a, b)
    moved = [
        float(jnp.abs(a - b).max())
        for a, b in zip(jax.tree.leaves(params.encoder), jax.tree.leaves(state.params.encoder))
    ]
    assert max(moved) > 0


def test_protagonist_raises_surrogate(ate_trainer):
    trainer = ate_trainer
    state = trainer.init(jax.random.PRNGKey(0))
    data = _policy_data(trainer, state, jax.random.PRNGKey(1))
    before = _protagonist_objective(trainer, state.params, data)
    params = jax.jit(trainer.protagonist_update)(
        state.hyper, state.params, state.pr_opt, data, jax.random.PRNGKey(2)
    ).params
    assert float(_protagonist_objective(trainer, params, data)) > float(before)


def _mi_gradient_norm(config):
    trainer = make_trainer(config, make("pointmass"))
    state = trainer.init(jax.random.PRNGKey(0))
    data = _policy_data(trainer, state, jax.random.PRNGKey(1))
    data = data.replace(advantage=jnp.zeros_like(data.advantage))  # only the MI term is left
    weight = jnp.ones(data.obs.shape[0])
    grads = jax.grad(lambda enc: trainer._adversary_loss(state.hyper, enc, data, weight, state.params.policy)[0])(
        state.params.encoder
    )
    return float(sum(jnp.abs(g).sum() for g in jax.tree.leaves(grads)))


def test_mi_term_has_gradient_outside_reference_mode_and_none_inside():
    assert _mi_gradient_norm(tiny(ad_mi_coeff=1.0)) > 1e-6
    assert _mi_gradient_norm(tiny(ad_mi_coeff=1.0, reference_mode=True)) == 0.0


def test_reference_mode_pins_encoder_std():
    config = tiny(reference_mode=True)
    trainer = make_trainer(config, build_env(config))
    state = trainer.init(jax.random.PRNGKey(0))
    std = trainer.all_task_embeddings(state.params.encoder).std
    np.testing.assert_allclose(std, 0.2, rtol=1e-6)
    # reference_mode resolves to env_variant="reference", and the env built for the config (the CLI's
    # build_env) is PointMass's reference variant, whose reward subtracts the distance to the goal
    assert trainer.config.env_variant == "reference" and not trainer.config.learn_encoder_std
    assert trainer.base_env.variant == "reference"
    env = trainer.base_env
    step = env.step(env.reset(jax.random.PRNGKey(0), 0), jnp.zeros(env.action_size))
    np.testing.assert_allclose(step.reward, -step.metrics.distance, rtol=1e-6)
    assert float(step.reward) < 0.0


def test_same_seed_gives_identical_params_and_train_traced_once():
    config = tiny()
    train = jax.jit(make_train(config, make("pointmass")))
    before = train_mod.TRACE_COUNT["iteration"]
    s1, m1 = train(jax.random.PRNGKey(3))
    s2, m2 = train(jax.random.PRNGKey(3))
    s3, _ = train(jax.random.PRNGKey(4))
    assert train_mod.TRACE_COUNT["iteration"] - before == 1
    for a, b in zip(jax.tree.leaves(s1.params), jax.tree.leaves(s2.params)):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b) for a, b in zip(jax.tree.leaves(s1.params), jax.tree.leaves(s3.params)))
    assert bool(m1.all_finite.all())
    assert int(s1.iteration) == config.n_epochs and int(s1.env_steps) == config.n_epochs * config.batch_size


@pytest.mark.parametrize("name", ["pointmass/te-ppo", "navigation/ate-ppo"])
def test_vmap_over_seeds_equals_separate_runs(name):
    env = make(name.split("/")[0])
    config = tiny(name, batch_size=600 if name.startswith("navigation") else 800)
    train = make_train(config, env)
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    batched, _ = jax.jit(jax.vmap(train))(keys)
    single = jax.jit(train)
    for i in range(2):
        s, _ = single(keys[i])
        for a, b in zip(jax.tree.leaves(s.params), jax.tree.leaves(batched.params)):
            # float32 sums in another order under vmap, grown over the updates: 4e-6 on an AVX2-only EPYC; the two
            # seeds' params differ by 9e-4 to 1.0 (largest difference per leaf), so a seed mixup still fails
            np.testing.assert_allclose(a, b[i], rtol=2e-5, atol=1e-5)


def test_traced_hyperparameters_vmap_in_one_compile_and_match_separate_runs():
    """A sweep over learning rate and a reward coefficient: one trace; each member equals its own run."""
    config = tiny("pointmass/te-ppo")
    env = make("pointmass", variant="reference")
    points = [dict(pr_lr=1e-4, inf_ent_coeff=0.05), dict(pr_lr=3e-3, inf_ent_coeff=0.5)]
    hypers = jax.tree.map(lambda *x: jnp.stack(x), *[train_mod.hyper_from_config(config.replace(**p)) for p in points])
    trainer = make_trainer(config, env)
    keys = jnp.stack([jax.random.PRNGKey(5)] * 2)
    before = train_mod.TRACE_COUNT["iteration"]
    batched, _ = jax.jit(jax.vmap(lambda k, h: trainer.run(trainer.init(k, h), config.n_epochs)))(keys, hypers)
    assert train_mod.TRACE_COUNT["iteration"] - before == 1
    np.testing.assert_allclose(batched.pr_opt.hyperparams["learning_rate"], [1e-4, 3e-3], rtol=1e-6)
    for i, p in enumerate(points):
        s, _ = jax.jit(make_train(config.replace(**p), env))(keys[i])
        for a, b in zip(jax.tree.leaves(s.params), jax.tree.leaves(batched.params)):
            np.testing.assert_allclose(a, b[i], rtol=2e-5, atol=2e-6)
    differs = [not np.allclose(b[0], b[1]) for b in jax.tree.leaves(batched.params.policy)]
    assert any(differs)  # the two points really trained differently


def test_mlp_critic_option_trains():
    train = jax.jit(make_train(tiny("navigation/ate-ppo", baseline="mlp", batch_size=600), make("navigation")))
    state, metrics = train(jax.random.PRNGKey(0))
    assert bool(metrics.all_finite.all())
    leaves_after = jax.tree.leaves(state.baseline.critic)
    init = make_trainer(tiny("navigation/ate-ppo", baseline="mlp", batch_size=600), make("navigation")).init(
        jax.random.PRNGKey(0)
    )
    assert any(not np.array_equal(a, b) for a, b in zip(leaves_after, jax.tree.leaves(init.baseline.critic)))


def test_short_pointmass_run_beats_untrained_policy():
    """Dense (reference-variant) PointMass, paper batch: the training return rises by a clear margin."""
    config = preset("pointmass/te-ppo").replace(n_epochs=60)
    _, metrics = jax.jit(make_train(config, make("pointmass", variant="reference")))(jax.random.PRNGKey(0))
    returns = np.asarray(metrics.train_return.mean(axis=1))
    assert returns[-5:].mean() > returns[:3].mean() + 50.0, returns


def test_reparameterized_policy_latent_scores_the_latent_actually_used():
    trainer = make_trainer(tiny(policy_latent="reparameterized"), make("pointmass"))
    state = trainer.init(jax.random.PRNGKey(0))
    batch = rollout(trainer.networks, state.params, trainer.env, jax.random.PRNGKey(1))
    p = state.params
    logp = trainer.policy_logp(p.encoder, p.policy, batch.obs, batch.actions, batch.task_id, batch.latent_noise)
    latent = jnp.broadcast_to(batch.latent[:, None], batch.obs.shape[:2] + batch.latent.shape[-1:])
    behaviour = trainer.networks.act(p.policy, batch.obs, latent).log_prob(batch.actions)
    np.testing.assert_allclose(logp, behaviour, rtol=1e-5, atol=1e-5)
    mean_trainer = make_trainer(tiny(), make("pointmass"))
    mean_logp = mean_trainer.policy_logp(
        p.encoder, p.policy, batch.obs, batch.actions, batch.task_id, batch.latent_noise
    )
    assert not np.allclose(mean_logp, behaviour)
    grads = jax.grad(
        lambda enc: trainer.policy_logp(
            enc, p.policy, batch.obs, batch.actions, batch.task_id, batch.latent_noise
        ).sum()
    )(p.encoder)
    assert sum(float(jnp.abs(g).sum()) for g in jax.tree.leaves(grads)) > 0


@pytest.mark.parametrize("bound, low, high", [(1e-6, 0.99, 1.0), (1e3, 0.0, 0.0)])
def test_action_clipped_counts_the_sampled_actions_beyond_the_envs_bound(bound, low, high):
    from envs.point_mass import PointMass

    trainer = make_trainer(tiny("pointmass/te-ppo", n_epochs=1, log_every=1), PointMass(action_limit=bound))
    _, metrics = jax.jit(trainer.run, static_argnums=1)(trainer.init(jax.random.PRNGKey(0)), 1)
    assert low <= float(metrics.action_clipped[0]) <= high
