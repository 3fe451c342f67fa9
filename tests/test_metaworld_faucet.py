"""faucet-open-v3 in MJX against native metaworld: scene facts, reset, random-action replay, the reward on
native states, the scripted expert.

MJX compiles slowly on CPU (about 3 minutes for this scene's step: the gripper-base mesh pair): one env,
compiled once per module.
"""

import jax
import mujoco
import numpy as np
import pytest

from envs.metaworld.sawyer import SawyerEnv
from envs.metaworld.scene import GRIPPER_GEOMS, load_native
from envs.metaworld.tasks import faucet
from envs.metaworld.tasks.faucet import FaucetOpen
from tests.side_by_side import compiled_env, expert_side_by_side, native_env, random_replay, reward_on_native_states

pytestmark = pytest.mark.mjx  # needs Meta-World / MuJoCo MJX scenes, compile-heavy on CPU: `make test-fast` skips it

# tests/conftest.py sets XLA's CPU flag that MJX needs (MJX-NOTES.md).

NAME = "faucet-open-v3"
N_VARIATIONS = 2
NATIVE_FIRST_SUCCESS = 57  # variation 0, mujoco 4.0.1
SLACK = 2  # with the finger margin folded MJX succeeds at the native step on variations 0-4 (57, 59, 62, 57, 58)


@pytest.fixture(scope="module")
def mjx_faucet():
    return compiled_env(FaucetOpen(), N_VARIATIONS)


def test_scene_facts_the_port_relies_on():
    """The unnamed geoms the plan names, the knob joint, the observed site."""
    env = SawyerEnv(FaucetOpen())  # builds the surgery model only (no MJX)
    m, ids = env.model, env.ids
    handle = ids.geom(faucet.HANDLE_GEOM)
    assert m.geom_bodyid[handle] == ids.body("faucet_link2")
    assert m.geom_type[handle] == mujoco.mjtGeom.mjGEOM_CAPSULE
    np.testing.assert_allclose(m.geom_size[handle][:2], [0.017, 0.055])
    base = ids.geom(faucet._GRIPPER_BASE)
    assert m.geom_bodyid[base] == ids.body("right_hand") and m.geom_type[base] == mujoco.mjtGeom.mjGEOM_MESH
    table = ids.geom(faucet._TABLE)
    assert m.geom_bodyid[table] == ids.body("tablelink") and m.geom_type[table] == mujoco.mjtGeom.mjGEOM_BOX
    wall = ids.geom(faucet._BACK_WALL)
    assert m.geom_bodyid[wall] == ids.body("RetainingWall") and m.geom_type[wall] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(m.geom_pos[wall], [0.0, 0.39, 0.0])  # the back wall (y 0.99 in the world)
    assert ids.body("faucet_link2") == m.site_bodyid[ids.site(faucet.HANDLE_SITE)]
    jnt = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, faucet.KNOB_JOINT)
    assert m.jnt_type[jnt] == mujoco.mjtJoint.mjJNT_HINGE and m.jnt_bodyid[jnt] == ids.body("faucet_link2")
    assert ids.joint_qpos(faucet.KNOB_JOINT) == 9
    np.testing.assert_allclose(m.body_quat[ids.body("faucetBase")], [1.0, 0.0, 0.0, 0.0])  # so obs[7:11] = (1, 0, 0, 0)
    # 4 fingers x handle, 4 fingers x table, gripper base x handle, handle x back wall
    assert m.npair == 4 + 4 + 2
    pairs = {
        frozenset((int(m.pair_geom1[p]), int(m.pair_geom2[p]))) for p in range(m.npair)
    }  # the compiler may swap a pair
    expected = {frozenset((base, handle)), frozenset((handle, wall))}
    expected |= {frozenset((ids.geom(f), table)) for f in GRIPPER_GEOMS}
    # the handle is touched through the fingers' massless, margin-folded copies (scene.py, step 5)
    expected |= {frozenset((ids.geom(f"{f}_folded"), handle)) for f in GRIPPER_GEOMS}
    assert pairs == expected
    for f in GRIPPER_GEOMS:
        g, folded = ids.geom(f), ids.geom(f"{f}_folded")
        assert m.geom_bodyid[folded] == m.geom_bodyid[g] and m.geom_margin[folded] == 0.0
        np.testing.assert_allclose(m.geom_size[folded], m.geom_size[g] + m.geom_margin[g], atol=1e-9)
    native = load_native(faucet.PLAN)
    np.testing.assert_array_equal(m.body_mass, native.body_mass)  # the copies carry no mass
    np.testing.assert_array_equal(m.body_inertia, native.body_inertia)
    assert not (m.geom_contype.any() or m.geom_conaffinity.any())  # nothing else collides


