"""faucet-open-v3: turn the faucet handle open (metaworld/envs/sawyer_faucet_open_v3.py).

DRAFT docstring, numbers filled in below.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from envs.metaworld import reward_utils
from envs.metaworld.sawyer import Placement, Readout, SawyerSim, SceneIds
from envs.metaworld.scene import GRIPPER_GEOMS, CollisionPlan
from envs.metaworld.tasks.common import MetaworldTask

XML = "sawyer_xyz/sawyer_faucet.xml"
HANDLE_GEOM = "geom43"  # the handle capsule (r 0.017, half-length 0.055, along the handle) on faucet_link2
HANDLE_SITE = "handleStartOpen"  # the observed point, near the handle's end
KNOB_JOINT = "knob_Joint_1"  # faucet_link2's hinge about z, range +-1.57 (soft: pushed, it passes 2.5)
_GRIPPER_BASE = "geom27"  # eGripperBase mesh on right_hand
_TABLE = "geom3"  # tablelink's box (top at z = 0)
_BACK_WALL = "geom5"  # RetainingWall's back box (y = 0.99)

HANDLE_LENGTH = 0.175  # metaworld's _handle_length: goal = faucet base + (0.175, 0, 0.125)
TARGET_RADIUS = 0.07  # metaworld's _target_radius (and the success threshold)
REACH_RADIUS = 0.01  # compute_reward's faucet_reach_radius
OBJ_OFFSET = (-0.04, 0.0, 0.03)  # compute_reward's obj = obs[4:7] + this
SITE_OFFSET = (0.0, 0.0, -0.01)  # _get_pos_objects: handleStartOpen + this

ITERATIONS, LS_ITERATIONS = 6, 10

PLAN = CollisionPlan(
    XML,
    touched=(HANDLE_GEOM,),
    support=tuple((f, _TABLE) for f in GRIPPER_GEOMS) + ((_GRIPPER_BASE, HANDLE_GEOM), (HANDLE_GEOM, _BACK_WALL)),
    iterations=ITERATIONS,
    ls_iterations=LS_ITERATIONS,
)


@struct.dataclass
class FaucetMetrics:
    tcp_to_obj: jax.Array  # |obj - tcp| (info near_object: <= 0.01)
    target_to_obj: jax.Array  # |obj - target| (info obj_to_target; success: <= 0.07)
    in_place: jax.Array  # info in_place_reward
    object_grasped: jax.Array  # the reach term (info grasp_reward)
    near_object: jax.Array


@dataclass(frozen=True)
class FaucetOpen(MetaworldTask):
    name: str = "faucet-open"
    metaworld_name: str = "faucet-open-v3"
    plan: CollisionPlan = PLAN
    hand_init_pos: tuple = (0.0, 0.4, 0.2)
    hand_low: tuple = (-0.5, 0.40, -0.15)  # lower than most tasks: the fingers reach the table
    hand_high: tuple = (0.5, 1.0, 0.5)

    @property
    def goal_low(self):
        return self.hand_low  # metaworld: goal_low = self.hand_low

    @property
    def goal_high(self):
        return self.hand_high

    def place(self, ids: SceneIds, qpos: jax.Array, body_pos: jax.Array, rand_vec: jax.Array) -> Placement:
        """reset_model: faucetBase to rand_vec, goal HANDLE_LENGTH to its right and 0.125 up; the knob
        stays where the hand reset left it (0: nothing touches it)."""
        obj_init_pos = rand_vec[:3]
        target = obj_init_pos + jnp.asarray([HANDLE_LENGTH, 0.0, 0.125])
        body_pos = body_pos.at[ids.body("faucetBase")].set(obj_init_pos.astype(body_pos.dtype))
        return Placement(qpos, obj_init_pos, target, body_pos)

    def objects(self, ids: SceneIds, data) -> jax.Array:
        """[14]: handleStartOpen - 0.01 in z, faucetBase's quaternion in MuJoCo's (w, x, y, z) order, zeros.

        faucetBase is the static (unrotated) fixture, not the turning handle, so the quaternion is
        always (1, 0, 0, 0), as natively.
        """
        pos = data.site_xpos[ids.site(HANDLE_SITE)] + jnp.asarray(SITE_OFFSET)
        return jnp.concatenate([pos, data.xquat[ids.body("faucetBase")], jnp.zeros(7)])

    def reward(self, action: jax.Array, r: Readout, sim: SawyerSim):
        """metaworld's v2 compute_reward; success as info["success"]."""
        del action
        obj = r.obs[4:7] + jnp.asarray(OBJ_OFFSET)
        target_to_obj = jnp.linalg.norm(obj - sim.target_pos)
        target_to_obj_init = jnp.linalg.norm(sim.obj_init_pos - sim.target_pos)
        in_place = reward_utils.tolerance(
            target_to_obj,
            bounds=(0.0, TARGET_RADIUS),
            margin=jnp.abs(target_to_obj_init - TARGET_RADIUS),
            sigmoid="long_tail",
        )
        tcp_to_obj = jnp.linalg.norm(obj - r.tcp_center)
        tcp_to_obj_init = jnp.linalg.norm(sim.obj_init_pos - sim.init_tcp)
        reach = reward_utils.tolerance(
            tcp_to_obj,
            bounds=(0.0, REACH_RADIUS),
            margin=jnp.abs(tcp_to_obj_init - REACH_RADIUS),
            sigmoid="gaussian",
        )
        success = target_to_obj <= TARGET_RADIUS
        reward = jnp.where(success, 10.0, 2.0 * (2.0 * reach + 3.0 * in_place))
        metrics = FaucetMetrics(tcp_to_obj, target_to_obj, in_place, reach, (tcp_to_obj <= REACH_RADIUS).astype(jnp.float32))
        return reward, success, metrics
