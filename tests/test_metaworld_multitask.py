"""Several scenes as one task set: batch layout, and one training iteration through the trainer."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ate_jax.config import preset
from ate_jax.train import make_trainer
from envs.metaworld.catalog import make_task
from envs.metaworld.multitask import MultiSceneTasks
from envs.wrappers import compose

pytestmark = pytest.mark.mjx  # needs Meta-World / MuJoCo MJX scenes, compile-heavy on CPU: `make test-fast` skips it

SHORT = 20  # steps per episode: enough to exercise everything, cheap on CPU
# MJX's own Cholesky (LAPACK) compiles in about 0.6x the time of the CPU default's unrolled one; the split-programs test
# compares two programs of the same physics, and tests/test_mjx_swaps.py checks the two Cholesky kinds replay alike
FAST = dict(cholesky="lapack")


@pytest.fixture(scope="module")
def two_scenes():
    # two drawer-open scenes with different variation tables stand in for two tasks (drawer-open: a scene that
    # compiles sooner than push)
    return MultiSceneTasks(
        (make_task("drawer-open", **FAST), make_task("drawer-open", n_variations=3, variation_seed=1, **FAST)),
        max_episode_steps=SHORT,
    )


def test_batch_is_task_major(two_scenes):
    """Its scenes step in the training iteration below (every task's episodes run to the limit there)."""
    batch = compose(two_scenes, 2)
    assert batch.n_envs == 4 and batch.max_episode_steps == SHORT
    np.testing.assert_array_equal(batch.task_ids, [0, 0, 1, 1])
    state = jax.jit(batch.reset)(jax.random.PRNGKey(0))
    assert state.obs.shape == (4, 39)
    goals = np.asarray(state.obs[:, 36:39])
    np.testing.assert_allclose(goals[0], goals[1])  # scene 0 has one variation


def test_physics_batches_group_consecutive_tasks_of_one_plan_or_scene():
    from envs.metaworld.catalog import MT5, make_mt5
    from envs.metaworld.multitask import physics_batches

    scenes = make_mt5().scenes
    named = lambda mode: [[MT5[i] for i in b] for b in physics_batches(scenes, mode)]
    assert named("plan") == [["push"], ["window-open", "window-close"], ["drawer-open"], ["drawer-close"]]
    assert named("scene") == [["push"], ["window-open", "window-close"], ["drawer-open", "drawer-close"]]
    assert named("task") == [[name] for name in MT5]
    with pytest.raises(ValueError, match="physics_batches='x'"):
        physics_batches(scenes, "x")
    with pytest.raises(ValueError, match="expected one of plan, scene, task"):
        from envs import registry

        registry.parse_options("mt5", "physics_batches=bogus")


def test_the_drawers_share_a_batch_under_the_union_of_their_plans():
    """scene mode: drawer-open's pairs are a subset of drawer-close's, so the union is drawer-close's plan;
    the two tasks' different task_state / metrics pytrees trace through one batch (shapes only, no compile)."""
    from envs.metaworld.catalog import make_mt5
    from envs.metaworld.scene import union_plan
    from envs.metaworld.tasks.drawer import DrawerClose, DrawerOpen
    from envs.metaworld.tasks.push import Push

    assert union_plan([DrawerOpen().plan, DrawerClose().plan]) == DrawerClose().plan
    with pytest.raises(ValueError, match="differ in xml"):
        union_plan([DrawerOpen().plan, Push().plan])
    batch = compose(make_mt5(physics_batches="scene", **FAST), 2)
    assert len(batch.scenes) == 3 and batch.part_sizes() == (2, 4, 4)
    drawers = batch.parts[2]  # traced alone: the other scenes' steps would only cost tracing time

    def reset_and_step(key):
        state = drawers.reset(key)
        # one env's step: the part vmaps it over its envs, with the same pytrees and a longer trace
        one = batch.scenes[2].step(jax.tree.map(lambda x: x[0], state), jnp.zeros(4))
        return state.obs, one.reward, one.metrics, drawers.terms(state)

    obs, reward, drawer_metrics, terms = jax.eval_shape(reset_and_step, jax.random.PRNGKey(0))
    assert obs.shape == (4, 39) and reward.shape == ()
    assert {k: type(m).__name__ for k, m in drawer_metrics.items()} == {
        "drawer-open": "DrawerOpenMetrics",
        "drawer-close": "DrawerCloseMetrics",
    }
    # each task's own reward terms only: drawer-open's caging term, drawer-close's in_place
    assert "caging/drawer-open" in terms and "in_place/drawer-close" in terms
    assert "caging/drawer-close" not in terms and "in_place/drawer-open" not in terms


def test_split_programs_on_a_physics_batch_give_the_fused_numbers(two_scenes):
    """MT5's default: each physics batch's rollout a program of its own (ate_jax.programs), here on one
    batch of two drawer-open scenes, for two sweep members (the split rollout steps both members' envs as one
    MJX batch); one training iteration of each member equals the fused program's on that member alone, as a single
    run. One physics batch, and the fused program unvmapped (it compiles in less time than over members): each
    costs an MJX compile, and tests/test_programs.py checks both forms, with and without members, on two parts of
    PointMass, where they compile in seconds."""
    from ate_jax.programs import ChunkRunner
    from ate_jax.sweep import _stack

    config = preset("mt5/ate-ppo").replace(
        batch_size=SHORT * 2 * 1, n_epochs=1, opt_epochs=1, log_every=1, baseline="mlp"
    )
    trainer = make_trainer(config, two_scenes)
    assert len(trainer.env.parts) == 1
    init = jax.jit(trainer.init)
    singles = [init(jax.random.PRNGKey(0)), init(jax.random.PRNGKey(1))]
    got_state, got = ChunkRunner(trainer, "split", members=True)(_stack(singles), 1)
    fused = ChunkRunner(trainer, "fused")
    assert bool(got.all_finite.all()) and got.train_return.shape == (2, 1, 2)  # members, iterations, tasks
    assert "caging/drawer-open" in got.env  # the reward terms, logged as env/
    for member, single in enumerate(singles):
        want_state, want = fused(single, 1)
        assert bool(want.all_finite.all()) and want.train_return.shape == (1, 2)
        np.testing.assert_array_equal(np.asarray(want.episode_length), SHORT)
        np.testing.assert_array_equal(np.asarray(want_state.env_steps), SHORT * 2)
        np.testing.assert_allclose(
            np.asarray(got.train_return[member]), np.asarray(want.train_return), rtol=1e-5, atol=1e-5
        )
        assert set(got.env) == set(want.env)
        for name, value in want.env.items():
            np.testing.assert_allclose(np.asarray(got.env[name][member]), np.asarray(value), rtol=1e-5, atol=1e-5)
        for g, w in zip(jax.tree.leaves(got_state.params), jax.tree.leaves(want_state.params)):
            np.testing.assert_allclose(np.asarray(g)[member], np.asarray(w), rtol=1e-3, atol=1e-4)
    assert not np.allclose(np.asarray(got.train_return[0]), np.asarray(got.train_return[1]))  # two seeds, two rollouts


def test_variation_tables_built_in_parallel_threads_are_metaworlds():
    """The split programs trace scenes in threads; metaworld draws its tasks from numpy's global random
    state, which tasks/common.py guards (unguarded, two threads interleave their draws)."""
    import concurrent.futures

    from envs.metaworld.tasks.common import metaworld_rand_vecs

    names = ["push-v3", "drawer-open-v3", "window-open-v3", "drawer-close-v3"] * 2
    serial = [metaworld_rand_vecs(n, 50, 0) for n in names[:4]]
    with concurrent.futures.ThreadPoolExecutor(len(names)) as pool:
        threaded = list(pool.map(lambda n: metaworld_rand_vecs(n, 50, 0), names))
    for got, want in zip(threaded, serial * 2):
        np.testing.assert_array_equal(got, want)
