"""rollouts_per_iteration and the `<env>/<algo>/gpu` presets: k paper batches per rollout, one update per slice."""
import hashlib
import platform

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


def digest(tree) -> str:
    h = hashlib.sha256()
    for leaf in jax.tree.leaves(tree):
        a = np.asarray(leaf)
        h.update(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def param_sum(tree) -> float:
    return float(sum(np.asarray(x, np.float64).sum() for x in jax.tree.leaves(tree)))


# Recorded BEFORE rollouts_per_iteration existed (commit 05e98d2, whose Trainer.iteration did the rollout and the
# update in one function), by this file's `_run` under tests/conftest.py's XLA flags, on x86_64 CPU, jax 0.10.2:
# the params' float64 sum, then one (params, TrainState, stacked Metrics) sha256 triple per host recorded. XLA's CPU
# code differs with the host's vector units, so the bits do too: the first host's triples (and a second TrainState
# digest of navigation/ate-ppo, with the same params and metrics, from 05e98d2 itself on 2026-12-16), then those of
# an AVX2-only AMD EPYC (05e98d2 and this trainer both gave them there, 2026-12-18), then those of an AVX-512 AMD
# EPYC (family 25 model 17; 05e98d2 and this trainer both gave them there under this conftest's flags, 2026-12-21).
# A host with other bits fails here until its triple, from 05e98d2, is added.
RECORDED_ON = ("0.10.2", "x86_64")
RECORDED = {
    "pointmass/ate-ppo": (-11.35571395867737, [
        ("7b18a328b6d7c1ec584efbc49dff6f5d1148e6fa6837b6eccb4e51616ac2aa18",
         "1746fa18d43f5b219873bc6fcf2d647375239b483b29578309bf14dff1a374a1",
         "e42982af892116f7108244010d66599b29ddf5d4c676db6c06a07351d7f1ce44"),
        ("b2aff46762d21827768e20c39632d60dad5269a1aee9cdc3d1348702e84b5e45",
         "2fe57feaac4ee117a3210d3ccfa678c7550b32a017812ccc9b288d1ad5efd70a",
         "8442bf0f9db7a078c7e78e2cec7049bd7f2ab824afaf15aaf91764f324ee696d"),
        ("1b4406b410956c42f5be4af1b7682ae8e9549fbb534b655d3db0f1b843b8a1cd",
         "8b1bbae663c6814e618ed1603fc0a266a3496211effe05c68c95a1618f32b58e",
         "65b5ab388d26639ba834d95bf2491ced06d11282be7249dfb41b1f440ca03370"),
    ]),
    "pointmass/te-ppo": (-5.063933236659068, [
        ("55e08df8e11907203224c1de76176780cd92bab25c786010ca3f67d2aeede545",
         "3226f483f4e6338ec37ac674589b22cdf833060eae95bcc233283cbe36478b97",
         "114b28fa76c724bf74235b32311bc536876a9439a132256aef5618fdbb335ba2"),
        ("fa14779378af697318813d7f2c003ada2466a9a3d0eb1a0b7c6df61b38a9d4f8",
         "43234d6bbf019c1d090d1ccfd48865e65d1a7598673f7e035daa07d8ebfa043a",
         "512637366dea64c1bce34da9b56c6b2c8230332dd4045543589f8b6b78eb4b96"),
        ("f737c050522a1647868bcfe9fc0674b24437455732735fa5c10b3c6ce331b781",
         "7b3689cd1c4a294526ad0bdd94e5af060c1e62d99c0e877766b969b79d431ba9",
         "6acccde536f0ce58be373b9f01cec4faaaa669e21a535e179503622021ccd96c"),
    ]),
    "navigation/ate-ppo": (-10.497891097715183, [  # MLP critic and the rollout old policy: the other branches
        ("cafd71f86b79f104986dc291d1403a15ef35583468713d99c3e6ce4eea567c4c",
         "b1e6b74cc9251f52e69c5e23f2ce4473b1bb2ac2533f9b66c324ec35eb40cea5",
         "c07a60ae76ab2109160339ad4fcd709f3ce826df4ebe51af39d6b219cec99e35"),
        ("cafd71f86b79f104986dc291d1403a15ef35583468713d99c3e6ce4eea567c4c",
         "488376419fe546777ec1bc8481c0596e42302a744c0496a922d06420c853ce32",
         "c07a60ae76ab2109160339ad4fcd709f3ce826df4ebe51af39d6b219cec99e35"),
        ("effdf7963cac200548e025a96fa45b25753913de16e7d44b0649aea9495cd35e",
         "09009789b20eb699d246a365e9310eb8275e02687cb99d99eaeb86c045e55c65",
         "883b720a5d8224e56e70e881fc4e2b66b85a0445a08626e766b48e3cbbce8b7e"),
        ("4c55e70f1c421c28bdad26e86e9330c7669c532d0fb441913765973c608395ea",
         "93f9cb0ba10b449ed94905930eec2b1bd3893d2231deef53f6e86190c4e7f95a",
         "4a8bc0326b252d83f35d2dd6dbfd35c63cad9aefc092813b969145bc2d67d980"),
    ]),
}
EXTRA = {"navigation/ate-ppo": dict(batch_size=600, baseline="mlp", protagonist_old_policy="rollout")}


def _config(name, **changes):
    return preset(name).replace(**{**TINY, **EXTRA.get(name, {}), **changes})


def _run(name, **changes):
    config = _config(name, **changes)
    return jax.jit(make_train(config, make(name.split("/")[0])))(jax.random.PRNGKey(7))


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_one_rollout_per_iteration_reproduces_the_single_rollout_trainer_bit_for_bit(name):
    state, metrics = _run(name)
    total, recordings = RECORDED[name]
    np.testing.assert_allclose(param_sum(state.params), total, rtol=1e-5)  # anywhere
    if (jax.__version__, platform.machine()) != RECORDED_ON:
        pytest.skip(f"bitwise digests recorded on jax {RECORDED_ON[0]} / {RECORDED_ON[1]}")
    assert (digest(state.params), digest(state), digest(metrics)) in recordings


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
    assert any(not np.allclose(a, b, rtol=1e-4, atol=1e-6) for a, b in zip(jax.tree.leaves(stale.params.policy), jax.tree.leaves(s.params.policy)))
    for a, b in zip(jax.tree.leaves(new_state.params), jax.tree.leaves(s.params)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(new_state.key, keys[0])
    assert int(new_state.iteration) == 1 and int(new_state.env_steps) == int(s.env_steps) == k * config.batch_size
    # update figures averaged over the slices; train_return over all the rollout's episodes
    np.testing.assert_allclose(metrics.protagonist.loss, np.mean([m.protagonist.loss for m in per_slice]), rtol=1e-4, atol=1e-6)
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
    np.testing.assert_allclose(per_task(batch.rewards.sum(1)), np.mean([per_task(slices.rewards[j].sum(1)) for j in range(3)], 0), rtol=1e-5)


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
    expected_k = {"pointmass": 8, "navigation": 8, "mt5": 20}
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
    assert (preset("mt5/ate-ppo/gpu").n_epochs, mt5.n_tasks * mt5.rollout_episodes_per_task) == (50, 1000)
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
    assert cfg.to_dict(gpu)["rollouts_per_iteration"] == 20 and cfg.from_dict(cfg.to_dict(gpu)) == gpu
    # a checkpoint whose meta holds the old config restores against the current one (runner.checkpoint_meta's check)
    trainer = make_trainer(cfg.from_dict(old), make("pointmass"))
    state = trainer.init(jax.random.PRNGKey(0))
    checkpoint.save(tmp_path / "ck", 1, state, {"env": "pointmass", "algo": "ate-ppo", "config": old}, [{"iteration": 1, "env_steps": 800}])
    restored, _ = checkpoint.restore(tmp_path / "ck", state, {"env": "pointmass", "config": cfg.to_dict(trainer.config)})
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
    assert [g.config.rollouts_per_iteration for g in groups] == [20, 20] and all(g.config.n_epochs == 50 for g in groups)
    with pytest.raises(cfg.ConfigError, match="expected one of paper, matched, gpu"):
        sweep.base_config("mt5", "te-ppo", "fast")
