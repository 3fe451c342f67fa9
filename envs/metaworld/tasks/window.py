"""window-open-v3 / window-close-v3: slide the window pane by its handle
(metaworld/envs/sawyer_window_open_v3.py, sawyer_window_close_v3.py).

Both tasks use the same scene (sawyer_xyz/sawyer_window_horizontal.xml) and
the same reset; they differ in where the pane starts, the goal, the handle
site they observe and two reward constants, so one parametrised class
(`Window`) serves both: `WindowOpen()` and `WindowClose()`.

Scene (geom indices are the stock model's; the surgery names unnamed geoms
`geom<index>`): body `window` (moved per variation) > an unnamed body holding
the fixed frame boxes (geoms 38-42) > `windowb_a`, the pane on the slide joint
`window_slide` (range 0..0.2 along x) with the handle (capsules 52, 53: the
two arms, 54: the vertical grip, 0.008 x 0.045) and the sites
handleOpenStart / handleCloseStart, and the fixed pane `windowb_b`.

Contacts natively (metaworld's experts, variations 0-4, 200 steps): the
gripper base mesh `eGripperBase` (geom 27, body right_hand) pushes the grip
capsule 54 (and 52); the left claw grazes 53/54; the pane's far stile hits the
frame at the end of its travel (open: pane box 55 against frame box 40; close:
56 against 38). Nothing else touches. The plan keeps exactly those:

* fingers x the capsules the claws graze, 53 and 54 (the surgery's finger
  pairs; capsules stay capsules, so their extent is unchanged);
* gripper base mesh x the capsules it pushes, 52 and 54 (`support` pairs).
  Against colliding both with all three capsules: MJX slots / rows 38 / 130
  -> 28 / 100, mjx.step 1.51x (window-open, 64 envs, CPU; `python
  tools/diet_checks.py window-pairs window-open 64 0`), parity figures
  unchanged to the printed digit. With the meshes off
  the fingers alone push the handle: measured natively with that cut, the
  open expert needs ~30 more steps or fails (2 of 5 variations), close 2-5
  more, joint gaps 0.24-0.39 rad (open) / 0.05-0.13 (close). The
  mesh cannot be swapped for a primitive without changing the surgery; as a
  convex hull against a capsule it is one MJX pair per capsule. The visual
  cylinder on right_hand (geom 28, as a box) as a stand-in matches up to
  success, but it sits above the mesh and drags the pane about after success
  (obs gap 0.3 over 500 steps);
* the two end stops pane x frame (box-box). The joint limit alone does not
  hold the pane against the expert's push (natively without the stops the
  pane runs to slide 0.22-0.25 on open and -0.02 to -0.04 on close within 100 steps,
  against 0.2012 / -0.0012 with them), so they stay;
* nothing else: pane/frame contacts other than the stops never occur (the
  slide joint keeps them 1 mm apart), and the handle mounts (cylinders 50, 51)
  touch only the frame at the stops.

Natively, the stock scene and this cut (5 / 10 solver iterations) give the
same expert trajectories over 500 steps (obs gap < 1e-6) on variations 0-2 of
both tasks. In MJX the expert first succeeds at the native step (+-1) on
variations 0-4; afterwards it keeps pushing the stopped pane with the mocap
weld stretched 0.1-0.25 m, and there MJX's capsule-vs-hull contact (one
contact where MuJoCo makes two) lets the gripper base slip past the handle
after a few steps. The mesh pairs roughly halved MJX's CPU step rate with the
mesh's full hull (883 vertices / 1762 faces); the plan caps the hull at 64
vertices (scene.py, step 6), which cut the collision stage 4.3x on the CPU
(183.7 -> 42.8 ms per mjx.step at 64 envs; env-steps/s 58 -> 110) with the
expert's first successes unchanged and the max obs gap over the first 100
expert steps down from 0.09 / 0.08 (open / close) to 0.004 / 0.012
(`python -m envs.metaworld.parity --tasks window-open,window-close`).

Reset (reset_model, run twice by metaworld; what counts is the second run):
the window body goes to rand_vec; `window_handle_pos_init` is read from the
site's xpos left by the hand reset, i.e. with the window already moved (the
first run moved it) and the slide where the hand reset left it (0: nothing
acts on it), before reset_model sets the slide (open 0, close 0.2). There is
no mj_forward after that, so metaworld's reset observation (and the previous
frame of the first step's observation) shows the handle at slide 0 even for
window-close, whose pane is at 0.2. `objects()` reproduces that frame: on a
state that has not been stepped (data.time == 0, which only SawyerEnv.reset
produces) it reports the handle at slide 0.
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

TARGET_RADIUS = 0.05
HANDLE_RADIUS = 0.02
SLIDE_JOINT = "window_slide"
PANE_BODY = "windowb_a"

_HANDLE = ("geom52", "geom53", "geom54")  # handle capsules: upper arm, lower arm, vertical grip
_CLAW_TOUCHED = ("geom53", "geom54")  # what the claws graze natively: the plan collides the fingers with these only
_BASE_TOUCHED = (
    "geom52",
    "geom54",
)  # what the gripper base pushes natively: the plan collides the base with these only
_GRIPPER_BASE = "geom27"  # eGripperBase mesh on right_hand
_STOPS = (("geom40", "geom55"), ("geom38", "geom56"))  # pane stile against frame: open end, closed end

# Solver: Newton 5 iterations / 6 line-search steps (scene.py step 4). Natively the cut at 5 / 10 reproduces the stock 50 / 50
# expert trajectories to < 1e-6 (the few contacts converge in <= 5 Newton steps); 3 / 6 drifts 1.5e-3 rad
# over 100 steps, 2 / 4 1e-2, 1 / 3 goes unstable.
PLAN = CollisionPlan(
    "sawyer_xyz/sawyer_window_horizontal.xml",
    touched=_CLAW_TOUCHED,
    support=tuple((_GRIPPER_BASE, h) for h in _BASE_TOUCHED) + _STOPS,
    iterations=5,
    hull_vertices=64,
    # scene step 8: of 28 slots at most 12 touch after any step of window-open's 10-variation parity run
    # (`python tools/diet_checks.py contact-count window-open 10`); at 16, 64 MJX rows instead of 100,
    # mjx.step 1.02x (window-open) / 1.20x (window-close) on the 2-core CPU (64 envs), parity figures of
    # both unchanged (`contact-cap window-open 64 5`, `contact-cap window-close 64 5`)
    max_contacts=16,
)


@struct.dataclass
class WindowState:
    """Reset-time constants of the v2 reward."""

    handle_init: jax.Array  # [3] metaworld's window_handle_pos_init
    target_to_obj_init: jax.Array  # [] |x of (open: obj_init_pos, close: handle_init) - x of target|


@struct.dataclass
class WindowMetrics:
    tcp_to_obj: jax.Array
    target_to_obj: jax.Array
    in_place: jax.Array
    object_grasped: jax.Array  # metaworld's grasp_reward (= reach)
    near_object: jax.Array


def _quat_mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, np.float64))
    return m.reshape(3, 3)


def _site_in_window(model: mujoco.MjModel, site: str) -> tuple[np.ndarray, np.ndarray]:
    """(offset, axis) with site = window_pos + offset + axis * slide, window_pos the window body's
    position (its parent is the world): the fixed chain
    window > ... > windowb_a (slide joint) > site, from the model's static offsets."""
    site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    window = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "window")
    pane = int(model.site_bodyid[site_id])
    chain = []  # bodies from the pane up to (not including) window
    b = pane
    while b != window:
        chain.append(b)
        b = int(model.body_parentid[b])
        if b == 0:
            raise ValueError(f"site {site!r} is not below body 'window'")
    # Walk down from window: frame rotation R (world from body), position p (relative to window's pos).
    R = _quat_mat(model.body_quat[window])
    p = np.zeros(3)
    for b in reversed(chain):
        p = p + R @ model.body_pos[b]
        R = R @ _quat_mat(model.body_quat[b])
    jnt = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, SLIDE_JOINT)
    if int(model.jnt_bodyid[jnt]) != pane:
        raise ValueError(f"{SLIDE_JOINT} does not move the body of {site!r}")
    axis = R @ model.jnt_axis[jnt]  # slide joints translate the body along its own axis
    offset = p + R @ model.site_pos[site_id]
    return offset, axis


