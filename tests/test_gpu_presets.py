"""rollouts_per_iteration and the `<env>/<algo>/gpu` presets: k paper batches per rollout, one update per slice."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ate_jax import checkpoint, sweep
from ate_jax import config as cfg
from ate_jax import train as train_mod
from ate_jax.config import preset
from ate_jax.rollout import Batch, rollout
from ate_jax.train import combine_slice_metrics, make_train, make_trainer, split_rollout
from envs import make

TINY = dict(batch_size=800, n_epochs=2, opt_epochs=2, log_every=2, pr_batch_size=4, ad_batch_size=4, inf_batch_size=4)


def param_sum(tree) -> float:
    return float(sum(np.asarray(x, np.float64).sum() for x in jax.tree.leaves(tree)))


# The params' float64 sum after this file's `_run`, recorded BEFORE rollouts_per_iteration existed (commit 05e98d2,
# whose Trainer.iteration did the rollout and the update in one function) under tests/conftest.py's XLA flags, on
# x86_64 CPU, jax 0.10.2. XLA's CPU code differs with the host's vector units, so the bits differ from host to host;
# the three hosts whose bits were recorded (the first, an AVX2-only and an AVX-512 AMD EPYC) all gave these sums
# to rtol 1e-5.
# SUM_RTOL = 1e-4 leaves a 10x margin over that for a new host's rounding (the AMD EPYC this was written on: 2e-8).
# It is a coarse check across commits: on pointmass/ate-ppo, swapping two of the update's keys moves the sum by
# 1.9e-4 and rollouts_per_iteration=2 by 1e-2. The bitwise claim is checked in-process instead, against
# `_single_rollout_train` below, which the swapped keys fail.
RECORDED = {
    "pointmass/ate-ppo": -11.35571395867737,
    "pointmass/te-ppo": -5.063933236659068,
    "navigation/ate-ppo": -10.497891097715183,  # MLP critic and the rollout old policy: the other branches
}
SUM_RTOL = 1e-4
EXTRA = {"navigation/ate-ppo": dict(batch_size=600, baseline="mlp", protagonist_old_policy="rollout")}


# the recording predates the presets' tanh inference std: the runs keep the std they were recorded with
RECORDED_WITH = dict(inference_std="learned")


def _config(name, **changes):
    return preset(name).replace(**{**TINY, **RECORDED_WITH, **EXTRA.get(name, {}), **changes})


def _run(name, **changes):
    config = _config(name, **changes)
    return jax.jit(make_train(config, make(name.split("/")[0])))(jax.random.PRNGKey(7))


def _single_rollout_train(config, env):
    """05e98d2's trainer, rebuilt from today's parts: each iteration splits state.key in 8 (next key, rollout key,
    the update's six), rolls out with the params and updates on the whole batch once; no slicing, no scan."""
    trainer = make_trainer(config, env)

    def iteration(state, _):
        keys = jax.random.split(state.key, 8)
        batch = rollout(trainer.networks, state.params, trainer.env, keys[1], sharding=trainer.env_sharding)
        new_state, metrics = trainer.update_on_batch(state, batch, keys[2:])
        visited, metrics = trainer.explored_so_far(state, batch, metrics)
        return new_state.replace(key=keys[0], iteration=state.iteration + 1, visited=visited), metrics

    return lambda key: jax.lax.scan(iteration, trainer.init(key), None, length=trainer.config.n_epochs)


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_one_rollout_per_iteration_reproduces_the_single_rollout_trainer_bit_for_bit(name):
    state, metrics = _run(name)
    # against the recording from 05e98d2, on any host (see SUM_RTOL)
    np.testing.assert_allclose(param_sum(state.params), RECORDED[name], rtol=SUM_RTOL)
    # bit for bit against the single-rollout iteration, compiled in this process with the same flags
    ref_state, ref_metrics = jax.jit(_single_rollout_train(_config(name), make(name.split("/")[0])))(
        jax.random.PRNGKey(7)
    )
    assert jax.tree.structure(state) == jax.tree.structure(ref_state)
    assert jax.tree.structure(metrics) == jax.tree.structure(ref_metrics)
    for a, b in zip(jax.tree.leaves((state, metrics)), jax.tree.leaves((ref_state, ref_metrics))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_two_rollouts_per_iteration_train_with_finite_metrics_and_count_every_slice():
    k, config = 2, _config("pointmass/ate-ppo", rollouts_per_iteration=2)
    env = make("pointmass")
    trainer = make_trainer(config, env)
    assert trainer.env.n_envs == k * trainer.derived.n_episodes == 16
    before = train_mod.TRACE_COUNT["iteration"]
    state, metrics = jax.jit(make_train(config, env))(jax.random.PRNGKey(7))
    assert train_mod.TRACE_COUNT["iteration"] - before == 1
    assert bool(metrics.all_finite.all())
    assert all(bool(np.all(np.isfinite(x))) for x in jax.tree.leaves(metrics) if np.asarray(x).dtype != bool)
    assert int(state.iteration) == 2 and int(state.env_steps) == 2 * k * config.batch_size
    np.testing.assert_array_equal(metrics.env_steps, [k * config.batch_size, 2 * k * config.batch_size])
    assert metrics.train_return.shape == (2, 4)
    single, _ = _run("pointmass/ate-ppo")  # the same key, one slice per rollout: trains differently
    assert any(not np.array_equal(a, b) for a, b in zip(jax.tree.leaves(state.params), jax.tree.leaves(single.params)))


def test_an_iteration_updates_on_each_slice_in_turn():
    """iteration == rollout, split, update_on_batch on slice 0 then slice 1 (threaded state, the rollout's
    policy as the ratio's old policy), with its keys."""
    k, config = 2, _config("pointmass/te-ppo", rollouts_per_iteration=2)
    trainer = make_trainer(config, make("pointmass"))
    state = trainer.init(jax.random.PRNGKey(1))
    new_state, metrics = jax.jit(trainer.iteration)(state)

    keys = jax.random.split(state.key, 2 + train_mod.N_UPDATE_KEYS * k)
    batch = rollout(trainer.networks, state.params, trainer.env, keys[1])
    slices = split_rollout(batch, trainer.derived.n_tasks, k)
    update = jax.jit(trainer.update_on_batch)
    s, per_slice = state, []
    for j in range(k):
        s, m = update(s, jax.tree.map(lambda x: x[j], slices), keys[2 + 6 * j : 8 + 6 * j], behaviour=state.params)
        per_slice.append(m)
    # slice 1's ratio is against the rollout's policy, not the one slice 0's update left
    after_first, _ = update(state, jax.tree.map(lambda x: x[0], slices), keys[2:8])
    stale, _ = update(after_first, jax.tree.map(lambda x: x[1], slices), keys[8:14])
    assert any(
        not np.allclose(a, b, rtol=1e-4, atol=1e-6)
        for a, b in zip(jax.tree.leaves(stale.params.policy), jax.tree.leaves(s.params.policy))
    )
    for a, b in zip(jax.tree.leaves(new_state.params), jax.tree.leaves(s.params)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(new_state.key, keys[0])
    assert int(new_state.iteration) == 1 and int(new_state.env_steps) == int(s.env_steps) == k * config.batch_size
    # update figures averaged over the slices; train_return over all the rollout's episodes
    np.testing.assert_allclose(
        metrics.protagonist.loss, np.mean([m.protagonist.loss for m in per_slice]), rtol=1e-4, atol=1e-6
    )
    np.testing.assert_allclose(metrics.train_return, np.mean([m.train_return for m in per_slice], axis=0), rtol=1e-5)
    np.testing.assert_allclose(metrics.mutual_information, per_slice[-1].mutual_information, rtol=1e-4, atol=1e-6)


def test_split_rollout_gives_every_slice_every_task_equally():
    n_tasks, k, m = 3, 4, 2
    e = n_tasks * k * m
    task_id = jnp.repeat(jnp.arange(n_tasks, dtype=jnp.int32), k * m)  # compose's task-major layout
    episode = jnp.arange(e)
    fake = Batch(
        obs=jnp.stack([episode, task_id], -1)[:, None, :].astype(jnp.float32) * jnp.ones((1, 5, 1)),
        actions=jnp.zeros((e, 5, 1)),
        rewards=jnp.zeros((e, 5)),
        valid=jnp.ones((e, 5)),
        terminated=jnp.zeros((e, 5), bool),
        truncated=jnp.zeros((e, 5), bool),
        success=jnp.zeros((e, 5), bool),
        task_id=task_id,
        latent=episode[:, None] * jnp.ones((1, 2)),
        latent_noise=jnp.zeros((e, 2)),
        env_terms={"distance/a": episode.astype(jnp.float32)},
    )
    slices = split_rollout(fake, n_tasks, k)
    assert slices.obs.shape == (k, n_tasks * m, 5, 2) and slices.task_id.shape == (k, n_tasks * m)
    seen = []
    for j in range(k):
        np.testing.assert_array_equal(slices.task_id[j], np.repeat(np.arange(n_tasks), m))  # the paper batch's layout
        ep = np.asarray(slices.obs[j, :, 0, 0]).astype(int)
        np.testing.assert_array_equal(np.asarray(task_id)[ep], slices.task_id[j])  # each episode moved with its fields
        np.testing.assert_array_equal(slices.obs[j, :, :, 1], np.asarray(slices.task_id[j])[:, None] * np.ones(5))
        np.testing.assert_array_equal(slices.latent[j, :, 0], ep)
        np.testing.assert_array_equal(slices.env_terms["distance/a"][j], ep)
        seen += list(ep)
    assert sorted(seen) == list(range(e))  # every episode in exactly one slice
    with pytest.raises(ValueError, match="do not split"):
        split_rollout(fake, n_tasks, 5)


def test_a_real_rollout_splits_into_slices_laid_out_as_the_paper_batch():
    config = _config("navigation/te-ppo", batch_size=600, rollouts_per_iteration=3)
    env = make("navigation")
    trainer, paper = make_trainer(config, env), make_trainer(config.replace(rollouts_per_iteration=1), env)
    state = trainer.init(jax.random.PRNGKey(0))
    batch = rollout(trainer.networks, state.params, trainer.env, jax.random.PRNGKey(1))
    slices = split_rollout(batch, trainer.derived.n_tasks, 3)
    assert batch.task_id.shape == (3 * paper.env.n_envs,)
    for j in range(3):
        np.testing.assert_array_equal(slices.task_id[j], paper.env.task_ids)
    per_task = lambda x: np.asarray(x).reshape(trainer.derived.n_tasks, -1).mean(axis=1)  # as Trainer._metrics
    np.testing.assert_allclose(
        per_task(batch.rewards.sum(1)), np.mean([per_task(slices.rewards[j].sum(1)) for j in range(3)], 0), rtol=1e-5
    )


def test_combine_slice_metrics_averages_figures_requires_flags_everywhere_and_keeps_the_last_state():
    trainer = make_trainer(_config("pointmass/ate-ppo"), make("pointmass"))
    state = trainer.init(jax.random.PRNGKey(0))
    keys = jax.random.split(jax.random.PRNGKey(1), 6)
    batch = rollout(trainer.networks, state.params, trainer.env, jax.random.PRNGKey(2))
    _, m = jax.jit(trainer.update_on_batch)(state, batch, keys)
    stacked = jax.tree.map(lambda x: jnp.stack([x, x]), m)
    stacked = stacked.replace(
        env_steps=jnp.array([800, 1600]),
        kl=jnp.array([1.0, 3.0]),
        mutual_information=jnp.array([5.0, 7.0]),
        all_finite=jnp.array([True, False]),
    )
    out = combine_slice_metrics(stacked)
    assert int(out.env_steps) == 1600 and float(out.kl) == 2.0 and float(out.mutual_information) == 7.0
    assert not bool(out.all_finite) and bool(out.finite["rollout"]["reward"])


def test_every_gpu_preset_keeps_the_paper_total_env_steps_and_update_batch():
    n_tasks = {"pointmass": 4, "navigation": 3, "mt5": 5}
    expected_k = {"pointmass": 8, "navigation": 8, "mt5": 50}
    gpu_names = [n for n in cfg.preset_names() if n.endswith("/gpu")]
    assert sorted(gpu_names) == sorted(f"{e}/{a}/gpu" for e in n_tasks for a in cfg.ALGOS)
    for name in gpu_names + ["push-wall/ate-ppo/gpu", "faucet-open/te-ppo/gpu"]:
        env, algo, _ = name.split("/")
        table = env if env in n_tasks else "mt5"
        gpu, paper = preset(name), preset(f"{env}/{algo}")
        k = gpu.rollouts_per_iteration
        assert k == expected_k[table] and gpu.n_epochs == paper.n_epochs // k
        assert gpu.n_epochs * k * gpu.batch_size == paper.n_epochs * paper.batch_size == gpu.total_env_steps
        assert gpu.batch_size == paper.batch_size and paper.rollouts_per_iteration == 1
        assert gpu.replace(rollouts_per_iteration=1, n_epochs=paper.n_epochs) == paper  # nothing else differs
        derived = cfg.validate(cfg.resolve(gpu), n_tasks[table], 500 if table == "mt5" else 100)
        assert derived.episodes_per_task == 10 and derived.rollout_episodes_per_task == 10 * k
    mt5 = cfg.validate(preset("mt5/ate-ppo/gpu"), 5, 500)
    assert (preset("mt5/ate-ppo/gpu").n_epochs, mt5.n_tasks * mt5.rollout_episodes_per_task) == (20, 2500)
    assert (preset("pointmass/te-ppo/gpu").n_epochs, preset("navigation/ate-ppo/gpu").n_epochs) == (75, 50)


@pytest.mark.parametrize("name", ["mt5/ate-ppo/cpu", "mt5/gpu", "mars/te-ppo/gpu", "mt5/ate-ppo/gpu/x", "pointmass"])
def test_unknown_presets_fail_with_one_line_listing_the_valid_ones(name):
    with pytest.raises(cfg.ConfigError) as e:
        preset(name)
    message = str(e.value)
    assert "\n" not in message and f"unknown preset {name!r}" in message
    assert "mt5/ate-ppo/gpu" in message and "pointmass/te-ppo" in message


@pytest.mark.parametrize("value", [0, -1, 2.0, True, "2"])
def test_bad_rollouts_per_iteration_fails_in_validate_naming_the_field(value):
    with pytest.raises(cfg.ConfigError, match=r"^rollouts_per_iteration="):
        cfg.validate(preset("pointmass/ate-ppo").replace(rollouts_per_iteration=value), 4, 100)
    with pytest.raises(cfg.ConfigError, match="rollouts_per_iteration"):
        make_trainer(_config("pointmass/ate-ppo", rollouts_per_iteration=value), make("pointmass"))


def test_rollouts_per_iteration_parses_from_set():
    assert cfg.parse_value("rollouts_per_iteration", "8") == 8
    with pytest.raises(cfg.ConfigError, match="rollouts_per_iteration='2.5': expected an integer"):
        cfg.parse_value("rollouts_per_iteration", "2.5")


def test_configs_from_before_the_field_restore(tmp_path):
    """Run folders and checkpoints written before rollouts_per_iteration existed have no such key."""
    config = _config("pointmass/ate-ppo")
    old = {k: v for k, v in cfg.to_dict(config).items() if k != "rollouts_per_iteration"}
    assert cfg.to_dict(config) == old  # a config at the default serialises as before
    assert cfg.from_dict(old) == config and cfg.from_dict(old).rollouts_per_iteration == 1
    gpu = preset("mt5/ate-ppo/gpu")
    assert cfg.to_dict(gpu)["rollouts_per_iteration"] == 50 and cfg.from_dict(cfg.to_dict(gpu)) == gpu
    # a checkpoint whose meta holds the old config restores against the current one (runner.checkpoint_meta's check)
    trainer = make_trainer(cfg.from_dict(old), make("pointmass"))
    state = trainer.init(jax.random.PRNGKey(0))
    checkpoint.save(
        tmp_path / "ck",
        1,
        state,
        {"env": "pointmass", "algo": "ate-ppo", "config": old},
        [{"iteration": 1, "env_steps": 800}],
    )
    restored, _ = checkpoint.restore(
        tmp_path / "ck", state, {"env": "pointmass", "config": cfg.to_dict(trainer.config)}
    )
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(state)):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(checkpoint.CheckpointError, match="differs in rollouts_per_iteration"):
        checkpoint.restore(tmp_path / "ck", state, {"config": cfg.to_dict(config.replace(rollouts_per_iteration=2))})


def test_sweep_gpu_protocol_uses_the_gpu_presets():
    assert "gpu" in sweep.PROTOCOLS
    for env in ("pointmass", "navigation", "mt5", "push-wall"):
        for algo in cfg.ALGOS:
            assert sweep.base_config(env, algo, "gpu") == preset(f"{env}/{algo}/gpu")
            assert sweep.base_config(env, algo, "paper") == preset(f"{env}/{algo}")
    assert sweep.base_config("navigation", "te-ppo", "matched") == preset("navigation/ate-ppo").replace(algo="te-ppo")
    groups = sweep.plan("mt5", ["te-ppo", "ate-ppo"], [0, 1], {}, "gpu")
    assert [g.config.rollouts_per_iteration for g in groups] == [50, 50] and all(
        g.config.n_epochs == 20 for g in groups
    )
    with pytest.raises(cfg.ConfigError, match="expected one of paper, matched, gpu"):
        sweep.base_config("mt5", "te-ppo", "fast")
