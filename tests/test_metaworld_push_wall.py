"""push-wall-v3 in MJX against native metaworld.

Scene facts, reset, random-action replay, the reward on native states, the
wall blocking puck and fingers, and the scripted expert. MJX compiles slowly
on CPU (about two minutes for this scene): one env, compiled once per module.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from envs.metaworld.sawyer import SawyerEnv, mat_to_quat_scipy
from envs.metaworld.tasks.push_wall import PushWall
from tests.side_by_side import compiled_env, expert_side_by_side, native_env, random_replay, reward_on_native_states

pytestmark = pytest.mark.mjx  # needs Meta-World / MuJoCo MJX scenes, compile-heavy on CPU: `make test-fast` skips it

# tests/conftest.py sets XLA's CPU flag that MJX needs (MJX-NOTES.md).

NAME = "push-wall-v3"
N_VARIATIONS = 3
QUAT = np.r_[7:11, 25:29]  # the puck's quaternion, this frame and the previous one
GRIP = np.r_[3, 21]  # the gripper opening
POSITIONS = np.r_[0:3, 4:7, 18:21, 22:25]  # hand and puck


@pytest.fixture(scope="module")
def mjx_env():
    return compiled_env(PushWall(), N_VARIATIONS)


def test_scene_facts_the_port_relies_on():
    """The wall's two coincident boxes, the puck made a box, the pairs (surgery model only, no MJX)."""
    env = SawyerEnv(PushWall())
    m, ids = env.model, env.ids
    wall = ids.body("wall")
    np.testing.assert_allclose(m.body_pos[wall], [0.1, 0.75, 0.06])
    for name in ("geom37", "geom38"):  # brick box and wall_col box: the same box
        g = ids.geom(name)
        assert m.geom_bodyid[g] == wall and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        np.testing.assert_allclose(m.geom_size[g], [0.12, 0.01, 0.06])
        np.testing.assert_allclose(m.geom_pos[g], [0.0, 0.0, 0.0])
    puck = ids.geom("objGeom")
    assert m.geom_type[puck] == mujoco.mjtGeom.mjGEOM_BOX  # the stock cylinder r 0.02, half-height 0.02
    np.testing.assert_allclose(m.geom_size[puck], [0.02, 0.02, 0.02])
    np.testing.assert_allclose(m.geom_pos[puck], [0.0, 0.0, 0.0])  # geom xpos == body xpos
    assert ids.joint_qpos("objjoint") == 9  # metaworld's _set_obj_xyz writes qpos[9:12]
    assert m.npair == 4 * 2 + 2  # 4 fingers x (puck, wall), puck x table, puck x wall
    assert m.opt.iterations == 5 and m.opt.ls_iterations == 6


def test_quaternion_is_scipys():
    """metaworld reads the puck's quaternion with scipy's from_matrix(...).as_quat(), w's sign included."""
    from scipy.spatial.transform import Rotation

    rots = Rotation.random(200, random_state=0)
    spins = np.array([-135.0, 135.0, -100.0, 100.0, 179.0])[np.arange(200) % 5]  # past 90 deg: w < 0 for half
    rots = Rotation.from_euler("z", spins[:, None], degrees=True) * rots
    mats = rots.as_matrix()
    got = np.asarray(jax.vmap(mat_to_quat_scipy)(jnp.asarray(mats, jnp.float32)))
    np.testing.assert_allclose(got, Rotation.from_matrix(mats).as_quat(), atol=1e-5)


def test_reset_matches_native(mjx_env):
    env, reset, _ = mjx_env
    for v in range(N_VARIATIONS):
        native, obs = native_env(NAME, v)
        state = reset(jax.random.PRNGKey(0), v)
        assert state.obs.shape == (39,)
        # measured 7.4e-5: the hand read one substep stale natively, the stock cylinder's 1e-4 tilt
        np.testing.assert_allclose(np.asarray(state.obs), obs, atol=2e-4)
        sim = state.sim
        np.testing.assert_allclose(np.asarray(sim.target_pos), native._target_pos, atol=1e-6)  # measured 4.6e-7
        np.testing.assert_allclose(np.asarray(sim.obj_init_pos), native.obj_init_pos, atol=1e-6)
        np.testing.assert_allclose(np.asarray(sim.init_tcp), native.init_tcp, atol=2e-4)
        np.testing.assert_allclose(np.asarray(sim.data.qpos), native.data.qpos, atol=2e-4)