def test_reset_matches_native(mjx_faucet):
    env, reset, _ = mjx_faucet
    for v in range(N_VARIATIONS):
        native, obs = native_env(NAME, v)
        state = reset(jax.random.PRNGKey(0), v)
        assert state.obs.shape == (39,)
        # natively the hand is read one substep stale after the hand reset: measured 6.0e-5
        np.testing.assert_allclose(np.asarray(state.obs), obs, atol=2e-4)
        np.testing.assert_array_equal(np.asarray(state.obs[7:11]), [1.0, 0.0, 0.0, 0.0])  # faucetBase's (w, x, y, z)
        sim = state.sim
        np.testing.assert_allclose(np.asarray(sim.target_pos), native._target_pos, atol=1e-6)
        np.testing.assert_allclose(np.asarray(sim.obj_init_pos), native.obj_init_pos, atol=1e-6)
        np.testing.assert_allclose(np.asarray(sim.init_tcp), native.init_tcp, atol=2e-4)
        np.testing.assert_allclose(np.asarray(sim.body_pos), native.model.body_pos, atol=1e-6)
        np.testing.assert_allclose(
            np.asarray(sim.body_pos[env.ids.body("faucetBase")]), native.model.body("faucetBase").pos, atol=1e-6
        )
        np.testing.assert_allclose(np.asarray(sim.data.qpos), native.data.qpos, atol=2e-4)
        assert float(sim.data.qpos[env.ids.joint_qpos(faucet.KNOB_JOINT)]) == pytest.approx(0.0, abs=1e-6)


def test_random_replay_matches_native(mjx_faucet):
    """25 random steps from the reset: the hand does not reach the handle; measured obs 1.1e-4, reward 1.4e-3
    (the reach term is a gaussian of the tcp-handle distance), identical success."""
    for state, _, info in random_replay(mjx_faucet, NAME, obs_atol=1e-3, reward_atol=1e-2):
        assert abs(float(state.metrics.target_to_obj) - info["obj_to_target"]) < 1e-3


def test_reward_on_native_states_is_exact(mjx_faucet):
    """The reward port alone: fed native observations and positions, it gives native reward, success and info.

    Driven by the expert, so the success branch (reward 10) is exercised too.
    """
    successes = []
    for st in reward_on_native_states(mjx_faucet, NAME, steps=100):
        m, info = st.metrics, st.info
        assert abs(float(m.target_to_obj) - info["obj_to_target"]) < 1e-5
        assert abs(float(m.object_grasped) - info["grasp_reward"]) < 1e-4
        assert abs(float(m.in_place) - info["in_place_reward"]) < 1e-4
        assert float(m.near_object) == info["near_object"]
        successes.append(info["success"])
    assert any(successes) and not all(successes)  # both branches were compared


def test_scripted_expert_succeeds_in_mjx(mjx_faucet):
    """metaworld's expert, driven from MJX observations, turns the handle open.

    Natively it first succeeds at step 57 on variation 0; MJX, measured: 61 (variations 0-4: 57/61, 59/65,
    62/62, 57/59, 58/62). MJX's capsule-box contacts ignore the fingers' 1 mm margin (see faucet.py), so
    the handle turns a little later; SLACK allows for that.
    """
    run = expert_side_by_side(mjx_faucet, NAME, steps=100)
    assert run.native_first == NATIVE_FIRST_SUCCESS
    assert run.mjx_first is not None and run.mjx_first <= run.native_first + SLACK
    assert run.obs_error.max() < 0.03  # measured 0.012 over variations 0-4 with the margin folded (0.036-0.064 without)
    assert np.isfinite(np.asarray(run.state.sim.data.qpos)).all()
