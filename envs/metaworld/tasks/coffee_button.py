"""coffee-button-v3: press the coffee machine's button (metaworld/envs/sawyer_coffee_button_v3.py).

DOCSTRING-TBD
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from envs.metaworld import reward_utils
from envs.metaworld.sawyer import Placement, Readout, SawyerSim, SceneIds
from envs.metaworld.scene import CollisionPlan
from envs.metaworld.tasks.common import MetaworldTask

XML = "sawyer_xyz/sawyer_coffee.xml"
MACHINE_BODY = "coffee_machine"
BUTTON_SITE = "buttonStart"
BUTTON_JOINT = "goal_slidey"
MUG_BODY = "obj"  # the unused mug, on a free joint

BUTTON = "geom55"  # the button (cylinder along y on cmbutton)
LOWER_FRAME = "geom49"  # the box under the button's opening (cm_link)
HOUSING = "geom53"  # the housing box behind the button (cm_link)
GRIPPER_BASE = "geom31"  # the eGripperBase mesh on right_hand

MAX_DIST = 0.03  # metaworld's self.max_dist: button travel to the goal
MUG_OFFSET = (0.0, -0.22, 0.0)  # reset_model: mug under the spout
BUTTON_OFFSET = (0.0, -0.22, 0.3)  # reset_model: pos_button = obj_init_pos + this
SUCCESS_DIST = 0.02
NEAR_BUTTON = 0.05  # near_button's bound, the 8 * button_pressed gate, info near_object

PLAN = CollisionPlan(
    XML,
    touched=(BUTTON, LOWER_FRAME),
    support=((GRIPPER_BASE, BUTTON), (BUTTON, HOUSING)),
    iterations=5,
    ls_iterations=10,
)


@struct.dataclass
class CoffeeButtonMetrics:
    tcp_to_obj: jax.Array  # |button - tcp|
    tcp_open: jax.Array  # obs[3] (info grasp_success: > 0)
    obj_to_target: jax.Array  # |target_y - button_y| (success: <= 0.02)
    near_button: jax.Array  # the reach term (info grasp_reward)
    button_pressed: jax.Array  # the press term (info in_place_reward)
    near_object: jax.Array  # tcp_to_obj <= 0.05


@dataclass(frozen=True)
class CoffeeButton(MetaworldTask):
    name: str = "coffee-button"
    metaworld_name: str = "coffee-button-v3"
    plan: CollisionPlan = PLAN
    hand_init_pos: tuple = (0.0, 0.4, 0.2)
    hand_low: tuple = (-0.5, 0.40, 0.05)
    hand_high: tuple = (0.5, 1.0, 0.5)
    # metaworld: obj_low / obj_high + (-+0.001, -0.22 + max_dist, 0.299 / 0.301)
    goal_low: tuple = (-0.101, 0.61, 0.298)
    goal_high: tuple = (0.101, 0.71, 0.302)

    def place(self, ids: SceneIds, qpos: jax.Array, body_pos: jax.Array, rand_vec: jax.Array) -> Placement:
        """reset_model: machine body to rand_vec, mug under the spout, goal 0.03 behind the button's start.

        obj_init_pos = rand_vec (the machine's position, not the button's).
        """
        obj_init_pos = rand_vec[:3]
        body_pos = body_pos.at[ids.body(MACHINE_BODY)].set(obj_init_pos.astype(body_pos.dtype))
        mug = _free_qpos(ids)
        qpos = qpos.at[mug : mug + 3].set(obj_init_pos + jnp.asarray(MUG_OFFSET))
        target = obj_init_pos + jnp.asarray(BUTTON_OFFSET) + jnp.asarray([0.0, MAX_DIST, 0.0])
        return Placement(qpos, obj_init_pos, target, body_pos)

    def objects(self, ids: SceneIds, data) -> jax.Array:
        """[14]: the buttonStart site, the constant quaternion [1, 0, 0, 0] (_get_quat_objects), then zeros."""
        return jnp.concatenate([data.site_xpos[ids.site(BUTTON_SITE)], jnp.asarray([1.0, 0.0, 0.0, 0.0]), jnp.zeros(7)])

    def reward(self, action: jax.Array, r: Readout, sim: SawyerSim):
        """metaworld's v2 compute_reward; success as info["success"]."""
        del action
        obj = r.obs[4:7]
        tcp_to_obj = jnp.linalg.norm(obj - r.tcp_center)
        tcp_to_obj_init = jnp.linalg.norm(obj - sim.init_tcp)  # metaworld: the current button, not its start
        obj_to_target = jnp.abs(sim.target_pos[1] - obj[1])
        tcp_closed = jnp.maximum(r.obs[3], 0.0)
        near_button = reward_utils.tolerance(tcp_to_obj, bounds=(0.0, NEAR_BUTTON), margin=tcp_to_obj_init, sigmoid="long_tail")
        button_pressed = reward_utils.tolerance(obj_to_target, bounds=(0.0, 0.005), margin=MAX_DIST, sigmoid="long_tail")
        reward = 2.0 * reward_utils.hamacher_product(tcp_closed, near_button)
        near = tcp_to_obj <= NEAR_BUTTON
        reward = reward + jnp.where(near, 8.0 * button_pressed, 0.0)
        success = obj_to_target <= SUCCESS_DIST
        metrics = CoffeeButtonMetrics(tcp_to_obj, r.obs[3], obj_to_target, near_button, button_pressed, near.astype(jnp.float32))
        return reward, success, metrics


def _free_qpos(ids: SceneIds) -> int:
    """qpos address of the mug's (unnamed) free joint."""
    m = ids.model
    body = ids.body(MUG_BODY)
    return int(m.jnt_qposadr[m.body_jntadr[body]])
