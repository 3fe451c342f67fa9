"""push-wall-v3: push the puck to the goal behind a wall (metaworld/envs/sawyer_push_wall_v3.py).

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
    ls_iterations=10,
)


def mat_to_quat_scipy(mat: jax.Array) -> jax.Array:
    """Rotation matrix [3, 3] -> scipy's `Rotation.from_matrix(mat).as_quat()`: (x, y, z, w), branch-free.

    scipy picks the largest of (m00, m11, m22, trace), builds the quaternion
    from that branch and only normalises it: the branch's own component is
    positive and w keeps its sign (a puck spun about z by -135 deg reads
    (0, 0, 0.92, -0.38)). `sawyer.mat_to_quat_wxyz` uses the same branches
    but flips to w >= 0, so it differs from scipy in sign past 90 deg.
    """
    m = mat
    t = jnp.trace(m)
    cands = jnp.stack(
        [
            jnp.array([1 - t + 2 * m[0, 0], m[1, 0] + m[0, 1], m[2, 0] + m[0, 2], m[2, 1] - m[1, 2]]),
            jnp.array([m[0, 1] + m[1, 0], 1 - t + 2 * m[1, 1], m[2, 1] + m[1, 2], m[0, 2] - m[2, 0]]),
            jnp.array([m[0, 2] + m[2, 0], m[1, 2] + m[2, 1], 1 - t + 2 * m[2, 2], m[1, 0] - m[0, 1]]),
            jnp.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1], 1 + t]),
        ]
    )
    q = cands[jnp.argmax(jnp.stack([m[0, 0], m[1, 1], m[2, 2], t]))]
    return q / jnp.linalg.norm(q)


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
        """[14]: objGeom's position and quaternion in scipy's (x, y, z, w) convention, then zeros."""
        g = ids.geom("objGeom")
        return jnp.concatenate([data.geom_xpos[g], mat_to_quat_scipy(data.geom_xmat[g].reshape(3, 3)), jnp.zeros(7)])

    def reward(self, action: jax.Array, r: Readout, sim: SawyerSim):
        obj = r.obs[4:7]
        tcp_opened = r.obs[3]
        midpoint = jnp.stack([jnp.asarray(MIDPOINT_XY[0], obj.dtype), jnp.asarray(MIDPOINT_XY[1], obj.dtype), obj[2]])
        scaling = jnp.asarray(IN_PLACE_SCALING)
        tcp_to_obj = jnp.linalg.norm(obj - r.tcp_center)
        obj_to_midpoint = jnp.linalg.norm((obj - midpoint) * scaling)
        obj_to_midpoint_init = jnp.linalg.norm((sim.obj_init_pos - midpoint) * scaling)  # midpoint z: the current obj z
        target_to_obj = jnp.linalg.norm(obj - sim.target_pos)
        target_to_obj_init = jnp.linalg.norm(sim.obj_init_pos - sim.target_pos)
        part1 = reward_utils.tolerance(obj_to_midpoint, bounds=(0.0, TARGET_RADIUS), margin=obj_to_midpoint_init, sigmoid="long_tail")
        part2 = reward_utils.tolerance(target_to_obj, bounds=(0.0, TARGET_RADIUS), margin=target_to_obj_init, sigmoid="long_tail")
        grasped = reward_utils.gripper_caging_reward(
            action,
            obj,
            obj_radius=0.015,
            pad_success_thresh=0.05,
            object_reach_radius=0.01,
            xz_thresh=0.005,
            high_density=True,
            tcp_center=r.tcp_center,
            left_pad=r.left_pad,
            right_pad=r.right_pad,
            init_tcp=sim.init_tcp,
            obj_init_pos=sim.obj_init_pos,
        )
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
