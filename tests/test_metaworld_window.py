"""window-open-v3 / window-close-v3 in MJX against native metaworld: reset, random-action replay, the scripted expert.

Both tasks run on one model as MT5 batches them (sawyer.SharedModelScenes), which is what they are checked on; the
window-open env of its own steps as the shared batch's window-open does. MJX compiles slowly on CPU (about half a
minute for this scene's step): two envs, each compiled once for the module.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.metaworld.multitask import shared_batch
from envs.metaworld.tasks.window import SLIDE_JOINT, WindowClose, WindowOpen
from tests.side_by_side import compiled_env, expert, native_env, random_replay

pytestmark = pytest.mark.mjx  # needs Meta-World / MuJoCo MJX scenes, compile-heavy on CPU: `make test-fast` skips it

# tests/conftest.py sets XLA's CPU flag that MJX needs (MJX-NOTES.md).

N_VARIATIONS = 2
# Natively, metaworld's expert first succeeds at these steps on variation 0 (mujoco 4.0.1); MJX matches them
# exactly on variations 0-4 of both tasks. The slack allows for float32 drift.
NATIVE_FIRST_SUCCESS = {"window-open-v3": 86, "window-close-v3": 79}
SLACK = 5


@pytest.fixture(scope="module")
def window_envs():
    """window-open's env of its own and the shared batch of both tasks, each jitted once for the module."""
    own = compiled_env(WindowOpen(), N_VARIATIONS)
    shared = shared_batch((own[0], dataclasses.replace(own[0], task=WindowClose())))
    return {"own": own, "shared": (shared, jax.jit(shared.reset), jax.jit(shared.step))}


@pytest.fixture(params=[0, 1], ids=["open", "close"])
def member_index(request):
    """The task's place in the shared batch: member k's variation v is task id k * N_VARIATIONS + v."""
    return request.param


@pytest.fixture
def mjx_window(member_index, window_envs):
    """(the task's member env, reset(key, variation), step) on the shared batch."""
    shared, reset, step = window_envs["shared"]
    first = member_index * N_VARIATIONS
    return shared.members[member_index], lambda key, variation: reset(key, first + variation), step


def test_reset_and_random_replay_match_native(mjx_window, member_index):
    member, reset, _ = mjx_window
    name = member.task.metaworld_name
    native, obs = native_env(name, 1)
    state = reset(jax.random.PRNGKey(0), 1)
    assert state.obs.shape == (39,)
    # metaworld's reset frame is read before the last hand-reset substep is integrated (the hand moves
    # <= 6e-5 in it); the rest agrees to float32. For window-close this includes the stale handle: at reset
    # metaworld shows it at slide 0 although the pane is at 0.2.
    np.testing.assert_allclose(np.asarray(state.obs), obs, atol=1e-4)
    # The hand reset leaves the slide at 0, which objects() relies on for that stale reset frame.
    qpos0, _ = member._reset_qpos_qvel
    assert qpos0[member.ids.joint_qpos(SLIDE_JOINT)] == 0.0
    u = native.unwrapped
    np.testing.assert_allclose(
        np.asarray(state.sim.task_state[member_index].handle_init), u.window_handle_pos_init, atol=1e-6
    )
    np.testing.assert_allclose(np.asarray(state.sim.target_pos), u._target_pos, atol=1e-6)
    np.testing.assert_allclose(
        np.asarray(state.sim.body_pos[member.ids.body("window")]), u.model.body("window").pos, atol=1e-6
    )
    assert float(state.sim.data.qpos[member.ids.joint_qpos(SLIDE_JOINT)]) == pytest.approx(
        u.data.joint(SLIDE_JOINT).qpos[0]
    )
    for state, _, info in random_replay(mjx_window, name, obs_atol=2e-3, reward_atol=1e-2):
        assert abs(float(state.metrics.target_to_obj) - info["obj_to_target"]) < 2e-3


