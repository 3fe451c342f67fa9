"""transfer_params: exactly the leaves with the same path, shape and dtype come from the source."""

import jax
import jax.numpy as jnp
import numpy as np

from ate_jax import config as cfg
from ate_jax.networks import make_networks
from ate_jax.transfer import transfer_params
from tests.counting import iteration_programs

ENCODER_INPUT = "['params']['Dense_0']['kernel']"  # the encoder's first layer: one row per task


def _params(n_tasks: int, seed: int):
    config = cfg.preset("mt5/te-ppo")
    return make_networks(config, n_tasks, 39, 4).init(jax.random.PRNGKey(seed))


def test_everything_but_the_encoder_input_layer_is_copied():
    source = jax.tree.map(lambda x: x + 1.0, _params(5, 0))  # shifted: every copied leaf differs from the target's init
    target = _params(50, 1)  # MT5 -> a transfer task with 50 variations
    params, report = transfer_params(source, target)

    assert [path for path, _ in report.kept] == [f".encoder{ENCODER_INPUT}"]
    assert "(5, " in report.kept[0][1] and "(50, " in report.kept[0][1]
    assert report.unused == ()
    n_leaves = len(jax.tree.leaves(target))
    assert len(report.copied) == n_leaves - 1 and f"copied {n_leaves - 1} leaves" in report.summary()

    assert jax.tree.structure(params) == jax.tree.structure(target)
    np.testing.assert_array_equal(
        params.encoder["params"]["Dense_0"]["kernel"], target.encoder["params"]["Dense_0"]["kernel"]
    )
    np.testing.assert_array_equal(
        params.encoder["params"]["Dense_0"]["bias"], source.encoder["params"]["Dense_0"]["bias"]
    )
    for part in ("policy", "inference"):
        for got, src, tgt in zip(
            jax.tree.leaves(getattr(params, part)),
            jax.tree.leaves(getattr(source, part)),
            jax.tree.leaves(getattr(target, part)),
        ):
            np.testing.assert_array_equal(got, src)
            assert not np.array_equal(got, tgt)


def test_missing_paths_and_dtypes_are_kept_and_reported():
    source = {"a": jnp.ones(3), "b": jnp.ones(2, jnp.int32), "gone": jnp.ones(1)}
    target = {"a": jnp.zeros(3), "b": jnp.zeros(2), "new": jnp.zeros(4)}
    params, report = transfer_params(source, target)
    assert report.copied == ("['a']",)
    assert dict(report.kept) == {
        "['b']": "dtype int32 in the source, float32 in the target",
        "['new']": "not in the source",
    }
    assert report.unused == ("['gone']",)
    np.testing.assert_array_equal(params["a"], 1.0)
    np.testing.assert_array_equal(params["b"], 0.0)
    np.testing.assert_array_equal(target["a"], 0.0)  # inputs unchanged


def test_transfer_cli_fine_tunes_every_seed_of_every_source_in_one_program(tmp_path, capsys):
    """PointMass -> PointMass stands in for MT5 -> a transfer task (same code path, no MJX compile):
    the target keeps the sources' network fields, every matching leaf is copied, and both sources'
    seeds train as one vmapped call, each member from its own source's weights."""
    import json

    from experiments import train as train_cli
    from experiments import transfer
    from experiments.analyze import load_run

    tiny = ["--set", "batch_size=800", "--set", "opt_epochs=1", "--set", "eval_episodes=1", "--set", "log_every=1"]
    sources = [tmp_path / "source-a", tmp_path / "source-b"]
    for seed, source in enumerate(sources):
        args = ["--algo", "ate-ppo", "--seed", str(seed), "--out", str(source), "--set", "n_epochs=2"]
        assert train_cli.main([*args, "--set", "latent_length=3", *tiny]) == 0
    out = tmp_path / "transfer"
    traces = iteration_programs()
    froms = [flag for source in sources for flag in ("--from", str(source))]
    args = [*froms, "--task", "pointmass", "--epochs", "2", "--seeds", "2", "--out", str(out), *tiny]
    assert transfer.main(args) == 0
    assert iteration_programs() == traces + 1  # both sources' seeds in one compile

    source_params = [load_run(source, "--from")[1] for source in sources]
    for k, folder in enumerate(("pointmass-from-ate-ppo-s0", "pointmass-from-ate-ppo-s1")):
        moved = json.loads((out / folder / "transfer.json").read_text())
        assert moved["source"] == str(sources[k]) and moved["source_seed"] == k
        assert moved["kept"] == [] and any(p.startswith(".policy") for p in moved["copied"])
        t = json.loads((out / folder / "table.json").read_text())
        assert t["source_algo"] == "ate-ppo" and t["fine_tune_algo"] == "te-ppo" and t["seeds"] == 2
        assert t["eval_return_det"]["n"] == 2 and t["paper_return"] is None  # no PointMass transfer row
        for seed in ("s0", "s1"):
            run = out / folder / "te-ppo" / seed
            saved = json.loads((run / "config.json").read_text())
            assert saved["config"]["latent_length"] == 3 and saved["config"]["n_epochs"] == 2  # the source's, --epochs
            tuned = load_run(run, "--run")[1].policy
            own, other = (
                sum(float(np.abs(a - b).sum()) for a, b in zip(jax.tree.leaves(tuned), jax.tree.leaves(p.policy)))
                for p in (source_params[k], source_params[1 - k])
            )
            assert own < other, (folder, seed, own, other)  # fine-tuned from its own source

    # a target whose observations differ from the source's cannot take its weights
    capsys.readouterr()
    assert transfer.main(["--from", str(sources[0]), "--task", "navigation", "--out", str(tmp_path / "nav")]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err.startswith("error: --task navigation: obs / action sizes 2 / 2, the source's 3 / 2") and "\n" not in err
    ), err


def test_sources_fine_tuned_together_must_share_their_networks_and_names():
    import pytest

    from ate_jax.cli import UsageError
    from experiments.transfer import check_shared_networks, source_folders

    te, ate = cfg.preset("pointmass/te-ppo"), cfg.preset("pointmass/ate-ppo")  # latent 2 against 4
    with pytest.raises(
        UsageError, match="^--from b: latent_length=4, the first source's 2: sources fine-tuned together"
    ):
        check_shared_networks(["a", "b"], [te, ate])
    check_shared_networks(["a", "b"], [te, ate.replace(latent_length=2)])
    assert source_folders("push-wall", ["a", "b"], ["te-ppo", "ate-ppo"], [0, 0]) == [
        "push-wall-from-te-ppo",
        "push-wall-from-ate-ppo",
    ]
    assert source_folders("push-wall", ["a", "b"], ["te-ppo", "te-ppo"], [0, 1])[1] == "push-wall-from-te-ppo-s1"
    with pytest.raises(UsageError, match="^--from b: same algorithm and seed as --from a"):
        source_folders("push-wall", ["a", "b"], ["te-ppo", "te-ppo"], [2, 2])


def test_a_source_that_is_not_a_run_folder_is_named_by_its_flag(tmp_path, capsys):
    from experiments import transfer

    for source, why in ((tmp_path / "missing", "not a folder"), (tmp_path, "no config.json")):
        assert transfer.main(["--from", str(source), "--task", "push-wall"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"error: --from {source}: {why}") and "\n" not in err, err
