"""envs.metaworld.profile: the stage chain is mjx.step, and the bench's profile table reads its rows (CPU)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from envs.metaworld import profile
from experiments import bench

pytestmark = pytest.mark.mjx  # steps a small MuJoCo MJX model (no Meta-World scene): `make test-fast` skips it

# a box dropped onto a plane and a hinged arm: contacts, a constraint solve and a joint chain
XML = """
<mujoco>
  <option timestep="0.0025" iterations="5" ls_iterations="10"/>
  <worldbody>
    <geom type="plane" size="1 1 0.1"/>
    <body pos="0 0 0.05"><freejoint/><geom type="box" size="0.05 0.05 0.05" mass="0.1"/></body>
    <body pos="0.3 0 0.3"><joint type="hinge" axis="0 1 0" damping="0.1"/><geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/></body>
  </worldbody>
</mujoco>
"""


def small_model_and_datas(n: int):
    """The model above in MJX and n datas of it, the boxes placed at slightly different heights (tests/test_mjx_swaps.py
    replays it too)."""
    model = mjx.put_model(mujoco.MjModel.from_xml_string(XML), impl="jax")
    data = mjx.make_data(model, impl="jax")
    qpos = (
        jnp.broadcast_to(data.qpos, (n, data.qpos.shape[0])).at[:, 2].add(jnp.linspace(-0.01, 0.01, n))
    )  # some boxes sink in
    return model, jax.vmap(lambda q: data.replace(qpos=q))(qpos)


@pytest.fixture(scope="module")
def jitted():
    """The model, 3 placed datas, and the batched mjx.step / mjx.forward / post_step_positions, jitted once for the
    module: op by op, MJX would compile every op on its own."""
    from envs.metaworld.sawyer import post_step_positions

    model, data = small_model_and_datas(3)
    batched = lambda f: jax.jit(jax.vmap(lambda x: f(model, x)))
    return model, data, batched(mjx.step), batched(mjx.forward), batched(post_step_positions)


def test_the_stages_in_order_are_mjx_step(jitted):
    model, data, step, _, _ = jitted

    def staged(d):
        for fn in profile._stage_fns(model).values():
            d = jax.vmap(fn)(d)
        return d

    with jax.numpy_rank_promotion("allow"):
        d, want = jax.jit(staged)(data), step(data)
    assert list(profile._stage_fns(model)) == list(profile.STAGES)
    for field in ("qpos", "qvel", "qacc"):
        np.testing.assert_allclose(getattr(d, field), getattr(want, field), atol=1e-6)
    assert float(jnp.abs(want.qvel[:, 2]).max()) > 0  # the step moved something: the check is not vacuous


def test_profile_table_lists_each_profiled_scene_and_its_largest_stage():
    stages = {f"{s}_ms": 1.0 for s in profile.STAGES} | {"solver_ms": 6.0}
    shares = {s: v / 11.0 for s, v in zip(profile.STAGES, (1, 1, 1, 1, 6, 1))}
    row = {
        "env": "drawer-open",
        "n_envs": 8,
        "profile": {
            "n_envs": 8,
            **stages,
            "step_ms": 9.0,
            "contact_slots": 24,
            "active_contacts": 0.5,
            "constraint_rows": 7,
            "shares": shares,
        },
    }
    lines = bench.profile_table([row])
    assert lines[-1].startswith("| drawer-open | 8 | 24 | 0.5 | 7 |") and lines[-1].endswith("| 9.00 | solver 55% |")
    assert bench.profile_table([]) == []


def test_kinematics_after_the_substeps_gives_what_a_full_forward_would(jitted):
    """sawyer.post_step_positions: the kinematic fields the env reads, and the next step, are those of mjx.forward."""
    _, data, step, forward, kinematics = jitted
    with jax.numpy_rank_promotion("allow"):
        stepped = step(data)
        full, light = forward(stepped), kinematics(stepped)
        after_full, after_light = step(full), step(light)
    for field in ("xpos", "xquat", "geom_xpos", "geom_xmat", "qpos", "time", "qacc_warmstart"):
        np.testing.assert_allclose(getattr(light, field), getattr(full, field), atol=1e-6)
    for field in ("qpos", "qvel", "qacc_warmstart"):
        np.testing.assert_allclose(getattr(after_light, field), getattr(after_full, field), atol=1e-6)
    assert not np.allclose(full.qacc, light.qacc)  # the forward did run a solve that kinematics skipped


def test_kinematics_at_reset_gives_the_first_step_a_forward_would(jitted):
    """SawyerEnv.reset: kinematics on the freshly placed data, not mjx.forward; the first step is unchanged."""
    _, data, step, forward, kinematics = jitted  # blank data with placed qpos, as a reset builds it
    with jax.numpy_rank_promotion("allow"):
        full, light = forward(data), kinematics(data)
        after_full, after_light = step(full), step(light)
    for field in ("xpos", "xquat", "geom_xpos", "geom_xmat", "site_xpos"):
        np.testing.assert_allclose(getattr(light, field), getattr(full, field), atol=1e-6)
    for field in ("qpos", "qvel", "qacc_warmstart", "xpos"):
        np.testing.assert_allclose(getattr(after_light, field), getattr(after_full, field), atol=1e-6)
    assert float(jnp.abs(after_full.qvel).max()) > 0  # the step moved something
