"""coffee-button-v3: press the coffee machine's button (metaworld/envs/sawyer_coffee_button_v3.py).

Scene (sawyer_xyz/sawyer_coffee.xml; the surgery names unnamed geoms `geom<index>`; facts checked in
tests/test_metaworld_coffee_button.py): body `coffee_machine` (moved to rand_vec per variation) >
`coffeemachine` > `cm_link`, the fixed machine (collision boxes 46-50 and 53, cylinders 51-52), and
`cmbutton`, the button (cylinder geom55 along y, r 0.032, h 0.03, 0.1 kg) on the slide `goal_slidey`
(qpos 16, range 0..0.03 along +y, damping 1) with the site `buttonStart` on its face. The unused mug
(body `obj`, free joint at qpos 0..6) sits under the spout.

Reset (reset_model): machine body to rand_vec = obj_init_pos; the mug to obj_init_pos + (0, -0.22, 0)
(`_set_obj_xyz`); _target_pos = obj_init_pos + (0, -0.22 + 0.03, 0.3), i.e. 0.03 behind the button's
start. Observation: the buttonStart site, the constant quaternion [1, 0, 0, 0] (`_get_quat_objects`),
then zeros. Reward: v2 compute_reward; note its reach margin is |button - init_tcp| with the *current*
button position, and the 8 * button_pressed term only counts with the tcp within 0.05 of the button.

Contacts natively (metaworld's expert, variations 0-4, 200 steps; contacts summed over steps): the left
claw / left pad press the button (40-45 / 0-4) and reach success (first success at steps 32-39); the
claws then ride on the box under the button's opening, geom49 (450-500 / 340-445), and the
gripper-base mesh eGripperBase (geom31) takes over the push (600-640), driving the button past its
joint range (the soft limit gives way under the mocap weld) until it hits the housing box geom53
(580-610), at slide 0.0625: 13-14 steps after entering the success band (slide 0.01..0.05) it leaves it
again. Besides: the mesh grazes the side frame box geom47 (110-200), and the mug rests on the table
(every step). Nothing else touches.

The plan (PLAN):
* fingers x button and lower frame box (the surgery's finger pairs; the button becomes a box
  0.032 x 0.032 x 0.03; only its mass matters on a slide joint, the same). Without geom49 the hand
  runs on into the machine (obs gap 0.26-0.29 natively, with the mesh pusher).
* the hand's visual cylinder geom32 (r 0.035, h 0.014 on right_hand; as a box) x button, standing in
  for the gripper-base mesh (see below).
* button x housing (box-box): the end stop. Without it the button runs to slide 0.068-0.071
  (natively, with the mesh pusher).
* the mug collides with nothing (MJX-NOTES: with its collisions on, MJX-warp throws it away); it
  free-falls from where reset puts it. It is not observed and nothing else acts on it.

Mesh or stand-in, measured (5 variations; GPU: one H100, 8192 envs, random actions, env-steps/s;
CPU: one jitted step at batch 1, 2 shared cores):
| after success (expert)    | native cut, 500 steps: obs gap / success-flag mismatches / final slide | MJX, 150 steps: same | H100 | CPU |
| gripper-base mesh (GRIPPER_BASE_PLAN) | 0.003-0.005 / 0 / 0.0625 | 0.037-0.041 / 2-3 / 0.0621 | 38k | 36 ms |
| hand cylinder (PLAN)      | 0.036-0.045 / 3-4 / 0.051-0.056 | 0.050-0.058 / 4-5 / 0.050 | 105k | 9.2 ms |
| neither                   | 0.041-0.051 / 448-456 / 0.041-0.043 | 0.055-0.058 / 101-106 / 0.041 (var. 0-1) | 115k | 8.8 ms |
Native: stock 0.0625, in the success band 13-14 of 500 steps. Without a pusher the button stays in the
band for good (the claws stop at slide ~0.04); the cylinder gets the button out of it again at the
cost of a box-box pair; the mesh is closest natively but MJX's mesh-box collision finds that contact
~10 steps late (on native states of steps 39-48 C MuJoCo finds 0.3-2 mm penetration, MJX no contact;
MJX also warns that it decimates the hull's large coplanar faces to 20 vertices), and it costs 2.7x on
the GPU. Up to the first success all three agree: the expert first succeeds at the native step
(32, 37, 32, 37, 39 on variations 0-4; natively with each cut, in MJX with the mesh and the cylinder),
obs gap <= 1.2e-3 until then.

With the mesh's hull capped at 64 vertices (scene.py, step 6) the mesh plan is cheaper than the full hull
but still dearer than the stand-in: CPU, 64 envs, collision 41.9 against 20.1 ms per mjx.step, the
whole step 1.16x slower (`python tools/diet_checks.py coffee-pusher 64`); the stand-in stays.

Solver: Newton 5 iterations / 6 line-search steps (scene.py step 4). Natively the cut at 5 / 10 and at 50 / 50 give the
same expert trajectories (200 steps, variations 0-4, obs gap < 1e-6); 3 / 6 drifts up to 1.4e-3.

Known gaps vs native:
* none at reset: metaworld's `_set_obj_xyz` zeroes qvel[9:15] (meant for the mug, it hits arm
  joints 3-6 and both fingers, which the hand reset leaves moving at up to 1.1 rad/s); the port does
  the same (`reset_zero_qvel`). Without that, 25 random steps drift by obs 1.1e-3, reward 1.8e-3;
  with it 1.1e-4 / 2e-4 (measured against native with and without the zeroing).
* after success, the stand-in pusher above: the button stops at slide 0.050 instead of 0.0624.
* the fingers collide only with the button and geom49; the other machine boxes (side / top frame,
  housing, body) and the mug let a hand that is not the expert's pass through.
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
HAND_CYLINDER = "geom32"  # the visual cylinder on right_hand (r 0.035, h 0.014), collided as a box

MAX_DIST = 0.03  # metaworld's self.max_dist: button travel to the goal
MUG_OFFSET = (0.0, -0.22, 0.0)  # reset_model: mug under the spout
BUTTON_OFFSET = (0.0, -0.22, 0.3)  # reset_model: pos_button = obj_init_pos + this
SUCCESS_DIST = 0.02
NEAR_BUTTON = 0.05  # near_button's bound, the 8 * button_pressed gate, info near_object

# max_contacts (scene step 8): of the 40 slots its pairs allocate, at most 16 touch after any step of the
# 10-variation parity run (`python tools/diet_checks.py contact-count coffee-button 10`); at 20, 76 MJX rows
# instead of 136, mjx.step 1.47x faster on the 2-core CPU (64 envs), every parity figure unchanged
# (`contact-cap coffee-button 64 5`).
PLAN = CollisionPlan(
    XML,
    touched=(BUTTON, LOWER_FRAME),
    support=((HAND_CYLINDER, BUTTON), (BUTTON, HOUSING)),
    iterations=5,
    max_contacts=20,
)
GRIPPER_BASE_PLAN = CollisionPlan(
    XML, touched=(BUTTON, LOWER_FRAME), support=((GRIPPER_BASE, BUTTON), (BUTTON, HOUSING)), iterations=5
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
    reset_zero_qvel: tuple = tuple(
        range(9, 15)
    )  # metaworld's _set_obj_xyz, aimed at the mug, zeroes arm and finger qvel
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
        near_button = reward_utils.tolerance(
            tcp_to_obj, bounds=(0.0, NEAR_BUTTON), margin=tcp_to_obj_init, sigmoid="long_tail"
        )
        button_pressed = reward_utils.tolerance(
            obj_to_target, bounds=(0.0, 0.005), margin=MAX_DIST, sigmoid="long_tail"
        )
        reward = 2.0 * reward_utils.hamacher_product(tcp_closed, near_button)
        near = tcp_to_obj <= NEAR_BUTTON
        reward = reward + jnp.where(near, 8.0 * button_pressed, 0.0)
        success = obj_to_target <= SUCCESS_DIST
        metrics = CoffeeButtonMetrics(
            tcp_to_obj, r.obs[3], obj_to_target, near_button, button_pressed, near.astype(jnp.float32)
        )
        return reward, success, metrics


def _free_qpos(ids: SceneIds) -> int:
    """qpos address of the mug's (unnamed) free joint."""
    m = ids.model
    body = ids.body(MUG_BODY)
    return int(m.jnt_qposadr[m.body_jntadr[body]])
