"""push-back-v3: bring the block back, towards the robot, to the goal (metaworld/envs/sawyer_push_back_v3.py).

Reset is push-v3's (`Push.place`): reset_model puts the block at rand_vec[:2]
(y 0.8-0.85) and the goal at rand_vec[3:5] (y 0.6-0.7), both at the block's
resting height after the hand reset (objGeom's z, 0.019968); _set_obj_xyz
writes qpos[9:12] only. The readout is objGeom's position (the geom sits at
the body origin) and its quaternion in scipy's (x, y, z, w) convention
(`sawyer.mat_to_quat_scipy`). The reward is the v2 `compute_reward`:
the Hamacher product of the push-back caging override
(`reward_utils.push_back_gripper_caging_reward`, OBJ_RADIUS 0.007) and the
goal tolerance, plus 1 + 5 x the tolerance while the tcp is within 0.01 of the
block, the gripper partly closed (0 < obs[3] < 0.55) and the block moved more
than 0.01 towards the goal; 10 within 0.05 of the goal. Success is
`target_to_obj <= 0.07`. The override reads `init_left_pad` /
`init_right_pad`, which metaworld takes once as views of data.xpos: they are
the current pads, and are passed as such (checked on native states in
tests/test_metaworld_push_back.py).

Scene facts (metaworld 3.0.0's XML, checked in the tests): the block objGeom
is a box already (half-size 0.02, friction (2, 0.1, 0.002), condim 4), on a
free joint whose body inertia is 1e5: it slides and lifts but never turns
(its quaternion stays at identity to 1e-6). The stock scene loads in MJX as
it is (180 contact slots, through the arm and gripper meshes); nothing in it
is a cylinder.

Contacts natively (stock scene, C MuJoCo): metaworld's expert, variations
0-4, 200 steps: the pads (and for a few steps the claws) on the block, the
block on the table top; nothing else (the expert grips the block with effort
0.9 and carries it, lifted, to the goal). 20 random-action episodes of 200
steps: only the block on the table. Collision plan, as push's: fingers x
block, block x table top: 5 box-box pairs, 20 MJX contact slots, no mesh.

Solver: Newton 5 iterations / 6 line-search steps (scene.py step 4). In C MuJoCo the cut at
5 / 10 reproduces the stock scene (all its pairs, 50 / 50) exactly, bit for
bit, over 500 expert steps on variations 0-4 and 200 random steps: the
dropped pairs never touch and Newton converges in under 5 iterations here.
3 / 6 drifts by up to 2e-2 on variation 2 over 500 steps.

Known gaps vs native (measured, MJX impl="jax" on CPU, float32):
  * reset observation 8.6e-8; random-action replay (25 steps, variations
    0-2) 7.5e-5 in obs, 6.5e-6 in reward.
  * expert first success, variations 0-4, native / MJX: 81/82, 85/86, none
    within 200 steps in either (natively at 274), 73/74, 75/75. Max obs error
    over the first 100 steps: hand and block <= 9.6e-3, quaternion 7e-7, the
    gripper opening obs[3] 0.032-0.060. The opening is MJX's own: replaying
    native's actions open loop, hand and block stay within 1.1e-3 / 3.4e-3
    while obs[3] is off by 0.024-0.052: MJX's box-box contact of the pads on
    the squeezed block leaves the claws up to 2.4-5.2 mm further apart than C
    MuJoCo does on the same model (not the pairs' 1 mm margin: C with margin 0
    goes the other way, 1.8 mm closer). Per-step reward differs by up to 3.5 around the grasp,
    where the bonus and goal branches switch a step apart.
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

XML = "sawyer_xyz/sawyer_push_back_v3.xml"
OBJ_RADIUS = 0.007  # SawyerPushBackEnvV3.OBJ_RADIUS (the caging reward's lower pad bound)
TARGET_RADIUS = 0.05  # SawyerPushBackEnvV3.TARGET_RADIUS: the reward's 10 branch
SUCCESS_RADIUS = 0.07  # evaluate_state: success = target_to_obj <= 0.07

PLAN = CollisionPlan(XML, touched=("objGeom",), support=(("objGeom", "body:tablelink"),), iterations=5)


@struct.dataclass
class PushBackMetrics:
    tcp_to_obj: jax.Array
    tcp_opened: jax.Array  # obs[3]; the bonus needs 0 < tcp_opened < 0.55
    target_to_obj: jax.Array  # info obj_to_target; success: <= 0.07
    in_place: jax.Array  # info in_place_reward
    object_grasped: jax.Array  # info grasp_reward (the push-back caging override)
    near_object: jax.Array


@dataclass(frozen=True)
class PushBack(Push):
    """push-v3's reset (Push.place) with the push-back scene, goal space, readout and reward."""

    name: str = "push-back"
    metaworld_name: str = "push-back-v3"
    plan: CollisionPlan = PLAN
    goal_low: tuple = (-0.1, 0.6, 0.0199)
    goal_high: tuple = (0.1, 0.7, 0.0201)

    def objects(self, ids: SceneIds, data) -> jax.Array:
        return objgeom_pose(ids, data)

    def reward(self, action: jax.Array, r: Readout, sim: SawyerSim):
        obj = r.obs[4:7]
        tcp_opened = r.obs[3]
        tcp_to_obj = jnp.linalg.norm(obj - r.tcp_center)
        target_to_obj, target_to_obj_init, in_place = self._goal_tolerance(obj, sim)
        # metaworld's init_left_pad / init_right_pad are views of data.xpos (SawyerXYZEnv.__init__),
        # so they always read the current pads: pass those.
        grasped = reward_utils.push_back_gripper_caging_reward(
            action,
            obj,
            OBJ_RADIUS,
            tcp_center=r.tcp_center,
            left_pad=r.left_pad,
            right_pad=r.right_pad,
            init_left_pad=r.left_pad,
            init_right_pad=r.right_pad,
            init_tcp=sim.init_tcp,
            obj_init_pos=sim.obj_init_pos,
        )
        reward = reward_utils.hamacher_product(grasped, in_place)
        bonus = (
            (tcp_to_obj < 0.01) & (tcp_opened > 0) & (tcp_opened < 0.55) & (target_to_obj_init - target_to_obj > 0.01)
        )
        reward = jnp.where(bonus, reward + 1.0 + 5.0 * in_place, reward)
        reward = jnp.where(target_to_obj < TARGET_RADIUS, 10.0, reward)
        success = target_to_obj <= SUCCESS_RADIUS
        metrics = PushBackMetrics(
            tcp_to_obj, tcp_opened, target_to_obj, in_place, grasped, (tcp_to_obj <= 0.03).astype(jnp.float32)
        )
        return reward, success, metrics
