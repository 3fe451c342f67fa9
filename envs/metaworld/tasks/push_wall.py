"""push-wall-v3: push the puck to the goal behind a wall (metaworld/envs/sawyer_push_wall_v3.py).

Reset is push-v3's (`Push.place`): reset_model puts the puck at rand_vec[:2]
and the goal at rand_vec[3:5], both at the puck's resting height after the hand
reset (objGeom's z, 0.019968); _set_obj_xyz writes qpos[9:12] only. The
readout is objGeom's position (the geom sits at the body origin) and its
quaternion as scipy's `Rotation.from_matrix(...).as_quat()` gives it:
(x, y, z, w), w's sign kept (`mat_to_quat_scipy`). The reward is the v2
`compute_reward`: push-v3's caging term, then 1 + 4 x the tolerance to a
waypoint (-0.05, 0.77, puck z) beside the wall's left end (x scaled by 3)
while the puck is short of y 0.75, 5 + 3 x the tolerance to the goal past it,
10 within 0.05 of the goal; success is `obj_to_target <= 0.07`.

Scene facts (metaworld 3.0.0's XML, checked in tests/test_metaworld_push_wall.py):
  * body `wall` at (0.1, 0.75, 0.06) holds two coincident boxes of half-size
    (0.12, 0.01, 0.06), i.e. x in [-0.02, 0.22], y in [0.74, 0.76], z up to
    0.12: geom37 (the brick box, contype 1 / conaffinity 1, default solref and
    solimp) and geom38 (class wall_col: contype 0 / conaffinity 1, solref
    (0.01, 1), solimp (0.99, 0.99, 0.01), the puck's own). Natively every wall
    contact comes twice, once per box.
  * the puck objGeom is a cylinder (r 0.02, half-height 0.02); the surgery
    makes it a box of the same extent.

Contacts natively (stock scene, C MuJoCo):
  * metaworld's expert, variations 0-4, 200 steps: the pads (and for a few
    steps the claws) on the puck, the puck on the table top. Nothing else:
    the expert grips the puck (effort 0.6) and carries it round the wall's
    left end, never touching the wall. 20 random-action episodes of 200 steps
    never reach the wall either.
  * driving the hand at the wall: the puck pushed into it stops on the wall
    face (y 0.72); the claws and pads hit the face (hand at z 0.1-0.15); the
    gripper base mesh eGripperBase (geom27, right_hand) hits the wall's top
    edge on low approaches (hand z <= 0.1 from the far side, 0.05 from the
    near one), carries the open gripper lowered onto the wall (the fingers
    straddle it, the base rests on top at hand z 0.08) and stops it moved
    along the wall line into the wall's end. The arm link l6 (contype 4 /
    conaffinity 2) cannot collide with the wall.

Collision plan: fingers x {puck, geom38}, puck x table top, puck x geom38:
10 box-box pairs, no mesh. One wall box, not two: with geom38's parameters
the fingers-into-wall probe stays within 1.0e-3 of the stock scene (geom37:
4.1e-3; both boxes: exact), the puck-into-wall probe within 5.2e-3 (there the
cylinder -> box change dominates, either way). Left out: the gripper base
mesh x wall, a mesh pair (window.py measured its mesh pairs roughly halving
MJX's CPU step rate; not measured here). Its gap, C MuJoCo, this cut vs stock
over a 40-step push: on the low approaches the hand stops 0.03-0.04 further
in (the fingers then hold it), lowered onto the wall it sinks 0.03 more, and
moved along the wall line with the gripper open it passes through the wall's
end (0.25). The puck cannot pass the wall in any of these, and none happens
in the expert runs.

Solver: Newton 5 iterations / 6 line-search steps (scene.py step 4). In C MuJoCo the cut at
5 / 10 and at the stock 50 / 50 give the same expert runs (variations 0-4,
150 steps) and wall probes to print precision; 3 / 6 moves variation 2's
first success from step 83 to 78.

Known gaps vs native (measured, MJX impl="jax" on CPU, float32):
  * reset observation 7.4e-5 (the hand read one substep stale natively, the
    stock cylinder's 1e-4 tilt on the table); random-action replay (25 steps,
    variations 0-2) 1.2e-4 in obs, 7e-5 in reward.
  * expert first success, variations 0-4, native / MJX: 82/81, 88/88, 83/83,
    76/76, 73/73 (open loop, native's actions replayed: 82, 87, 83, 76, 73).
    Max obs error over the first 100 steps: hand and puck 1.3e-3 to 1.7e-2
    (open loop <= 2.2e-3 / 6.6e-3); the gripper opening obs[3] 0.029-0.032
    (open loop the same: MJX's box-box contact of the pads on the squeezed
    puck leaves the claws ~3 mm further apart than C MuJoCo on the same
    model); the gripped puck's quaternion 0.056-0.115 (its yaw under the pads:
    the box turns unlike the cylinder; C MuJoCo on this cut shows the same
    0.048-0.114, so it is the cut, not MJX). Per-step reward differs by up to
    0.72 around the branch switches.
  * wall probes, MJX vs native: puck into wall 5.3e-3 (puck) / 7.9e-3 (hand),
    fingers into wall 8e-4; the base-mesh cases 0.027-0.04 as above.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from envs.metaworld import reward_utils
from envs.metaworld.sawyer import Readout, SawyerSim, SceneIds
from envs.metaworld.scene import CollisionPlan
from envs.metaworld.tasks.push import Push, objgeom_pose

XML = "sawyer_xyz/sawyer_push_wall_v3.xml"
WALL_GEOM = "geom38"  # the wall's `wall_col` box (geom37, the brick box, is the same box again)
TARGET_RADIUS = 0.05  # compute_reward's _TARGET_RADIUS: the reward's 10 branch
SUCCESS_RADIUS = 0.07  # evaluate_state: success = obj_to_target <= 0.07
MIDPOINT_XY = (-0.05, 0.77)  # compute_reward's waypoint beside the wall's left end
IN_PLACE_SCALING = (3.0, 1.0, 1.0)

PLAN = CollisionPlan(
    XML,
    touched=("objGeom", WALL_GEOM),
    support=(("objGeom", "body:tablelink"), ("objGeom", WALL_GEOM)),
    iterations=5,
    # scene step 8: of the 40 slots the 10 box-box pairs allocate, at most 12 touch after any step of the
    # 10-variation parity run (`python tools/diet_checks.py contact-count push-wall 10`); at 16, 63 MJX rows
    # instead of 135, mjx.step 1.55x faster on the 2-core CPU (64 envs), expert first successes within a step
    # of where they were and two of five a step nearer native (`contact-cap push-wall 64 5`).
    max_contacts=16,
)


@struct.dataclass
class PushWallMetrics:
    tcp_to_obj: jax.Array
    target_to_obj: jax.Array  # info obj_to_target; success: <= 0.07
    obj_to_midpoint: jax.Array  # scaled distance to the waypoint beside the wall
    in_place_midpoint: jax.Array  # in_place_part1
    in_place: jax.Array  # in_place_part2 (info in_place_reward)
    object_grasped: jax.Array  # info grasp_reward
    near_object: jax.Array


@dataclass(frozen=True)
class PushWall(Push):
    """push-v3's reset (Push.place) with the wall scene, goal space, readout and reward of push-wall-v3."""

    name: str = "push-wall"
    metaworld_name: str = "push-wall-v3"
    plan: CollisionPlan = PLAN
    goal_low: tuple = (-0.05, 0.85, 0.01)
    goal_high: tuple = (0.05, 0.9, 0.02)

    def objects(self, ids: SceneIds, data) -> jax.Array:
        return objgeom_pose(ids, data)

    def reward(self, action: jax.Array, r: Readout, sim: SawyerSim):
        obj = r.obs[4:7]
        tcp_opened = r.obs[3]
        midpoint = jnp.stack([jnp.asarray(MIDPOINT_XY[0], obj.dtype), jnp.asarray(MIDPOINT_XY[1], obj.dtype), obj[2]])
        scaling = jnp.asarray(IN_PLACE_SCALING)
        tcp_to_obj = jnp.linalg.norm(obj - r.tcp_center)
        obj_to_midpoint = jnp.linalg.norm((obj - midpoint) * scaling)
        obj_to_midpoint_init = jnp.linalg.norm((sim.obj_init_pos - midpoint) * scaling)  # midpoint z: the current obj z
        part1 = reward_utils.tolerance(
            obj_to_midpoint, bounds=(0.0, TARGET_RADIUS), margin=obj_to_midpoint_init, sigmoid="long_tail"
        )
        target_to_obj, _, part2 = self._goal_tolerance(obj, sim)
        grasped = self._caging(action, obj, r, sim)
        near = (tcp_to_obj < 0.02) & (tcp_opened > 0)
        reward = jnp.where(
            near,
            jnp.where(obj[1] > 0.75, 2.0 * grasped + 1.0 + 4.0 + 3.0 * part2, 2.0 * grasped + 1.0 + 4.0 * part1),
            2.0 * grasped,
        )
        reward = jnp.where(target_to_obj < TARGET_RADIUS, 10.0, reward)
        success = target_to_obj <= SUCCESS_RADIUS
        metrics = PushWallMetrics(
            tcp_to_obj, target_to_obj, obj_to_midpoint, part1, part2, grasped, (tcp_to_obj <= 0.03).astype(jnp.float32)
        )
        return reward, success, metrics
