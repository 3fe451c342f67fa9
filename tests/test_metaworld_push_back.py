"""push-back-v3 in MJX against native metaworld.

Scene facts, reset, random-action replay, the reward on native states, and the
scripted expert. MJX compiles slowly on CPU (about a minute for this scene):
one env, compiled once per module.
"""
import mujoco
import numpy as np
import pytest

import jax
import jax.numpy as jnp

from envs.metaworld.native import make_native_env
from envs.metaworld.sawyer import Readout, SawyerEnv
from envs.metaworld.tasks.push_back import PushBack

# tests/conftest.py sets XLA's CPU flag that MJX needs (MJX-NOTES.md).

NAME = "push-back-v3"
N_VARIATIONS = 3
QUAT = np.r_[7:11, 25:29]  # the block's quaternion, this frame and the previous one
GRIP = np.r_[3, 21]  # the gripper opening
POSITIONS = np.r_[0:3, 4:7, 18:21, 22:25]  # hand and block


@pytest.fixture(scope="module")
def mjx_env():
    env = SawyerEnv(PushBack(), n_variations=N_VARIATIONS)
    return env, jax.jit(env.reset), jax.jit(env.step)


def native_env(variation: int):
    env = make_native_env(NAME, variation)
    obs, _ = env.reset()
    return env, obs


def expert():
    from metaworld.policies import SawyerPushBackV3Policy

    return SawyerPushBackV3Policy()


def test_scene_facts_the_port_relies_on():
    """The block is a box already (no geom changes type), the pairs (surgery model only, no MJX)."""
    env = SawyerEnv(PushBack())
    m, ids = env.model, env.ids
    block = ids.geom("objGeom")
    assert m.geom_type[block] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(m.geom_size[block], [0.02, 0.02, 0.02])
    np.testing.assert_allclose(m.geom_pos[block], [0.0, 0.0, 0.0])  # geom xpos == body xpos
    np.testing.assert_allclose(m.body_inertia[ids.body("obj")], [1e5, 1e5, 1e5])  # it does not turn
    assert ids.joint_qpos("objjoint") == 9  # metaworld's _set_obj_xyz writes qpos[9:12]
    assert m.npair == 4 + 1  # 4 fingers x block, block x table top
    assert m.opt.iterations == 5 and m.opt.ls_iterations == 6


def test_reset_matches_native(mjx_env):
    env, reset, _ = mjx_env
    for v in range(N_VARIATIONS):
        native, obs = native_env(v)
        state = reset(jax.random.PRNGKey(0), v)
        assert state.obs.shape == (39,)
        np.testing.assert_allclose(np.asarray(state.obs), obs, atol=1e-5)  # measured 8.6e-8
        sim = state.sim
        np.testing.assert_allclose(np.asarray(sim.target_pos), native._target_pos, atol=1e-6)  # measured 3e-8
        np.testing.assert_allclose(np.asarray(sim.obj_init_pos), native.obj_init_pos, atol=1e-6)
        # init_tcp is read after the hand reset's last substep natively, one substep stale: 7.2e-5
        np.testing.assert_allclose(np.asarray(sim.init_tcp), native.init_tcp, atol=2e-4)
        np.testing.assert_allclose(np.asarray(sim.data.qpos), native.data.qpos, atol=1e-5)


def test_random_replay_matches_native(mjx_env):
    env, reset, step = mjx_env
    native, _ = native_env(1)
    state = reset(jax.random.PRNGKey(0), 1)
    actions = np.random.default_rng(0).uniform(-1, 1, (25, 4)).astype(np.float32)
    for a in actions:
        obs, reward, terminated, truncated, info = native.step(a)
        state = step(state, jnp.asarray(a))
        # measured (variations 0-2): obs 7.5e-5, reward 6.5e-6 (nothing touches the block)
        np.testing.assert_allclose(np.asarray(state.obs), obs, atol=1e-3)
        assert abs(float(state.reward) - reward) < 1e-3
        assert 0.0 <= float(state.reward) <= 10.0
        assert bool(state.success) == bool(info["success"])
        assert not bool(state.terminated)
        assert np.isfinite(np.asarray(state.sim.data.qpos)).all()


