"""coffee-button-v3 in MJX against native metaworld: scene facts, reset, random-action replay, the reward on
native states, the scripted expert.

MJX compiles slowly on CPU (about 1.5 minutes for this scene): one env, compiled once per module.
"""

import jax
import mujoco
import numpy as np
import pytest

from envs.metaworld.sawyer import SawyerEnv
from envs.metaworld.tasks import coffee_button as cb
from envs.metaworld.tasks.coffee_button import CoffeeButton
from tests.side_by_side import compiled_env, expert_side_by_side, native_env, random_replay, reward_on_native_states

pytestmark = pytest.mark.mjx  # needs Meta-World / MuJoCo MJX scenes, compile-heavy on CPU: `make test-fast` skips it

# tests/conftest.py sets XLA's CPU flag that MJX needs (MJX-NOTES.md).

NAME = "coffee-button-v3"
N_VARIATIONS = 3
# Natively (mujoco 4.0.1) the expert first succeeds at step 32 on variation 0; MJX too (and on variations
# 0-4: 32/32, 37/37, 32/32, 37/37, 39/39). The slack allows for float32 drift.
NATIVE_FIRST_SUCCESS = 32
SLACK = 3


@pytest.fixture(scope="module")
def mjx_coffee():
    return compiled_env(CoffeeButton(), N_VARIATIONS)


def test_scene_facts_the_port_relies_on():
    """The unnamed geoms the plan names, the joints reset_model writes, the pairs the surgery leaves."""
    env = SawyerEnv(CoffeeButton())  # builds the surgery model only (no MJX)
    m, ids = env.model, env.ids
    link, button = ids.body("cm_link"), ids.body("cmbutton")
    for name, body, size, pos in [
        (cb.LOWER_FRAME, link, [0.1, 0.05, 0.018], [0.0, -0.133, 0.248]),  # under the button's opening
        (cb.HOUSING, link, [0.1, 0.098, 0.07], [0.0, 0.0, 0.3]),  # behind the button
        (cb.BUTTON, button, [0.032, 0.032, 0.03], [0.0, -0.19, 0.3]),  # cylinder r 0.032, h 0.03 -> box
    ]:
        g = ids.geom(name)
        assert m.geom_bodyid[g] == body and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX, name
        np.testing.assert_allclose(m.geom_size[g], size, atol=1e-9)
        np.testing.assert_allclose(m.geom_pos[g], pos, atol=1e-9)
    hand = ids.body("right_hand")
    cyl = ids.geom(cb.HAND_CYLINDER)  # a visual cylinder r 0.035, h 0.014 at (0, 0, 0.015): a box here
    assert m.geom_bodyid[cyl] == hand and m.geom_type[cyl] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(m.geom_size[cyl], [0.035, 0.035, 0.014], atol=1e-9)
    np.testing.assert_allclose(m.geom_pos[cyl], [0.0, 0.0, 0.015], atol=1e-9)
    base = ids.geom(cb.GRIPPER_BASE)  # what it stands in for (GRIPPER_BASE_PLAN collides the mesh itself)
    assert m.geom_type[base] == mujoco.mjtGeom.mjGEOM_MESH and m.geom_bodyid[base] == hand
    assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_MESH, m.geom_dataid[base]) == "eGripperBase"
    assert m.body_parentid[ids.body("coffeemachine")] == ids.body(cb.MACHINE_BODY)
    assert m.site_bodyid[ids.site(cb.BUTTON_SITE)] == button
    assert ids.joint_qpos(cb.BUTTON_JOINT) == 16
    assert cb._free_qpos(ids) == 0  # metaworld's _set_obj_xyz writes the mug at qpos[0:3]
    assert m.npair == 4 * 2 + 2  # 4 fingers x (button, lower frame), hand cylinder x button, button x housing
    mug = {g for g in range(m.ngeom) if m.geom_bodyid[g] == ids.body(cb.MUG_BODY)}
    assert not mug & (set(m.pair_geom1) | set(m.pair_geom2))  # the unused mug collides with nothing
    assert not (m.geom_contype.any() or m.geom_conaffinity.any())


