"""push-v3: push the puck to the goal on the table (metaworld/envs/sawyer_push_v3.py)."""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from envs.metaworld import reward_utils
from envs.metaworld.sawyer import Placement, Readout, SawyerSim, SceneIds, mat_to_quat_scipy
from envs.metaworld.scene import CollisionPlan
from envs.metaworld.tasks.common import MetaworldTask

TARGET_RADIUS = 0.05


@struct.dataclass
class PushMetrics:
    tcp_to_obj: jax.Array
    target_to_obj: jax.Array
    in_place: jax.Array
    object_grasped: jax.Array
    near_object: jax.Array


def objgeom_pose(ids: SceneIds, data) -> jax.Array:
    """[14]: objGeom's position and quaternion in scipy's (x, y, z, w) convention, then zeros (push-wall's and
    push-back's readout; push-v3 reads the body's position)."""
    g = ids.geom("objGeom")
    return jnp.concatenate([data.geom_xpos[g], mat_to_quat_scipy(data.geom_xmat[g].reshape(3, 3)), jnp.zeros(7)])


@dataclass(frozen=True)
class Push(MetaworldTask):
    name: str = "push"
    metaworld_name: str = "push-v3"
    # scene step 8: of the 20 slots the 5 box-box pairs allocate, at most 12 touch after any step of the
    # 10-variation parity run (`python tools/diet_checks.py contact-count push 10`); at 16, 63 MJX rows instead
    # of 75, mjx.step 1.06x / 1.55x faster in two rounds on the 2-core CPU (64 envs; solver stage 0.82x / 0.93x),
    # expert first successes unchanged (`MAX_CONTACT_CHOICES=0,16 python tools/diet_checks.py contact-cap push 64 5`)
    plan: CollisionPlan = CollisionPlan(
        "sawyer_xyz/sawyer_push_v3.xml", touched=("objGeom",), support=(("objGeom", "body:tablelink"),), max_contacts=16
    )
    hand_init_pos: tuple = (0.0, 0.6, 0.2)
    hand_low: tuple = (-0.5, 0.40, 0.05)
    hand_high: tuple = (0.5, 1.0, 0.5)
    goal_low: tuple = (-0.1, 0.8, 0.01)
    goal_high: tuple = (0.1, 0.9, 0.02)

    def place(self, ids: SceneIds, qpos: jax.Array, body_pos: jax.Array, rand_vec: jax.Array) -> Placement:
        """metaworld's reset_model: puck at rand_vec[:2], goal at rand_vec[3:5], both at the puck's resting height."""
        adr = ids.joint_qpos("objjoint")
        z = qpos[adr + 2]
        obj_init_pos = jnp.stack([rand_vec[0], rand_vec[1], z])
        target = jnp.stack([rand_vec[3], rand_vec[4], z])
        return Placement(qpos.at[adr : adr + 3].set(obj_init_pos), obj_init_pos, target, body_pos)

    def objects(self, ids: SceneIds, data) -> jax.Array:
        """[14]: the puck body's position, objGeom's quaternion as scipy gives it ((x, y, z, w), w's sign kept), zeros."""
        q = mat_to_quat_scipy(data.geom_xmat[ids.geom("objGeom")].reshape(3, 3))
        pos = data.xpos[ids.body("obj")]
        return jnp.concatenate([pos, q, jnp.zeros(7)])

    def _goal_tolerance(self, obj: jax.Array, sim: SawyerSim) -> tuple[jax.Array, jax.Array, jax.Array]:
        """The object's distance to the goal, that distance at reset, and push-v3's long-tail tolerance of the goal
        (push-wall and push-back share it)."""
        target_to_obj = jnp.linalg.norm(obj - sim.target_pos)
        target_to_obj_init = jnp.linalg.norm(sim.obj_init_pos - sim.target_pos)
        in_place = reward_utils.tolerance(
            target_to_obj, bounds=(0.0, TARGET_RADIUS), margin=target_to_obj_init, sigmoid="long_tail"
        )
        return target_to_obj, target_to_obj_init, in_place

    def _caging(self, action: jax.Array, obj: jax.Array, r: Readout, sim: SawyerSim) -> jax.Array:
        """push-v3's gripper caging term (push-wall's too)."""
        return reward_utils.gripper_caging_reward(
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

    def reward(self, action: jax.Array, r: Readout, sim: SawyerSim):
        obj = r.obs[4:7]
        tcp_opened = r.obs[3]
        tcp_to_obj = jnp.linalg.norm(obj - r.tcp_center)
        target_to_obj, _, in_place = self._goal_tolerance(obj, sim)
        grasped = self._caging(action, obj, r, sim)
        reward = 2.0 * grasped
        reward = jnp.where((tcp_to_obj < 0.02) & (tcp_opened > 0), 1.0 + 2.0 * reward + 5.0 * in_place, reward)
        reward = jnp.where(target_to_obj < TARGET_RADIUS, 10.0, reward)
        success = target_to_obj <= TARGET_RADIUS
        metrics = PushMetrics(tcp_to_obj, target_to_obj, in_place, grasped, (tcp_to_obj <= 0.03).astype(jnp.float32))
        return reward, success, metrics
