"""drawer-open-v3 / drawer-close-v3: pull the drawer open, push it shut.

metaworld/envs/sawyer_drawer_open_v3.py and sawyer_drawer_close_v3.py share
one scene (sawyer_xyz/sawyer_drawer.xml), bounds and hand reset; they differ
in the drawer's start (closed / pulled out by 0.15), the goal, the object
readout (open: handle position and drawer_link's (w, x, y, z) quaternion;
close: handle position 0.05 higher and a zero quaternion) and the reward.

Scene facts this port relies on (metaworld 3.0.0's XML, checked in
tests/test_metaworld_drawer.py):
  * body chain drawer -> (unnamed) -> drawercase_link -> drawer_link, all
    unrotated; drawer_link slides along y on `goal_slidey` (range [-0.16, 0],
    qpos 9). reset_model moves the `drawer` body to rand_vec.
  * The drawer's colliding geoms are unnamed boxes / capsules (its meshes,
    handle `objGeom` included, never collide). The scene surgery names them
    `geom<i>`: geom44 / geom45 / geom48 the front / back / bottom panels,
    geom49 / geom51 the handle's two arms and geom50 its bar (capsules along
    y / x); geom5 is the table's back RetainingWall.
  * Natively (expert runs, variations 0..4) the gripper only ever touches the
    handle bar (the left pad and claw: hooked behind it to pull, against it
    to push; in drawer-open the right_hand mesh also grazes it for a few
    steps) and, at drawer-close's reset, the top of the front panel (the
    pulled-out drawer starts under the open claws). The drawer's other
    contacts are its back / bottom panels against the table's RetainingWall
    when shut. Drawer and casing never collide (parent / child bodies): the
    joint range is what stops the drawer, both natively and here, except
    against the wall (WALL_PAIRS, drawer-close only: drawer-open pulls away
    from it).

The plans therefore collide the fingers with the bar alone, not the handle's
two arms: drawer-open's MJX contact slots / rows 24 / 88 -> 8 / 40,
drawer-close's 48 / 160 -> 32 / 112, parity figures unchanged to the printed
digit (`python -m envs.metaworld.parity --tasks drawer-open,drawer-close`). A
policy that pushed on an arm natively passes through it here; the native
bridge (`experiments.evaluate --backend both`) shows whether trained policies
lean on that.

Known MJX gap, and its fix: MJX's box-box collision (jax impl) emits no contact
for boxes that are apart but within the pair's margin (0.001, from the finger
geoms); C MuJoCo does. At drawer-close's reset the open claws sit 7e-5 above
the pulled-out front panel: natively they touch it from the first substep, in
MJX only once they penetrate. With the stock fingers the drawer's first nudge
differed and the handle drifted apart by up to 1.5e-2 over 30 random steps
(5 variations), the expert succeeding one step early on all five. drawer-close
therefore folds the finger margin into the finger boxes (scene step 5, as
faucet-open does): random-step obs error 1.5e-2 -> 1.9e-3, reward error
0.18 -> 0.037, expert first successes on the native step on three variations
and within one on the other two (`python -m envs.metaworld.parity --tasks
drawer-close`).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from envs.metaworld import reward_utils
from envs.metaworld.sawyer import Placement, Readout, SawyerSim, SceneIds
from envs.metaworld.scene import CollisionPlan
from envs.metaworld.tasks.common import HandSpaceGoals

XML = "sawyer_xyz/sawyer_drawer.xml"
HANDLE_GEOMS = ("geom49", "geom50", "geom51")  # the U handle: arm, bar, arm (capsules on drawer_link)
HANDLE_BAR = "geom50"  # the only part of the handle the gripper touches natively: the plans collide with it alone
FRONT_GEOM = "geom44"  # the drawer's front panel (box on drawer_link)
# drawer-close drives the drawer shut every episode, where natively its back and
# bottom panels (geom45, geom48) hit the table's back RetainingWall (geom5) and
# stop it at slide +0.001. With the joint limit alone MJX overshoots to +0.026
# (2.5 cm into the wall); with these two pairs it stops at +0.001 as natively.
WALL_PAIRS = (("geom45", "geom5"), ("geom48", "geom5"))
HANDLE_OFFSET = (0.0, -0.16, 0.0)  # _get_pos_objects: drawer_link origin -> handle
OPEN_MAX_DIST = 0.2  # drawer-open's maxDist
CLOSE_MAX_DIST = 0.15  # drawer-close's maxDist: how far reset pulls the drawer out
CLOSE_TARGET_RADIUS = (
    0.05  # drawer-close reads self.TARGET_RADIUS: SawyerXYZEnv's 0.05, not its own _TARGET_RADIUS 0.04
)

# Solver: Newton, 5 iterations / 6 line-search steps (scene.py step 4), as push; measured at 5 / 10: The constraint
# set is small (the mocap weld, finger / slide joint limits, a few finger-handle
# contacts, in drawer-close the panel-wall contacts) and Newton converges on it
# in a few iterations. Measured: MJX expert rollouts (100 steps, variations
# 0..4) with the stock 50 / 50 agree with 5 / 10 to 1e-4 in every observation
# and in the success step, and the surgery model run by C MuJoCo at 5 / 10
# reproduces native metaworld (stock 50 / 50) to 1e-7 in qpos over 30 random
# steps. Fewer iterations are unrolled, so compile and step faster.
ITERATIONS, LS_ITERATIONS = 5, 6
# Contact slots MJX keeps (scene step 8): drawer-close's pairs allocate 32, of which at most 12 touch after
# any step of a 10-variation parity run (500 random + 500 expert steps; `python tools/diet_checks.py
# contact-count drawer-close 10`). At 16: 64 MJX rows instead of 112, mjx.step 1.76x faster on the 2-core CPU
# (64 envs), every parity figure unchanged (`contact-cap drawer-close 64 5`). drawer-open's 8 slots are
# under it; it is on both plans so that their union (one drawer physics batch) keeps it.
MAX_CONTACTS = 16


def _drawer_link_offset(model: mujoco.MjModel) -> np.ndarray:
    """drawer_link's origin relative to the `drawer` body at slide qpos 0 (the chain is unrotated)."""
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "drawer_link")
    top = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "drawer")
    offset = np.zeros(3)
    while b != top:
        if not np.allclose(model.body_quat[b], [1.0, 0.0, 0.0, 0.0]):
            raise ValueError("drawer body chain is rotated; the offset arithmetic assumes it is not")
        offset += model.body_pos[b]
        b = model.body_parentid[b]
    return offset


