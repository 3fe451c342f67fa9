"""coffee-button-v3 in MJX against native metaworld: scene facts, reset, random-action replay, the reward on
native states, the scripted expert.

MJX compiles slowly on CPU (about 1.5 minutes for this scene): one env, compiled once per module.
"""
import mujoco
import numpy as np
import pytest

import jax
import jax.numpy as jnp

from envs.metaworld.native import make_native_env
from envs.metaworld.sawyer import Readout, SawyerEnv
from envs.metaworld.tasks import coffee_button as cb
from envs.metaworld.tasks.coffee_button import CoffeeButton

# tests/conftest.py sets XLA's CPU flag that MJX needs (MJX-NOTES.md).

NAME = "coffee-button-v3"
N_VARIATIONS = 3
# Natively (mujoco 4.0.1) the expert first succeeds at step 32 on variation 0; MJX too (and on variations
# 0-4: 32/32, 37/37, 32/32, 37/37, 39/39). The slack allows for float32 drift.
NATIVE_FIRST_SUCCESS = 32
SLACK = 3


@pytest.fixture(scope="module")
def mjx_coffee():
    env = SawyerEnv(CoffeeButton(), n_variations=N_VARIATIONS)
    return env, jax.jit(env.reset), jax.jit(env.step)


def native_coffee(variation: int):
    env = make_native_env(NAME, variation)
    obs, _ = env.reset()
    return env, obs


def expert():
    from metaworld.policies import SawyerCoffeeButtonV3Policy

    return SawyerCoffeeButtonV3Policy()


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
        native, obs = native_coffee(v)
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
        np.testing.assert_allclose(np.asarray(sim.body_pos[ids.body(cb.MACHINE_BODY)]), u.model.body(cb.MACHINE_BODY).pos, atol=1e-6)
        # arm, fingers, button (the mug, qpos[0:7], free-falls in MJX: its collisions are off)
        np.testing.assert_allclose(np.asarray(sim.data.qpos[7:]), u.data.qpos[7:], atol=1e-5)  # measured 6e-8
        np.testing.assert_allclose(np.asarray(sim.data.qpos[:3]), u.data.qpos[:3], atol=1e-5)  # the mug placed
        np.testing.assert_allclose(np.asarray(sim.data.qvel[9:15]), 0.0)  # zeroed as metaworld's reset does
        np.testing.assert_allclose(np.asarray(sim.data.qvel[6:]), u.data.qvel[6:], atol=1e-4)  # arm, fingers, button (not the falling mug)


def test_random_replay_matches_native(mjx_coffee):
    env, reset, step = mjx_coffee
    native, _ = native_coffee(1)
    state = reset(jax.random.PRNGKey(0), 1)
    actions = np.random.default_rng(0).uniform(-1, 1, (25, 4)).astype(np.float32)
    for a in actions:
        obs, reward, terminated, truncated, info = native.step(a)
        state = step(state, jnp.asarray(a))
        # metaworld's reset zeroes qvel[9:15] (arm joints 3-6, fingers) and so does the port
        # (reset_zero_qvel); without that the gap was 1.1e-3 (reward 1.8e-3)
        np.testing.assert_allclose(np.asarray(state.obs), obs, atol=5e-4)
        assert abs(float(state.reward) - reward) < 2e-3
        assert 0.0 <= float(state.reward) <= 10.0
        assert bool(state.success) == bool(info["success"])
        assert abs(float(state.metrics.obj_to_target) - info["obj_to_target"]) < 2e-3
        assert not bool(state.terminated)
        assert np.isfinite(np.asarray(state.sim.data.qpos)).all() and np.isfinite(np.asarray(state.sim.data.qvel)).all()


def test_reward_on_native_states_is_exact(mjx_coffee):
    """The reward port alone: fed native observations and positions, it gives native reward and success.

    Driven by the expert, so the success and pressed branches are exercised.
    """
    env, reset, _ = mjx_coffee
    native, obs = native_coffee(0)
    u = native.unwrapped
    sim = reset(jax.random.PRNGKey(0), 0).sim
    sim = sim.replace(
        target_pos=jnp.asarray(u._target_pos, jnp.float32),
        obj_init_pos=jnp.asarray(u.obj_init_pos, jnp.float32),
        init_tcp=jnp.asarray(u.init_tcp, jnp.float32),
    )
    reward_fn = jax.jit(env.task.reward)
    policy = expert()
    f32 = lambda x: jnp.asarray(np.asarray(x), jnp.float32)  # noqa: E731
    successes = []
    for _ in range(100):
        a = policy.get_action(obs)
        obs, reward, _, _, info = native.step(a)
        pads = f32(u.get_body_com("leftpad")), f32(u.get_body_com("rightpad"))
        r = Readout(f32(obs[:3]), f32(u.tcp_center), *pads, f32(obs[:18]), f32(obs))
        got, success, metrics = reward_fn(jnp.asarray(a, jnp.float32), r, sim)
        assert abs(float(got) - reward) < 1e-4
        assert bool(success) == bool(info["success"])
        assert abs(float(metrics.near_button) - info["grasp_reward"]) < 1e-5
        assert abs(float(metrics.button_pressed) - info["in_place_reward"]) < 1e-5
        successes.append(info["success"])
    assert any(successes) and not all(successes)  # both branches of success were compared


def test_scripted_expert_succeeds_in_mjx(mjx_coffee):
    env, reset, step = mjx_coffee
    native, native_obs = native_coffee(0)
    native_policy, policy = expert(), expert()
    state = reset(jax.random.PRNGKey(0), 0)
    native_first = mjx_first = None
    obs_err, flag_mismatch = [], 0
    for t in range(1, 101):
        native_obs, _, _, _, info = native.step(native_policy.get_action(native_obs))
        state = step(state, jnp.asarray(policy.get_action(np.asarray(state.obs, np.float64)), jnp.float32))
        obs_err.append(np.abs(np.asarray(state.obs) - native_obs).max())
        flag_mismatch += bool(state.success) != bool(info["success"])
        native_first = native_first or (t if info["success"] else None)
        mjx_first = mjx_first or (t if bool(state.success) else None)
        assert 0.0 <= float(state.reward) <= 10.0
    assert native_first == NATIVE_FIRST_SUCCESS
    assert mjx_first is not None and mjx_first <= native_first + SLACK
    assert max(obs_err[:native_first]) < 5e-3  # measured 9e-4 up to the first success
    # After success the expert keeps pushing: natively the gripper-base mesh drives the button past its joint
    # range (0.03) to the housing (slide 0.0624), out of the success band again 13 steps after entering it;
    # here the hand's cylinder, collided as a box, stands in for the mesh and stops at slide 0.050, so the
    # button reads up to 0.055 off (measured) and the success flag differs on 5 steps (measured).
    assert max(obs_err) < 0.08
    assert flag_mismatch <= 8
    slide = float(state.sim.data.qpos[env.ids.joint_qpos(cb.BUTTON_JOINT)])
    native_slide = native.unwrapped.data.qpos[env.ids.joint_qpos(cb.BUTTON_JOINT)]
    assert 0.045 < slide < 0.065 and native_slide > 0.06  # measured 0.0503 / 0.0624
