"""push-back-v3: push the block back, towards the robot, to the goal (metaworld/envs/sawyer_push_back_v3.py).

DRAFT docstring: filled in with measurements.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from envs.metaworld import reward_utils
from envs.metaworld.sawyer import Readout, SawyerSim, SceneIds
from envs.metaworld.scene import CollisionPlan
from envs.metaworld.tasks.push import Push
from envs.metaworld.tasks.push_wall import mat_to_quat_scipy

XML = "sawyer_xyz/sawyer_push_back_v3.xml"
OBJ_RADIUS = 0.007  # SawyerPushBackEnvV3.OBJ_RADIUS (the caging reward's lower pad bound)
TARGET_RADIUS = 0.05  # SawyerPushBackEnvV3.TARGET_RADIUS: the reward's 10 branch
SUCCESS_RADIUS = 0.07  # evaluate_state: success = target_to_obj <= 0.07

PLAN = CollisionPlan(XML, touched=("objGeom",), support=(("objGeom", "body:tablelink"),), iterations=5, ls_iterations=10)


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
        """[14]: objGeom's position and quaternion in scipy's (x, y, z, w) convention, then zeros."""
        g = ids.geom("objGeom")
        return jnp.concatenate([data.geom_xpos[g], mat_to_quat_scipy(data.geom_xmat[g].reshape(3, 3)), jnp.zeros(7)])

    def reward(self, action: jax.Array, r: Readout, sim: SawyerSim):
        obj = r.obs[4:7]
        tcp_opened = r.obs[3]
        tcp_to_obj = jnp.linalg.norm(obj - r.tcp_center)
        target_to_obj = jnp.linalg.norm(obj - sim.target_pos)
        target_to_obj_init = jnp.linalg.norm(sim.obj_init_pos - sim.target_pos)
        in_place = reward_utils.tolerance(target_to_obj, bounds=(0.0, TARGET_RADIUS), margin=target_to_obj_init, sigmoid="long_tail")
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
        bonus = (tcp_to_obj < 0.01) & (tcp_opened > 0) & (tcp_opened < 0.55) & (target_to_obj_init - target_to_obj > 0.01)
        reward = jnp.where(bonus, reward + 1.0 + 5.0 * in_place, reward)
        reward = jnp.where(target_to_obj < TARGET_RADIUS, 10.0, reward)
        success = target_to_obj <= SUCCESS_RADIUS
        metrics = PushBackMetrics(tcp_to_obj, tcp_opened, target_to_obj, in_place, grasped, (tcp_to_obj <= 0.03).astype(jnp.float32))
        return reward, success, metrics
