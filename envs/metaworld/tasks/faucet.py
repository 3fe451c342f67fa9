"""faucet-open-v3: turn the faucet handle open (metaworld/envs/sawyer_faucet_open_v3.py).

Scene (sawyer_xyz/sawyer_faucet.xml + objects/assets/faucet.xml; geom indices
are the stock model's, the surgery names unnamed geoms `geom<index>`): body
`faucetBase` (moved per variation, unrotated) > `faucet_link`, static, with
the base and post cylinders (geoms 37, 38) > `faucet_link2` on the hinge
`knob_Joint_1` (about z, range +-1.57, damping 2; qpos 9) with the neck
cylinder 42, the handle capsule 43 (r 0.017, half-length 0.055, pointing -y at
qpos 0), the head cylinder 44 and the site handleStartOpen near the handle's
end. Turning the handle by +pi/2 brings it to the goal (faucetBase + (0.175,
0, 0.125)). The hinge limit is soft: pushed on, the handle passes it (natively
the expert, which keeps chasing the handle after success, turns it to 2.5 rad
and back).

Contacts natively (mujoco 4.0.1; metaworld's expert, variations 0-4, 300
steps): the left claw and pad hook the handle capsule 43 from step ~40 and
turn it (success at 57-62); after success the right claw / pad push it too
(from ~step 99), the expert's hand follows the handle down until the right
fingers touch the table (box geom 3, from ~step 132) and the gripper base
mesh `eGripperBase` (geom 27) lands on the handle (from ~step 145); past
step 300 (variations 3, 4) the over-turned handle hits the table's back
RetainingWall (box geom 5, y 0.99). Random actions (10 episodes x 500 steps)
touch only the table, with all four fingers: this task's hand_low z is -0.15,
so the fingers reach it. A noisy expert (+ N(0, 0.5) actions, some pushed
down) adds the same handle contacts, and rarely (about 1 % of its contacts) a
finger against the head or neck cylinder (44, 42). Nothing else touches;
the faucet's geoms never collide with the table or each other (static /
parent-child bodies). The plan keeps:

* fingers x handle capsule (the surgery's finger pairs; capsule-box);
* fingers x table box (4 box-box pairs). Without them the fingers sink into
  the table under random actions, and the expert runs diverge natively from
  step ~130 (obs gap 0.29-0.38 by step 500);
* gripper base mesh x handle capsule (one convex-hull pair). Natively, without
  it the expert runs diverge from steps 130-149 (gap 0.24-0.37 by step 500),
  noisy-expert runs from steps 126-172. Measured on CPU (2 shared cores,
  batch 5) it costs ~13 % of an MJX step (23.2 vs 20.5 ms);
* handle x back wall (capsule-box). Without it the over-turned handle goes
  through the wall (variation 4 diverges at step 341);
* nothing else. The cylinders 37, 38, 42, 44 would become boxes, whose corners
  stick out r(sqrt2 - 1) beyond the cylinder: with 42 and 44 collided that way
  the fingers hit them during the expert's turn (obs gap 0.004-0.018 within
  100 steps natively, against 0 without).

Solver: Newton 6 iterations / 6 line-search steps (scene.py step 4; the figures below were made at 6 / 10). Natively the stock scene's
Newton never takes more than 6 iterations here (expert, noisy and random runs,
v0-4, 37,500 substeps: 1: 68 %, 2: 24 %, 3: 6 %, 4: 1.3 %, 5: 0.25 %,
6: 0.04 %); with 6 / 10 the cut reproduces the stock scene (50 / 50) to
< 1e-13 in every observation over those fifteen 500-step runs, while 5 / 10
drifts on one (variation 1, from step 299, 0.31) and 3 / 6 from step ~40.
In MJX, 10 / 20 gives the same expert runs as 6 / 10 (to 1e-6 up to step 150).

Known MJX gap (jax impl): its capsule-box (capsule_convex) and box-box
colliders make contacts only at penetration and ignore the geoms' margin;
C MuJoCo makes them within it, and the finger boxes have margin 0.001. During
the turn the left pad rides the handle inside that millimetre (natively it
pushes from +1e-5 to +5e-4 away; in MJX it does not push), so in MJX the handle
lags: knob angle at step 60 1.07-1.47 rad against 1.45-1.58 natively, first
success (native/MJX, variations 0-4) 57/61, 59/65, 62/62, 57/59, 58/62, max
obs gap over the first 100 expert steps 0.036-0.064. The plan therefore sets
`fold_finger_margin` (scene.py, step 5: the fingers touch the handle through
massless copies with the margin folded into their size): first success
57/57, 59/59, 62/62, 57/57, 58/58 and a 100-step gap of 0.012
(`python -m envs.metaworld.parity --tasks faucet-open --expert-steps 150`). After
success the expert pushes the handle past its limit and back, and runs
diverge (0.15-0.28 by step 150 in MJX; natively even the stock scene at 5
instead of 50 iterations departs by 0.31 on variation 1), as MJX-NOTES
reports for the warp backend too.

Reset (reset_model, run twice by metaworld): faucetBase goes to rand_vec
(obj_init_pos = rand_vec, not the handle), the goal is fixed from it, the knob
is not touched (0 after the hand reset). The observation's object part is
handleStartOpen - 0.01 in z and faucetBase's xquat in MuJoCo's (w, x, y, z)
order: the static base's, so always (1, 0, 0, 0), not the turning handle's.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from envs.metaworld import reward_utils
from envs.metaworld.sawyer import Placement, Readout, SawyerSim, SceneIds
from envs.metaworld.scene import GRIPPER_GEOMS, CollisionPlan
from envs.metaworld.tasks.common import HandSpaceGoals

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

ITERATIONS, LS_ITERATIONS = 6, 6  # see the module doc

PLAN = CollisionPlan(
    XML,
    touched=(HANDLE_GEOM,),
    support=tuple((f, _TABLE) for f in GRIPPER_GEOMS) + ((_GRIPPER_BASE, HANDLE_GEOM), (HANDLE_GEOM, _BACK_WALL)),
    iterations=ITERATIONS,
    ls_iterations=LS_ITERATIONS,
    fold_finger_margin=True,  # MJX drops the in-margin pad contact that turns the handle natively (scene.py, step 5)
    hull_vertices=64,  # the gripper-base mesh's hull (scene.py, step 6): collision 35 -> 15 ms per CPU mjx.step, parity unchanged
    # scene step 8: of 28 slots at most 16 touch after any step of the 10-variation parity run (all four fingers
    # on the table: `python tools/diet_checks.py contact-count faucet-open 10`); at 20, 76 MJX rows instead
    # of 100, mjx.step 1.16x faster on the 2-core CPU (64 envs), first successes unchanged (`contact-cap`)
    max_contacts=20,
)


@struct.dataclass
class FaucetMetrics:
    tcp_to_obj: jax.Array  # |obj - tcp| (info near_object: <= 0.01)
    target_to_obj: jax.Array  # |obj - target| (info obj_to_target; success: <= 0.07)
    in_place: jax.Array  # info in_place_reward
    object_grasped: jax.Array  # the reach term (info grasp_reward)
    near_object: jax.Array


@dataclass(frozen=True)
class FaucetOpen(HandSpaceGoals):
    name: str = "faucet-open"
    metaworld_name: str = "faucet-open-v3"
    plan: CollisionPlan = PLAN
    hand_init_pos: tuple = (0.0, 0.4, 0.2)
    hand_low: tuple = (-0.5, 0.40, -0.15)  # lower than most tasks: the fingers reach the table
    hand_high: tuple = (0.5, 1.0, 0.5)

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
        in_place = reward_utils.radius_tolerance(target_to_obj, target_to_obj_init, TARGET_RADIUS, "long_tail")
        tcp_to_obj = jnp.linalg.norm(obj - r.tcp_center)
        tcp_to_obj_init = jnp.linalg.norm(sim.obj_init_pos - sim.init_tcp)
        reach = reward_utils.radius_tolerance(tcp_to_obj, tcp_to_obj_init, REACH_RADIUS, "gaussian")
        success = target_to_obj <= TARGET_RADIUS
        reward = jnp.where(success, 10.0, 2.0 * (2.0 * reach + 3.0 * in_place))
        metrics = FaucetMetrics(
            tcp_to_obj, target_to_obj, in_place, reach, (tcp_to_obj <= REACH_RADIUS).astype(jnp.float32)
        )
        return reward, success, metrics
