"""Ablation wiring: ATE-PPO without its adversary is TE-PPO, and the inference network's std modes."""

import math

import jax
import numpy as np
import pytest

from ate_jax import config as cfg
from ate_jax.networks import make_networks
from ate_jax.train import make_train, make_trainer
from envs import make

TINY = dict(batch_size=800, n_epochs=2, opt_epochs=2, log_every=2, pr_batch_size=4, ad_batch_size=4, inf_batch_size=4)


def _train(config):
    return jax.jit(make_train(config, make("pointmass")))(jax.random.PRNGKey(7))


def test_ate_ppo_without_adversary_steps_is_te_ppo_bit_for_bit():
    te = cfg.preset("pointmass/te-ppo").replace(**TINY)
    (te_state, te_metrics), (ate_state, ate_metrics) = _train(te), _train(te.replace(algo="ate-ppo", adversary_steps=0))
    for a, b in zip(
        jax.tree.leaves((te_state.params, te_state.baseline, te_metrics)),
        jax.tree.leaves((ate_state.params, ate_state.baseline, ate_metrics)),
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # and the adversary step, where it runs, changes the result (so the equality above is not vacuous)
    (adv_state, _) = _train(te.replace(algo="ate-ppo"))
    assert not np.array_equal(
        np.asarray(adv_state.params.encoder["params"]["Dense_0"]["kernel"]),
        np.asarray(te_state.params.encoder["params"]["Dense_0"]["kernel"]),
    )


@pytest.mark.parametrize("mode, lo, hi", [("tanh", math.exp(-1), math.exp(1)), ("learned", 0.0, math.inf)])
def test_inference_std_modes(mode, lo, hi):
    config = cfg.preset("pointmass/te-ppo").replace(inference_std=mode, inference_init_std=0.1)
    nets = make_networks(config, 4, 3, 2)
    params = nets.init(jax.random.PRNGKey(0))
    start = nets.infer(params.inference, np.zeros(nets.window * nets.obs_size, np.float32)).std
    # garage's tanh output: std starts at exp(tanh(log 0.1)) = 0.375; the learned one at 0.1
    expected = math.exp(math.tanh(math.log(0.1))) if mode == "tanh" else 0.1
    np.testing.assert_allclose(start, expected, rtol=1e-5)
    # far inputs push the raw log-std anywhere; tanh keeps the std inside (e^-1, e)
    far = nets.infer(params.inference, np.full(nets.window * nets.obs_size, 1e3, np.float32)).std
    big = jax.tree.map(lambda p: p * 50.0, params.inference)
    for std in (far, nets.infer(big, np.full(nets.window * nets.obs_size, 3.0, np.float32)).std):
        assert np.all(std >= lo - 1e-6) and np.all(std <= hi + 1e-6)


def test_reference_mode_and_paper_presets_take_the_tanh_inference_std():
    assert cfg.resolve(cfg.Config(reference_mode=True)).inference_std == "tanh"
    assert cfg.Config().inference_std == "learned"
    for name in cfg.preset_names():
        assert cfg.preset(name).inference_std == "tanh", name


def test_exploration_measures_of_a_known_batch():
    from ate_jax import exploration
    from envs.point_mass import PointMass

    env = PointMass()
    # task 0 (goal (0, 3)) walks up to (0, 2.9); task 1 (goal (3, 0)) stays at the origin
    up = np.stack([np.zeros(30), np.linspace(0, 2.9, 30), np.zeros(30)], axis=-1)
    still = np.zeros((30, 3))
    obs = np.stack([up, still]).astype(np.float32)
    valid = np.ones((2, 30), np.float32)
    m = exploration.exploration_metrics(env, obs, valid, np.array([0, 1]), 2)
    np.testing.assert_allclose(m["closest_goal_distance"], [0.1, 3.0], atol=1e-5)
    side = exploration.n_cells_per_side(env)
    # 0 .. 2.9 upwards crosses 12 cells of 0.25; the origin is one cell
    np.testing.assert_allclose(m["coverage"], [12 / side**2, 1 / side**2])
    assert exploration.exploration_metrics(object(), obs, valid, np.array([0, 1]), 2) == {}


def test_training_logs_exploration_per_task():
    from ate_jax.logging import flatten_metrics

    config = cfg.preset("pointmass/ate-ppo").replace(**TINY)
    _, metrics = _train(config)
    rows = flatten_metrics(metrics, make("pointmass").tasks.names)
    for task in make("pointmass").tasks.names:
        assert 0 < rows[-1][f"exploration/coverage/{task}"] <= 1
        assert 0 <= rows[-1][f"exploration/closest_goal_distance/{task}"] <= 3.0 + 1e-6  # never farther than the start
        so_far = [r[f"exploration/coverage_so_far/{task}"] for r in rows]
        assert so_far == sorted(so_far)  # never shrinks
        assert all(r[f"exploration/coverage/{task}"] <= s + 1e-7 for r, s in zip(rows, so_far))
    assert so_far[-1] > rows[0][f"exploration/coverage/{task}"]  # later batches add cells


def test_cells_visited_so_far_are_the_union_of_the_batches():
    from ate_jax import exploration
    from envs.point_mass import PointMass

    env = PointMass()
    right = np.stack([np.linspace(0, 1.0, 10), np.zeros(10), np.zeros(10)], axis=-1)[None].astype(np.float32)
    left = right * np.array([-1.0, 1.0, 1.0], np.float32)
    valid = np.ones((1, 10), np.float32)
    a, b = (exploration.task_cells(env, o, valid, 1) for o in (right, left))
    both = exploration.with_cumulative_coverage(env, {}, a | b)["coverage_so_far"]
    np.testing.assert_allclose(both, (a.sum() + b.sum() - 1) / a.shape[-1])  # the origin's cell counted once
    assert exploration.task_cells(object(), right, valid, 1).shape == (1, 1) == (1, exploration.n_cells(object()))
    assert exploration.with_cumulative_coverage(object(), {"x": 1}, np.ones((1, 1), bool)) == {"x": 1}


def test_a_checkpoint_from_before_the_visited_cells_restores_with_none_visited(tmp_path):
    from ate_jax import checkpoint

    config = cfg.preset("pointmass/ate-ppo").replace(**TINY)
    trainer = make_trainer(config, make("pointmass"))
    state = trainer.init(jax.random.PRNGKey(0))
    state = state.replace(visited=state.visited.at[0, 3].set(True))
    checkpoint.save(tmp_path / "ck", 1, state.replace(visited=None), {"env": "pointmass"}, [{"iteration": 1}])
    restored, _ = checkpoint.restore(tmp_path / "ck", state, {"env": "pointmass"})
    assert not np.asarray(restored.visited).any() and restored.visited.shape == state.visited.shape
    for a, b in zip(jax.tree.leaves(restored.params), jax.tree.leaves(state.params)):
        np.testing.assert_array_equal(a, b)


def test_tuned_presets_give_both_algorithms_ate_ppos_row_with_the_named_departures():
    from ate_jax import sweep

    departures = {"policy_latent", "protagonist_old_policy", "env_variant", "pr_lr", "policy_ent_coeff"}
    departures |= {"eval_episodes", "eval_deterministic_episodes"}  # what is measured, not what is trained
    for env in ("pointmass", "navigation", "mt5", "push-wall"):
        te, ate = (cfg.preset(f"{env}/{algo}/tuned") for algo in cfg.ALGOS)
        assert te.replace(algo="ate-ppo") == ate  # one row for both
        paper = cfg.to_dict(cfg.preset(f"{env}/ate-ppo"))
        assert {k for k, v in cfg.to_dict(ate).items() if paper.get(k) != v} <= departures
        assert (ate.policy_latent, ate.protagonist_old_policy) == ("reparameterized", "rollout")
        assert sweep.base_config(env, "te-ppo", "tuned") == te
    assert cfg.preset("navigation/te-ppo/tuned").env_variant == "reference"
    assert cfg.preset("pointmass/te-ppo/tuned").env_variant == "paper"  # the sparse reward stays the default
    # the toy tasks' episodes start alike: 1 deterministic episode per task (they are identical), 100 stochastic
    for env in ("pointmass", "navigation"):
        tuned = cfg.preset(f"{env}/ate-ppo/tuned")
        assert (tuned.eval_episodes_in(True), tuned.eval_episodes_in(False)) == (1, 100)
    mt5 = cfg.preset("mt5/ate-ppo/tuned")
    assert mt5.eval_episodes_in(True) == mt5.eval_episodes_in(False) == mt5.eval_episodes
