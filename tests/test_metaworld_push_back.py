"""push-back-v3 in MJX against native metaworld.

Scene facts, reset, random-action replay, the reward on native states, and the
scripted expert. MJX compiles slowly on CPU (about a minute for this scene):
one env, compiled once per module.
"""

import jax
import mujoco
import numpy as np
import pytest

from envs.metaworld.sawyer import SawyerEnv
from envs.metaworld.tasks.push_back import PushBack
from tests.side_by_side import compiled_env, expert_side_by_side, native_env, random_replay, reward_on_native_states

pytestmark = pytest.mark.mjx  # needs Meta-World / MuJoCo MJX scenes, compile-heavy on CPU: `make test-fast` skips it

# tests/conftest.py sets XLA's CPU flag that MJX needs (MJX-NOTES.md).

NAME = "push-back-v3"
N_VARIATIONS = 3
QUAT = np.r_[7:11, 25:29]  # the block's quaternion, this frame and the previous one
GRIP = np.r_[3, 21]  # the gripper opening
POSITIONS = np.r_[0:3, 4:7, 18:21, 22:25]  # hand and block


@pytest.fixture(scope="module")
def mjx_env():
    return compiled_env(PushBack(), N_VARIATIONS)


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
        native, obs = native_env(NAME, v)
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
    # measured (variations 0-2): obs 7.5e-5, reward 6.5e-6 (nothing touches the block)
    assert len(list(random_replay(mjx_env, NAME, obs_atol=1e-3, reward_atol=1e-3))) == 25


def test_reward_on_native_states_is_exact(mjx_env):
    """The reward port alone, fed native observations and positions, driven by the expert.

    Also checks the caging override's init pads: metaworld's init_left_pad /
    init_right_pad are views of data.xpos, i.e. the current pads.
    """
    rewards, successes = [], []
    for st in reward_on_native_states(mjx_env, NAME, steps=120):  # reward within 1e-4: measured 2.0e-6 (float32)
        np.testing.assert_array_equal(st.native.init_left_pad, st.native.get_body_com("leftpad"))
        assert abs(float(st.metrics.object_grasped) - st.info["grasp_reward"]) < 1e-5
        assert abs(float(st.metrics.in_place) - st.info["in_place_reward"]) < 1e-5
        rewards.append(st.reward)
        successes.append(st.info["success"])
    # the bonus branch (1 + 5 in_place on top) and the 10 branch were compared too
    assert any(successes) and max(rewards) == 10.0 and any(1.0 < r < 10.0 for r in rewards)


def test_scripted_expert_succeeds_in_mjx(mjx_env):
    """Natively the expert first succeeds at step 81 on variation 0; MJX: 82."""
    run = expert_side_by_side(mjx_env, NAME, steps=100)
    assert run.native_first is not None and run.mjx_first is not None
    assert abs(run.mjx_first - run.native_first) <= 3
    err = run.obs_error.max(axis=0)
    # measured (variations 0-4, here variation 0): hand and block 1.1e-3-9.6e-3 (9.0e-3); the gripper
    # opening 0.032-0.060 (0.059): MJX's box-box contact of the pads on the squeezed block leaves
    # the claws a few mm further apart (0.024-0.052 open loop, with native's actions), which also
    # shifts the expert's grasp by a step
    assert err[POSITIONS].max() < 0.03
    assert err[GRIP].max() < 0.1
    np.testing.assert_allclose(err[QUAT], 0.0, atol=1e-5)  # the block does not turn (7e-7)
    # where the block ended up, lifted at the goal
    np.testing.assert_allclose(np.asarray(run.state.obs[4:7]), run.native_obs[4:7], atol=1e-2)