@dataclass(frozen=True)
class Window(HandSpaceGoals):
    """Either window task; WindowOpen / WindowClose fix the constants (defaults: window-open)."""

    name: str = "window-open"
    metaworld_name: str = "window-open-v3"
    site: str = "handleOpenStart"  # the observed handle site
    slide_reset: float = 0.0  # reset_model's window_slide qpos
    goal_offset: tuple = (0.2, 0.0, 0.0)  # _target_pos = obj_init_pos + goal_offset
    handle_init_offset: tuple = (0.0, 0.0, 0.0)  # window_handle_pos_init = handle site at reset + this
    in_place_from_handle: bool = False  # target_to_obj_init from handle_init (close) or obj_init_pos (open)
    reach_sigmoid: str = "long_tail"  # the reach term's sigmoid: open long_tail, close gaussian
    plan: CollisionPlan = PLAN
    hand_init_pos: tuple = (0.0, 0.4, 0.2)
    hand_low: tuple = (-0.5, 0.40, 0.05)
    hand_high: tuple = (0.5, 1.0, 0.5)

    def _handle(self, ids: SceneIds, window_pos: jax.Array, slide: jax.Array) -> jax.Array:
        offset, axis = _site_in_window(ids.model, self.site)
        return window_pos + jnp.asarray(offset, jnp.float32) + jnp.asarray(axis, jnp.float32) * slide

    def place(self, ids: SceneIds, qpos: jax.Array, body_pos: jax.Array, rand_vec: jax.Array) -> Placement:
        """metaworld's reset_model: window body to rand_vec, handle_init read before the slide is set."""
        adr = ids.joint_qpos(SLIDE_JOINT)
        obj_init_pos = rand_vec[:3]
        target = obj_init_pos + jnp.asarray(self.goal_offset, jnp.float32)
        body_pos = body_pos.at[ids.body("window")].set(obj_init_pos)
        handle_init = self._handle(ids, obj_init_pos, qpos[adr]) + jnp.asarray(self.handle_init_offset, jnp.float32)
        ref = handle_init[0] if self.in_place_from_handle else obj_init_pos[0]
        state = WindowState(handle_init, jnp.abs(ref - target[0]))
        return Placement(qpos.at[adr].set(self.slide_reset), obj_init_pos, target, body_pos, state)

    def objects(self, ids: SceneIds, data) -> jax.Array:
        """[14]: the handle site (zero quaternion, as metaworld), then zeros.

        On an unstepped state (the reset frame) the handle is reported at slide 0, as metaworld's
        reset observation reads it before reset_model's slide takes effect (see the module doc).
        """
        _, axis = _site_in_window(ids.model, self.site)
        pos = data.site_xpos[ids.site(self.site)]
        stale = pos - jnp.asarray(axis, jnp.float32) * data.qpos[ids.joint_qpos(SLIDE_JOINT)]
        pos = jnp.where(data.time == 0, stale, pos)
        return jnp.concatenate([pos, jnp.zeros(11)])

    def reward(self, action: jax.Array, r: Readout, sim: SawyerSim):
        """metaworld's v2 compute_reward; success as info["success"]."""
        del action
        st: WindowState = sim.task_state
        obj = r.obs[4:7]
        target_to_obj = jnp.abs(obj[0] - sim.target_pos[0])
        in_place = reward_utils.radius_tolerance(target_to_obj, st.target_to_obj_init, TARGET_RADIUS, "long_tail")
        tcp_to_obj = jnp.linalg.norm(obj - r.tcp_center)
        tcp_to_obj_init = jnp.linalg.norm(st.handle_init - sim.init_tcp)
        reach = reward_utils.radius_tolerance(tcp_to_obj, tcp_to_obj_init, HANDLE_RADIUS, self.reach_sigmoid)
        reward = 10.0 * reward_utils.hamacher_product(reach, in_place)
        success = target_to_obj <= TARGET_RADIUS
        metrics = WindowMetrics(tcp_to_obj, target_to_obj, in_place, reach, (tcp_to_obj <= 0.05).astype(jnp.float32))
        return reward, success, metrics


@dataclass(frozen=True)
class WindowOpen(Window):
    """window-open-v3: the pane starts closed (slide 0); goal 0.2 to the right of the window body."""


@dataclass(frozen=True)
class WindowClose(Window):
    """window-close-v3: the pane starts open (slide 0.2); goal at the window body's position."""

    name: str = "window-close"
    metaworld_name: str = "window-close-v3"
    site: str = "handleCloseStart"
    slide_reset: float = 0.2
    goal_offset: tuple = (0.0, 0.0, 0.0)
    handle_init_offset: tuple = (0.2, 0.0, 0.0)
    in_place_from_handle: bool = True
    reach_sigmoid: str = "gaussian"