def test_reward_on_native_states_is_exact(mjx_env):
    """The reward port alone, fed native observations and positions, driven by the expert.

    Also checks the caging override's init pads: metaworld's init_left_pad /
    init_right_pad are views of data.xpos, i.e. the current pads.
    """
    env, reset, _ = mjx_env
    native, obs = native_env(0)
    sim = reset(jax.random.PRNGKey(0), 0).sim
    sim = sim.replace(
        target_pos=jnp.asarray(native._target_pos, jnp.float32),
        obj_init_pos=jnp.asarray(native.obj_init_pos, jnp.float32),
        init_tcp=jnp.asarray(native.init_tcp, jnp.float32),
    )
    reward_fn = jax.jit(env.task.reward)
    policy = expert()
    rewards, successes = [], []
    f32 = lambda x: jnp.asarray(np.asarray(x), jnp.float32)  # noqa: E731
    for _ in range(120):
        a = policy.get_action(obs)
        obs, reward, _, _, info = native.step(a)
        np.testing.assert_array_equal(native.init_left_pad, native.get_body_com("leftpad"))
        r = Readout(
            f32(obs[:3]), f32(native.tcp_center), f32(native.get_body_com("leftpad")), f32(native.get_body_com("rightpad")), f32(obs[:18]), f32(obs)
        )
        got, success, metrics = reward_fn(jnp.asarray(a, jnp.float32), r, sim)
        assert abs(float(got) - reward) < 1e-4  # measured 2.0e-6 (float32)
        assert bool(success) == bool(info["success"])
        assert abs(float(metrics.object_grasped) - info["grasp_reward"]) < 1e-5
        assert abs(float(metrics.in_place) - info["in_place_reward"]) < 1e-5
        rewards.append(reward)
        successes.append(info["success"])
    # the bonus branch (1 + 5 in_place on top) and the 10 branch were compared too
    assert any(successes) and max(rewards) == 10.0 and any(1.0 < r < 10.0 for r in rewards)


def test_scripted_expert_succeeds_in_mjx(mjx_env):
    """Natively the expert first succeeds at step 81 on variation 0; MJX: 82."""
    env, reset, step = mjx_env
    native, native_obs = native_env(0)
    native_policy, policy = expert(), expert()
    state = reset(jax.random.PRNGKey(0), 0)
    native_first = mjx_first = None
    err = []
    for t in range(1, 101):
        native_obs, _, _, _, info = native.step(native_policy.get_action(native_obs))
        state = step(state, jnp.asarray(policy.get_action(np.asarray(state.obs)), jnp.float32))
        err.append(np.abs(np.asarray(state.obs) - native_obs))
        native_first = native_first or (t if info["success"] else None)
        mjx_first = mjx_first or (t if bool(state.success) else None)
        assert 0.0 <= float(state.reward) <= 10.0
    assert native_first is not None and mjx_first is not None
    assert abs(mjx_first - native_first) <= 3
    err = np.max(err, axis=0)
    # measured (variations 0-4, here variation 0): hand and block 1.1e-3-9.6e-3 (9.0e-3); the gripper
    # opening 0.032-0.060 (0.059): MJX's box-box contact of the pads on the squeezed block leaves
    # the claws a few mm further apart (0.024-0.052 open loop, with native's actions), which also
    # shifts the expert's grasp by a step
    assert err[POSITIONS].max() < 0.03
    assert err[GRIP].max() < 0.1
    np.testing.assert_allclose(err[QUAT], 0.0, atol=1e-5)  # the block does not turn (7e-7)
    # where the block ended up, lifted at the goal
    np.testing.assert_allclose(np.asarray(state.obs[4:7]), native_obs[4:7], atol=1e-2)