def test_random_replay_matches_native(mjx_env):
    # measured (variations 0-2): obs 1.2e-4, reward 7e-5 (nothing touches the puck or the wall)
    assert len(list(random_replay(mjx_env, NAME, obs_atol=1e-3, reward_atol=1e-3))) == 25


def test_reward_on_native_states_is_exact(mjx_env):
    """The reward port alone, fed native observations and positions, driven by the expert (all branches)."""
    rewards, successes = [], []
    for st in reward_on_native_states(mjx_env, NAME, steps=120):  # reward within 1e-4: measured 2.4e-6 (float32)
        assert abs(float(st.metrics.object_grasped) - st.info["grasp_reward"]) < 1e-5
        assert abs(float(st.metrics.in_place) - st.info["in_place_reward"]) < 1e-5
        rewards.append(st.reward)
        successes.append(st.info["success"])
    # the midpoint branch (1 + 4 part1, puck before the wall), the goal branch (5 + 3 part2) and 10 were all compared
    assert (
        any(successes)
        and max(rewards) == 10.0
        and any(5.0 < r < 10.0 for r in rewards)
        and any(1.0 < r < 5.0 for r in rewards)
    )


def _drive(step_fn, get_obs, waypoints, push, n=40):
    """Move the hand (gripper open) through waypoints with a P controller, then push along `push` n steps."""
    for w in waypoints:
        for _ in range(200):
            err = np.asarray(w) - get_obs()[:3]
            if np.linalg.norm(err) < 0.004:
                break
            step_fn(np.r_[np.clip(err * 10, -1, 1), -1.0])
    for _ in range(n):
        step_fn(np.r_[push, -1.0])
    return get_obs()


@pytest.mark.parametrize("probe", ["puck", "fingers"])
def test_wall_blocks_puck_and_fingers(mjx_env, probe):
    """Pushed at the wall (+y), the puck / the open fingers stop where they stop natively (y 0.721 both)."""
    env, reset, step = mjx_env
    native, obs = native_env(NAME, 0)
    px, py = native.obj_init_pos[:2]
    waypoints = {
        "puck": [[px, py - 0.08, 0.25], [px, py - 0.08, 0.05]],  # behind the puck, low: push it into the wall
        "fingers": [[0.1, 0.55, 0.25], [0.1, 0.55, 0.1]],  # clear of the puck, claws below the wall's top
    }[probe]
    box = {"obs": obs, "state": reset(jax.random.PRNGKey(0), 0)}

    def native_step(a):
        box["obs"] = native.step(a)[0]

    def mjx_step(a):
        box["state"] = step(box["state"], jnp.asarray(a, jnp.float32))

    end_native = _drive(native_step, lambda: box["obs"], waypoints, [0.0, 1.0, 0.0])
    end_mjx = _drive(mjx_step, lambda: np.asarray(box["state"].obs), waypoints, [0.0, 1.0, 0.0])
    wall_face = 0.74
    if probe == "puck":
        assert end_native[5] + 0.02 == pytest.approx(wall_face, abs=2e-3)  # the puck rests on the wall
        # measured: puck 5.3e-3, hand 7.9e-3 apart over the push (the box puck tips a little more)
        np.testing.assert_allclose(end_mjx[4:7], end_native[4:7], atol=1e-2)
    np.testing.assert_allclose(end_mjx[:3], end_native[:3], atol=1e-2)  # fingers probe: measured 8e-4
    assert end_mjx[1] < wall_face  # the hand did not pass the wall


def test_scripted_expert_succeeds_in_mjx(mjx_env):
    """Natively the expert first succeeds at step 82 on variation 0; MJX: 81."""
    run = expert_side_by_side(mjx_env, NAME, steps=100)
    assert run.native_first is not None and run.mjx_first is not None
    assert abs(run.mjx_first - run.native_first) <= 3
    err = run.obs_error.max(axis=0)
    # measured (variations 0-4, here variation 0): hand and puck 1.3e-3-1.7e-2 (9.6e-3); the gripper
    # opening 0.029-0.032 (0.030): MJX's box-box contact of the pads on the squeezed puck leaves the
    # claws ~3 mm further apart (also open loop, with native's actions); the gripped puck's yaw
    # 0.056-0.115 (0.075) in the quaternion: the box stand-in for the cylinder turns differently
    # under the pads (C MuJoCo on the same cut model shows the same 0.048-0.114).
    assert err[POSITIONS].max() < 0.03
    assert err[GRIP].max() < 0.06
    assert err[QUAT].max() < 0.15