def test_scripted_expert_succeeds_in_mjx(mjx_window):
    member, reset, step = mjx_window
    name = member.task.metaworld_name
    policy = expert(name)
    state = reset(jax.random.PRNGKey(0), 0)
    first = None
    for t in range(NATIVE_FIRST_SUCCESS[name] + SLACK):
        state = step(state, jnp.asarray(policy.get_action(np.asarray(state.obs, np.float64)), jnp.float32))
        assert 0.0 <= float(state.reward) <= 10.0
        if bool(state.success):
            first = t + 1
            break
    assert first is not None, f"expert did not succeed within {NATIVE_FIRST_SUCCESS[name] + SLACK} steps"


def test_the_gripper_base_hull_is_capped_and_only_where_the_plan_asks():
    """scene.make_mjx_ready step 6: window's plan caps the colliding mesh's hull at 64 vertices (of 883)."""
    import mujoco

    from envs.metaworld import scene
    from envs.metaworld.tasks.window import _GRIPPER_BASE, PLAN

    def hull_vertices(plan):
        m = scene.make_mjx_ready(plan)
        mesh = m.geom_dataid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, _GRIPPER_BASE)]
        return int(m.mesh_graph[m.mesh_graphadr[mesh]])

    assert PLAN.hull_vertices == 64
    assert hull_vertices(PLAN) <= 64
    assert hull_vertices(dataclasses.replace(PLAN, hull_vertices=None)) > 800


def test_each_gripper_part_collides_only_with_the_handle_capsules_it_touches_natively():
    """The fingers pair with the lower arm and grip (53, 54), the gripper base with the upper arm and grip
    (52, 54), plus the two pane-frame end stops: 12 pairs, where all three capsules for both made 17."""
    import mujoco

    from envs.metaworld import scene
    from envs.metaworld.tasks.window import _GRIPPER_BASE, PLAN

    m = scene.make_mjx_ready(PLAN)
    name = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)  # noqa: E731
    partners = {}
    for a, b in zip(m.pair_geom1, m.pair_geom2):
        partners.setdefault(name(a), set()).add(name(b))
    assert partners.pop(_GRIPPER_BASE) == {"geom52", "geom54"}
    assert partners.pop("geom40") == {"geom55"} and partners.pop("geom38") == {"geom56"}
    assert len(partners) == 4 and all(p == {"geom53", "geom54"} for p in partners.values())  # the four finger geoms
    assert scene.census(m).mjx_constraint_rows == 64  # 100 with all 28 contact slots (scene step 8 keeps 16)


def test_the_batch_shares_one_model_and_steps_window_open_as_its_own_env(window_envs):
    """MT5's default batching puts the two tasks on one model; its window-open ids reset and step as window-open's
    env of its own does on the same variation (window-close's own env is that env with the other task: not compiled
    here, its task is checked against native above)."""
    from envs.metaworld.multitask import MultiSceneTasks
    from envs.wrappers import compose

    own, own_reset, own_step = window_envs["own"]
    shared, reset, step = window_envs["shared"]
    assert len(compose(MultiSceneTasks(shared.members), 1).scenes) == 1
    assert len(compose(MultiSceneTasks(shared.members, physics_batches="task"), 1).scenes) == 2
    actions = np.random.default_rng(0).uniform(-1, 1, (5, 4)).astype(np.float32)
    first_obs = []
    for task_id in range(shared.n_variations):
        got = reset(jax.random.PRNGKey(0), task_id)
        first_obs.append(np.asarray(got.obs))
        if task_id >= N_VARIATIONS:
            continue
        want = own_reset(jax.random.PRNGKey(0), task_id)
        for t in range(len(actions) + 1):
            if t:
                got, want = step(got, jnp.asarray(actions[t - 1])), own_step(want, jnp.asarray(actions[t - 1]))
            for field in ("obs", "reward", "success"):
                np.testing.assert_allclose(
                    np.asarray(getattr(got, field)), np.asarray(getattr(want, field)), rtol=0, atol=1e-6
                )
            np.testing.assert_allclose(np.asarray(got.sim.data.qpos), np.asarray(want.sim.data.qpos), atol=1e-6)
    assert not np.allclose(first_obs[0][4:7], first_obs[N_VARIATIONS][4:7])  # the two tasks observe their own handles
