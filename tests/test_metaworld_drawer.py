"""drawer-open-v3 / drawer-close-v3 in MJX against native metaworld.

Reset, random-action replay, the reward on native states, and the scripted
expert. MJX compiles slowly on CPU (about a minute per task): one env per
task, compiled once per module.
"""

import jax
import mujoco
import numpy as np
import pytest

from envs.metaworld.sawyer import SawyerEnv
from envs.metaworld.tasks import drawer
from envs.metaworld.tasks.drawer import DrawerClose, DrawerOpen
from tests.side_by_side import compiled_env, expert_side_by_side, native_env, random_replay, reward_on_native_states

pytestmark = pytest.mark.mjx  # needs Meta-World / MuJoCo MJX scenes, compile-heavy on CPU: `make test-fast` skips it

# tests/conftest.py sets XLA's CPU flag that MJX needs (MJX-NOTES.md).

N_VARIATIONS = 3
TASKS = {"drawer-open-v3": DrawerOpen, "drawer-close-v3": DrawerClose}

# Random-action replay tolerances (25 steps), from measurement:
#   open:  obs 2.3e-4, reward 2.3e-3 (no contact happens);
#   close: obs 6e-3, reward 0.11. MJX's box-box drops the claws' in-margin
#   contact with the pulled-out front panel at reset (drawer.py's docstring), so
#   the drawer's first nudge differs and the handle drifts; the reward's reach
#   term is a gaussian in the tcp-handle distance, steep at 5e-3.
REPLAY_TOL = {"drawer-open-v3": (1e-3, 1e-2), "drawer-close-v3": (1e-2, 0.2)}


@pytest.fixture(scope="module", params=list(TASKS))
def mjx_env(request):
    return request.param, *compiled_env(TASKS[request.param](), N_VARIATIONS)


def test_scene_facts_the_port_relies_on():
    """The unnamed geoms the plans name, the drawer chain offset, the slide joint."""
    env = SawyerEnv(DrawerClose())  # builds the surgery model only (no MJX)
    m = env.model
    ids = env.ids
    link = ids.body("drawer_link")
    for name, gtype, size in [
        ("geom44", mujoco.mjtGeom.mjGEOM_BOX, [0.1, 0.008, 0.052]),  # front panel
        ("geom45", mujoco.mjtGeom.mjGEOM_BOX, [0.1, 0.008, 0.052]),  # back panel
        ("geom48", mujoco.mjtGeom.mjGEOM_BOX, [0.1, 0.09, 0.008]),  # bottom
        ("geom49", mujoco.mjtGeom.mjGEOM_CAPSULE, [0.009, 0.03, 0.0]),  # handle arm
        ("geom50", mujoco.mjtGeom.mjGEOM_CAPSULE, [0.009, 0.05, 0.0]),  # handle bar
        ("geom51", mujoco.mjtGeom.mjGEOM_CAPSULE, [0.009, 0.03, 0.0]),  # handle arm
    ]:
        g = ids.geom(name)
        assert m.geom_bodyid[g] == link and m.geom_type[g] == gtype, name
        np.testing.assert_allclose(m.geom_size[g], size, atol=1e-9)
    wall = ids.geom("geom5")
    assert m.geom_bodyid[wall] == ids.body("RetainingWall")
    np.testing.assert_allclose(m.geom_pos[wall], [0.0, 0.39, 0.0])  # the back wall
    np.testing.assert_allclose(drawer._drawer_link_offset(m), [0.0, -0.01, 0.09], atol=1e-12)
    assert ids.joint_qpos("goal_slidey") == 9  # metaworld's _set_obj_xyz writes qpos[9]
    assert m.npair == 4 * 2 + 2  # 4 fingers x (the handle bar + front panel), 2 wall pairs


def test_reset_matches_native(mjx_env):
    name, env, reset, _ = mjx_env
    for v in range(N_VARIATIONS):
        native, obs = native_env(name, v)
        state = reset(jax.random.PRNGKey(0), v)
        assert state.obs.shape == (39,)
        # natively the hand is read one substep stale after the hand reset (8e-5)
        np.testing.assert_allclose(np.asarray(state.obs), obs, atol=2e-4)
        sim = state.sim
        np.testing.assert_allclose(np.asarray(sim.target_pos), native._target_pos, atol=1e-6)
        np.testing.assert_allclose(np.asarray(sim.obj_init_pos), native.obj_init_pos, atol=1e-6)
        np.testing.assert_allclose(np.asarray(sim.init_tcp), native.init_tcp, atol=2e-4)
        np.testing.assert_allclose(np.asarray(sim.body_pos), native.model.body_pos, atol=1e-6)
        np.testing.assert_allclose(np.asarray(sim.data.qpos), native.data.qpos, atol=2e-4)


def test_random_replay_matches_native(mjx_env):
    name, *env_fns = mjx_env
    obs_tol, reward_tol = REPLAY_TOL[name]
    assert len(list(random_replay(env_fns, name, obs_atol=obs_tol, reward_atol=reward_tol))) == 25


def test_reward_on_native_states_is_exact(mjx_env):
    """The reward port alone: fed native observations and positions, it gives native reward and success
    (within 1e-4: measured 4e-6, float32).

    Driven by the expert, so the success / opening branches are exercised.
    """
    name, *env_fns = mjx_env
    steps = list(reward_on_native_states(env_fns, name, steps=100))
    assert (
        any(st.info["success"] for st in steps) and max(st.reward for st in steps) > 8.0
    )  # the high-reward branch too