def test_reset_matches_native(mjx_coffee):
    env, reset, _ = mjx_coffee
    ids = env.ids
    for v in range(N_VARIATIONS):
        native, obs = native_env(NAME, v)
        u = native.unwrapped
        state = reset(jax.random.PRNGKey(0), v)
        assert state.obs.shape == (39,)
        np.testing.assert_allclose(np.asarray(state.obs), obs, atol=1e-5)  # measured 1.1e-7
        np.testing.assert_allclose(np.asarray(state.obs[7:11]), [1.0, 0.0, 0.0, 0.0])  # _get_quat_objects
        sim = state.sim
        np.testing.assert_allclose(np.asarray(sim.target_pos), u._target_pos, atol=1e-6)
        np.testing.assert_allclose(np.asarray(sim.obj_init_pos), u.obj_init_pos, atol=1e-6)
        np.testing.assert_allclose(np.asarray(sim.init_tcp), u.init_tcp, atol=2e-4)  # measured 6e-5
        np.testing.assert_allclose(np.asarray(sim.body_pos), u.model.body_pos, atol=1e-6)
        np.testing.assert_allclose(
            np.asarray(sim.body_pos[ids.body(cb.MACHINE_BODY)]), u.model.body(cb.MACHINE_BODY).pos, atol=1e-6
        )
        # arm, fingers, button (the mug, qpos[0:7], free-falls in MJX: its collisions are off)
        np.testing.assert_allclose(np.asarray(sim.data.qpos[7:]), u.data.qpos[7:], atol=1e-5)  # measured 6e-8
        np.testing.assert_allclose(np.asarray(sim.data.qpos[:3]), u.data.qpos[:3], atol=1e-5)  # the mug placed
        np.testing.assert_allclose(np.asarray(sim.data.qvel[9:15]), 0.0)  # zeroed as metaworld's reset does
        np.testing.assert_allclose(
            np.asarray(sim.data.qvel[6:]), u.data.qvel[6:], atol=1e-4
        )  # arm, fingers, button (not the falling mug)


def test_random_replay_matches_native(mjx_coffee):
    # metaworld's reset zeroes qvel[9:15] (arm joints 3-6, fingers) and so does the port
    # (reset_zero_qvel); without that the gap was 1.1e-3 (reward 1.8e-3)
    for state, _, info in random_replay(mjx_coffee, NAME, obs_atol=5e-4, reward_atol=2e-3):
        assert abs(float(state.metrics.obj_to_target) - info["obj_to_target"]) < 2e-3
        assert np.isfinite(np.asarray(state.sim.data.qvel)).all()


def test_reward_on_native_states_is_exact(mjx_coffee):
    """The reward port alone: fed native observations and positions, it gives native reward and success.

    Driven by the expert, so the success and pressed branches are exercised.
    """
    successes = []
    for st in reward_on_native_states(mjx_coffee, NAME, steps=100):
        assert abs(float(st.metrics.near_button) - st.info["grasp_reward"]) < 1e-5
        assert abs(float(st.metrics.button_pressed) - st.info["in_place_reward"]) < 1e-5
        successes.append(st.info["success"])
    assert any(successes) and not all(successes)  # both branches of success were compared


def test_scripted_expert_succeeds_in_mjx(mjx_coffee):
    env, _, _ = mjx_coffee
    run = expert_side_by_side(mjx_coffee, NAME, steps=100)
    native_first, mjx_first, state = run.native_first, run.mjx_first, run.state
    obs_err = run.obs_error.max(axis=1)
    assert native_first == NATIVE_FIRST_SUCCESS
    assert mjx_first is not None and mjx_first <= native_first + SLACK
    assert max(obs_err[:native_first]) < 5e-3  # measured 9e-4 up to the first success
    # After success the expert keeps pushing: natively the gripper-base mesh drives the button past its joint
    # range (0.03) to the housing (slide 0.0624), out of the success band again 13 steps after entering it;
    # here the hand's cylinder, collided as a box, stands in for the mesh and stops at slide 0.050, so the
    # button reads up to 0.055 off (measured) and the success flag differs on 5 steps (measured).
    assert max(obs_err) < 0.08
    assert run.success_mismatches <= 8
    slide = float(state.sim.data.qpos[env.ids.joint_qpos(cb.BUTTON_JOINT)])
    native_slide = run.native.data.qpos[env.ids.joint_qpos(cb.BUTTON_JOINT)]
    assert 0.045 < slide < 0.065 and native_slide > 0.06  # measured 0.0503 / 0.0624