@struct.dataclass
class DrawerOpenState:
    handle_init_pos: jax.Array  # [3] compute_reward's handle_pos_init: _target_pos + (0, maxDist, 0)


@struct.dataclass
class DrawerOpenMetrics:
    gripper_error: jax.Array  # |handle - hand| (info near_object: <= 0.03)
    gripped: jax.Array  # obs[3], the gripper opening
    handle_error: jax.Array  # |handle - target| (info obj_to_target; success: <= 0.03)
    caging: jax.Array  # reward_for_caging (grasp_reward)
    opening: jax.Array  # reward_for_opening (in_place_reward)
    near_object: jax.Array


@struct.dataclass
class DrawerCloseMetrics:
    tcp_to_obj: jax.Array
    target_to_obj: jax.Array  # obj_to_target; success: <= TARGET_RADIUS + 0.015
    object_grasped: jax.Array  # the reach term (grasp_reward)
    in_place: jax.Array
    near_object: jax.Array


@dataclass(frozen=True)
class _Drawer(HandSpaceGoals):
    """What both drawer tasks share: the scene, bounds, variations and the drawer body's move."""

    hand_init_pos: tuple = (0.0, 0.6, 0.2)
    hand_low: tuple = (-0.5, 0.40, 0.05)
    hand_high: tuple = (0.5, 1.0, 0.5)

    def _handle(self, ids: SceneIds, data, lift: float) -> jax.Array:
        return data.xpos[ids.body("drawer_link")] + jnp.asarray(HANDLE_OFFSET) + jnp.asarray([0.0, 0.0, lift])

    def _move_drawer(self, ids: SceneIds, body_pos: jax.Array, rand_vec: jax.Array) -> jax.Array:
        """model.body("drawer").pos = rand_vec (obj_low == obj_high in y, z: (x, 0.9, 0))."""
        return body_pos.at[ids.body("drawer")].set(rand_vec[:3].astype(body_pos.dtype))


