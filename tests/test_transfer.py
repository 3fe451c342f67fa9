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
    np.testing.assert_array_equal(params.encoder["params"]["Dense_0"]["kernel"], target.encoder["params"]["Dense_0"]["kernel"])
    np.testing.assert_array_equal(params.encoder["params"]["Dense_0"]["bias"], source.encoder["params"]["Dense_0"]["bias"])
    for part in ("policy", "inference"):
        for got, src, tgt in zip(jax.tree.leaves(getattr(params, part)), jax.tree.leaves(getattr(source, part)), jax.tree.leaves(getattr(target, part))):
            np.testing.assert_array_equal(got, src)
            assert not np.array_equal(got, tgt)


def test_missing_paths_and_dtypes_are_kept_and_reported():
    source = {"a": jnp.ones(3), "b": jnp.ones(2, jnp.int32), "gone": jnp.ones(1)}
    target = {"a": jnp.zeros(3), "b": jnp.zeros(2), "new": jnp.zeros(4)}
    params, report = transfer_params(source, target)
    assert report.copied == ("['a']",)
    assert dict(report.kept) == {"['b']": "dtype int32 in the source, float32 in the target", "['new']": "not in the source"}
    assert report.unused == ("['gone']",)
    np.testing.assert_array_equal(params["a"], 1.0)
    np.testing.assert_array_equal(params["b"], 0.0)
    np.testing.assert_array_equal(target["a"], 0.0)  # inputs unchanged
