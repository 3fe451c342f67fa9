"""The env's diagnostics (EnvState.metrics) reach the metrics as `env/<term>/<task>`."""

import jax
import jax.numpy as jnp
import numpy as np

from ate_jax.config import preset
from ate_jax.logging import flatten_metrics
from ate_jax.rollout import rollout
from ate_jax.train import make_trainer
from envs import make
from envs.base import TaskSet, concatenate_terms, task_terms

TINY = dict(batch_size=800, n_epochs=1, opt_epochs=1, log_every=1, pr_batch_size=4, ad_batch_size=4, inf_batch_size=4)


class _Layout:
    """A batch of two envs of task 1 and one of task 2, of three tasks."""

    tasks = TaskSet(("a", "b", "c"))
    task_ids = jnp.asarray([1, 1, 2], jnp.int32)


def test_task_terms_names_every_term_per_task_held_and_a_tasks_own_terms_only_for_it():
    metrics = {"distance": jnp.arange(3.0), "b": {"grip": jnp.ones(3, bool)}}
    terms = jax.jit(lambda m: task_terms(m, _Layout()))(metrics)  # the layout is static under a trace too
    assert sorted(terms) == ["distance/b", "distance/c", "grip/b"]
    np.testing.assert_array_equal(terms["distance/c"], [0.0, 1.0, 2.0])
    assert terms["grip/b"].dtype == jnp.float32


def test_concatenate_terms_keeps_every_key_zero_where_a_batch_lacks_it():
    out = concatenate_terms([{"x/a": jnp.ones(2)}, {"y/b": jnp.full(3, 2.0)}], [jnp.zeros(2), jnp.zeros(3)])
    np.testing.assert_array_equal(out["x/a"], [1, 1, 0, 0, 0])
    np.testing.assert_array_equal(out["y/b"], [0, 0, 2, 2, 2])


def test_pointmass_distance_term_is_the_dense_rewards_episode_mean_per_task():
    """Reference PointMass pays -distance per step (plus a bonus on success): the logged distance is
    its negative per-step mean, over each task's episodes."""
    trainer = make_trainer(preset("pointmass/te-ppo").replace(**TINY), make("pointmass", variant="reference"))
    state = trainer.init(jax.random.PRNGKey(0))
    batch = rollout(trainer.networks, state.params, trainer.env, jax.random.PRNGKey(1))
    names = trainer.base_env.tasks.names
    assert sorted(batch.env_terms) == sorted(f"{t}/{n}" for t in ("distance", "reached") for n in names)
    per_step = -(batch.rewards.sum(axis=1) / batch.valid.sum(axis=1))
    clean = ~np.asarray(batch.success.any(axis=1))
    for k, name in enumerate(names):
        mine = clean & (np.asarray(batch.task_id) == k)
        assert mine.sum() > 0
        np.testing.assert_allclose(batch.env_terms[f"distance/{name}"][mine], per_step[mine], rtol=1e-5)
    _, metrics = jax.jit(trainer.run, static_argnums=1)(state, 1)
    row = flatten_metrics(metrics, names)[0]
    for name in names:
        assert np.isfinite(row[f"env/distance/{name}"]) and 0 <= row[f"env/reached/{name}"] <= 1


def test_csv_sink_resumed_keeps_the_files_columns(tmp_path):
    from ate_jax.logging import CsvSink

    path = tmp_path / "metrics.csv"
    first = CsvSink(path)
    first.write([{"env_steps": 1.0, "train_return/mean": 2.0}])
    first.close()
    resumed = CsvSink(path)  # a run resumed by newer code, which logs a column more
    resumed.write([{"env_steps": 3.0, "train_return/mean": 4.0, "env/distance/up": 5.0}])
    resumed.close()
    assert path.read_text().splitlines() == ["env_steps,train_return/mean", "1.0,2.0", "3.0,4.0"]