@dataclass(frozen=True)
class DrawerOpen(_Drawer):
    name: str = "drawer-open"
    metaworld_name: str = "drawer-open-v3"
    plan: CollisionPlan = CollisionPlan(
        XML, touched=(HANDLE_BAR,), iterations=ITERATIONS, ls_iterations=LS_ITERATIONS, max_contacts=MAX_CONTACTS
    )

    def place(self, ids: SceneIds, qpos: jax.Array, body_pos: jax.Array, rand_vec: jax.Array) -> Placement:
        """reset_model: drawer body to rand_vec (drawer closed, slide at its hand-reset value ~0).

        obj_init_pos = rand_vec; _target_pos = rand_vec + (0, -0.16 - maxDist, 0.09).
        """
        obj_init_pos = rand_vec[:3]
        target = obj_init_pos + jnp.asarray([0.0, -0.16 - OPEN_MAX_DIST, 0.09])
        state = DrawerOpenState(target + jnp.asarray([0.0, OPEN_MAX_DIST, 0.0]))
        return Placement(qpos, obj_init_pos, target, self._move_drawer(ids, body_pos, rand_vec), state)

    def objects(self, ids: SceneIds, data) -> jax.Array:
        """[14]: handle position, drawer_link's quaternion in MuJoCo's (w, x, y, z) order, then zeros."""
        return jnp.concatenate([self._handle(ids, data, 0.0), data.xquat[ids.body("drawer_link")], jnp.zeros(7)])

    def reward(self, action: jax.Array, r: Readout, sim: SawyerSim):
        del action
        gripper = r.obs[:3]  # the hand, not the tcp
        handle = r.obs[4:7]
        handle_error = jnp.linalg.norm(handle - sim.target_pos)
        opening = reward_utils.tolerance(handle_error, bounds=(0.0, 0.02), margin=OPEN_MAX_DIST, sigmoid="long_tail")
        scale = jnp.asarray([3.0, 3.0, 1.0])
        gripper_error = (handle - gripper) * scale
        gripper_error_init = (sim.task_state.handle_init_pos - sim.init_tcp) * scale
        caging = reward_utils.tolerance(
            jnp.linalg.norm(gripper_error),
            bounds=(0.0, 0.01),
            margin=jnp.linalg.norm(gripper_error_init),
            sigmoid="long_tail",
        )
        reward = 5.0 * (caging + opening)
        success = handle_error <= 0.03
        distance = jnp.linalg.norm(handle - gripper)
        metrics = DrawerOpenMetrics(
            distance, r.obs[3], handle_error, caging, opening, (distance <= 0.03).astype(jnp.float32)
        )
        return reward, success, metrics


@dataclass(frozen=True)
class DrawerClose(_Drawer):
    name: str = "drawer-close"
    metaworld_name: str = "drawer-close-v3"
    plan: CollisionPlan = CollisionPlan(
        XML,
        touched=(HANDLE_BAR, FRONT_GEOM),
        support=WALL_PAIRS,
        iterations=ITERATIONS,
        ls_iterations=LS_ITERATIONS,
        max_contacts=MAX_CONTACTS,
        fold_finger_margin=True,  # the claws rest within the margin of the front panel at reset: see the module docstring
    )

    def place(self, ids: SceneIds, qpos: jax.Array, body_pos: jax.Array, rand_vec: jax.Array) -> Placement:
        """reset_model: drawer body to rand_vec, slide to -maxDist (pulled out), goal at the shut handle.

        _target_pos = rand_vec + (0, -0.16, 0.09); obj_init_pos is then re-read
        as _get_pos_objects() of the pulled-out drawer (after set_state's
        mj_forward): drawer_link's origin from the moved body by the static
        chain offset and the slide, plus the handle offset.
        """
        slide = -CLOSE_MAX_DIST
        target = rand_vec[:3] + jnp.asarray([0.0, -0.16, 0.09])
        link = rand_vec[:3] + jnp.asarray(_drawer_link_offset(ids.model), jnp.float32) + jnp.asarray([0.0, slide, 0.0])
        obj_init_pos = link + jnp.asarray(HANDLE_OFFSET) + jnp.asarray([0.0, 0.0, 0.05])
        qpos = qpos.at[ids.joint_qpos("goal_slidey")].set(slide)  # _set_obj_xyz: qpos[9] only, qvel kept
        return Placement(qpos, obj_init_pos, target, self._move_drawer(ids, body_pos, rand_vec))

    def objects(self, ids: SceneIds, data) -> jax.Array:
        """[14]: handle position + 0.05 in z, a zero quaternion, then zeros."""
        return jnp.concatenate([self._handle(ids, data, 0.05), jnp.zeros(11)])

    def reward(self, action: jax.Array, r: Readout, sim: SawyerSim):
        obj = r.obs[4:7]
        target_to_obj = jnp.linalg.norm(obj - sim.target_pos)
        target_to_obj_init = jnp.linalg.norm(sim.obj_init_pos - sim.target_pos)
        in_place = reward_utils.radius_tolerance(target_to_obj, target_to_obj_init, CLOSE_TARGET_RADIUS, "long_tail")
        handle_reach_radius = 0.005
        tcp_to_obj = jnp.linalg.norm(obj - r.tcp_center)
        tcp_to_obj_init = jnp.linalg.norm(sim.obj_init_pos - sim.init_tcp)
        reach = reward_utils.radius_tolerance(tcp_to_obj, tcp_to_obj_init, handle_reach_radius, "gaussian")
        gripper_closed = jnp.clip(action[-1], 0.0, 1.0)
        reach = reward_utils.hamacher_product(reach, gripper_closed)
        success = target_to_obj <= CLOSE_TARGET_RADIUS + 0.015
        reward = 10.0 * jnp.where(success, 1.0, reward_utils.hamacher_product(reach, in_place))
        metrics = DrawerCloseMetrics(
            tcp_to_obj, target_to_obj, reach, in_place, (tcp_to_obj <= 0.01).astype(jnp.float32)
        )
        return reward, success, metrics
