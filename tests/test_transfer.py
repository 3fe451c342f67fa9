"""transfer_params: exactly the leaves with the same path, shape and dtype come from the source."""

import jax
import jax.numpy as jnp
import numpy as np

from ate_jax import config as cfg
from ate_jax.networks import make_networks
from ate_jax.transfer import transfer_params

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


def test_transfer_cli_fine_tunes_every_seed_from_the_source(tmp_path, capsys):
    """PointMass -> PointMass stands in for MT5 -> a transfer task (same code path, no MJX compile):
    the target keeps the source's network fields, every matching leaf is copied, seeds are vmapped."""
    import json

    from ate_jax.train import TRACE_COUNT
    from experiments import train as train_cli
    from experiments import transfer

    tiny = ["--set", "batch_size=800", "--set", "opt_epochs=1", "--set", "eval_episodes=1", "--set", "log_every=1"]
    source = tmp_path / "source"
    assert (
        train_cli.main(
            ["--algo", "ate-ppo", "--out", str(source), "--set", "n_epochs=2", "--set", "latent_length=3", *tiny]
        )
        == 0
    )
    out = tmp_path / "transfer"
    traces = TRACE_COUNT["iteration"]
    assert (
        transfer.main(
            ["--from", str(source), "--task", "pointmass", "--epochs", "2", "--seeds", "2", "--out", str(out), *tiny]
        )
        == 0
    )
    assert TRACE_COUNT["iteration"] == traces + 1  # both seeds in one compile
    moved = json.loads((out / "transfer.json").read_text())
    assert (
        moved["kept"] == []
        and any(p.startswith(".inference") for p in moved["copied"])
        and any(p.startswith(".policy") for p in moved["copied"])
    )
    t = json.loads((out / "table.json").read_text())
    assert t["source_algo"] == "ate-ppo" and t["fine_tune_algo"] == "te-ppo" and t["seeds"] == 2
    assert t["eval_return_det"]["n"] == 2 and t["paper_return"] is None  # the paper has no PointMass transfer row
    for seed in ("s0", "s1"):
        saved = json.loads((out / "te-ppo" / seed / "config.json").read_text())
        assert (
            saved["config"]["latent_length"] == 3 and saved["config"]["n_epochs"] == 2
        )  # the source's shape, --epochs

    # a target whose observations differ from the source's cannot take its weights
    capsys.readouterr()
    assert transfer.main(["--from", str(source), "--task", "navigation", "--out", str(tmp_path / "nav")]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err.startswith("error: --task navigation: obs / action sizes 2 / 2, the source's 3 / 2") and "\n" not in err
    ), err


def test_a_source_that_is_not_a_run_folder_is_named_by_its_flag(tmp_path, capsys):
    from experiments import transfer

    for source, why in ((tmp_path / "missing", "not a folder"), (tmp_path, "no config.json")):
        assert transfer.main(["--from", str(source), "--task", "push-wall"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"error: --from {source}: {why}") and "\n" not in err, err