def test_scripted_expert_succeeds_in_mjx(mjx_env):
    """Natively the expert first succeeds at step 87 (open) / 79 (close) on variation 0; MJX: 86 / 78."""
    name, *env_fns = mjx_env
    run = expert_side_by_side(env_fns, name, steps=110)
    assert run.native_first is not None and run.mjx_first is not None
    assert run.mjx_first <= run.native_first + 3
    # measured: 0.019 (open: the hand mesh, not collided in MJX, grazes the handle natively), 0.007 (close)
    assert run.obs_error.max() < 0.03
    # where the expert left the drawer (open: pulled past the joint range; close: shut against the wall)
    np.testing.assert_allclose(float(run.state.sim.data.qpos[9]), run.native.data.qpos[9], atol=1e-3)


def test_pairs_are_capped_at_condim_3_and_mjx_solves_fewer_rows():
    """scene.make_mjx_ready step 7: no torsional friction on any pair; drawer-close's MJX rows 136 -> 112
    (its 24 finger contact slots lose a row each)."""
    import dataclasses

    from envs.metaworld import scene

    plan = dataclasses.replace(DrawerClose().plan, max_contacts=None)  # every slot: step 8's cap apart
    capped, mixed = (scene.make_mjx_ready(p) for p in (plan, dataclasses.replace(plan, max_condim=None)))
    assert plan.max_condim == 3 and capped.pair_dim.max() == 3
    assert (mixed.pair_dim == 4).sum() == 8  # the finger pairs: the pads are condim 4 in metaworld's XML
    rows = {name: scene.census(m) for name, m in (("capped", capped), ("mixed", mixed))}
    assert rows["capped"].mjx_contact_slots == rows["mixed"].mjx_contact_slots == 32
    assert (rows["mixed"].mjx_constraint_rows, rows["capped"].mjx_constraint_rows) == (136, 112)


def test_contact_cap_keeps_the_deepest_slots_and_their_rows_only():
    """scene.make_mjx_ready step 8: with max_contacts=k MJX allocates k contact slots (drawer-close: 32 -> 8,
    rows 112 -> 40) and fills them with the deepest contacts, so where no more than k touch, the touching
    ones are those of the uncapped scene; where more touch, only k do."""
    import dataclasses

    from mujoco import mjx

    from envs.metaworld import scene

    plan = DrawerClose().plan
    assert plan.max_contacts == 16 and scene.census(scene.make_mjx_ready(plan)).mjx_constraint_rows == 64
    models = {k: scene.make_mjx_ready(dataclasses.replace(plan, max_contacts=k)) for k in (None, 8, 2)}
    census = {k: scene.census(m) for k, m in models.items()}
    assert (census[None].mjx_contact_slots, census[None].mjx_constraint_rows) == (32, 112)
    assert (census[8].mjx_contact_slots, census[8].mjx_constraint_rows) == (8, 40)

    def touching(model):  # the shut drawer moved 2 cm into the wall: its bottom panel penetrates it
        model.body_pos[model.body("drawer").id, 1] += 0.02
        native = mujoco.MjData(model)
        mujoco.mj_kinematics(model, native)  # MuJoCo's kinematics, so that only MJX's collision compiles
        m = mjx.put_model(model, impl="jax")
        with jax.numpy_rank_promotion("allow"):
            d = jax.jit(lambda d: mjx.collision(m, d))(mjx.put_data(model, native, impl="jax"))
        c = d._impl.contact
        return np.sort(np.asarray(c.dist)[np.asarray(c.dist) < np.asarray(c.includemargin)])

    full = touching(models[None])
    assert 2 < full.size <= 8, full  # the bottom panel's box-box contacts with the wall
    np.testing.assert_allclose(touching(models[8]), full, atol=1e-7)
    np.testing.assert_allclose(touching(models[2]), full[:2], atol=1e-7)


def test_max_contacts_env_option_overrides_the_plan_and_refuses_negatives():
    from envs import registry

    assert registry.parse_options("mt5", "max_contacts=16") == {"max_contacts": 16}
    assert registry.make("drawer-close", max_contacts=16).task.plan.max_contacts == 16
    assert registry.make("drawer-close", max_contacts=0).task.plan.max_contacts is None
    assert registry.make("drawer-close").task.plan == DrawerClose().plan
    with pytest.raises(ValueError, match="max_contacts=-1: expected >= 1"):
        registry.make("drawer-close", max_contacts=-1)


def test_one_drawer_physics_batch_keeps_the_largest_cap_and_none_means_every_slot():
    """physics_batches=scene steps both drawers under scene.union_plan: its cap must cover each plan's."""
    import dataclasses

    from envs.metaworld import scene

    assert scene.union_plan([DrawerOpen().plan, DrawerClose().plan]).max_contacts == 16
    wider = dataclasses.replace(DrawerClose().plan, max_contacts=24)
    assert scene.union_plan([DrawerOpen().plan, wider]).max_contacts == 24
    assert scene.union_plan([DrawerOpen().plan, dataclasses.replace(wider, max_contacts=None)]).max_contacts is None
