"""What every Sawyer task shares: mocap action, frame skip, the 39-d observation, hand reset.

A task (envs/metaworld/tasks/) supplies its collision plan, bounds, reset from
a variation vector (metaworld's `rand_vec`), object pose readout and reward;
`SawyerEnv` turns it into a pure-JAX env of the `envs.base` protocol whose
`task_id` picks a row of the task's variation table.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any, ClassVar, Protocol

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from envs.base import EnvState, TaskSet
from envs.metaworld.cholesky import factor_and_solves
from envs.metaworld.scene import CollisionPlan, make_mjx_ready

FRAME_SKIP = 5
ACTION_SCALE = 0.01  # mocap displacement per unit action, metaworld's 1/100
MOCAP_QUAT = np.array([1.0, 0.0, 1.0, 0.0])
HAND_RESET_STEPS = 50
MAX_PATH_LENGTH = 500
HAND_SPACE = (np.array([-0.525, 0.348, -0.0525]), np.array([0.525, 1.025, 0.7]))


@struct.dataclass
class Placement:
    """What a task's reset decides from one variation vector."""

    qpos: jax.Array  # [nq] joint positions (objects placed)
    obj_init_pos: jax.Array  # [3] metaworld's obj_init_pos
    target_pos: jax.Array  # [3] metaworld's _target_pos (the obs goal)
    body_pos: jax.Array  # [nbody, 3] model.body_pos with the task's fixtures moved (drawer, window, ...)
    task_state: Any = ()  # task-specific constants fixed at reset (a typed pytree of the task's own)


@struct.dataclass
class SawyerSim:
    """Simulator state of one Sawyer env instance."""

    data: Any  # mjx.Data
    body_pos: jax.Array  # [nbody, 3] this instance's model.body_pos (fixtures moved per variation)
    task_state: Any  # the Placement's task_state
    prev_obs: jax.Array  # [18] previous frame's hand / gripper / object part of the obs
    obj_init_pos: jax.Array  # [3]
    target_pos: jax.Array  # [3]
    init_tcp: jax.Array  # [3] tcp centre after the hand reset
    init_left_pad: jax.Array  # [3]
    init_right_pad: jax.Array  # [3]


@struct.dataclass
class Readout:
    """Positions a reward needs, read from mjx.Data after a step."""

    hand: jax.Array  # [3]
    tcp_center: jax.Array  # [3] mean of the two end-effector sites
    left_pad: jax.Array  # [3]
    right_pad: jax.Array  # [3]
    frame: jax.Array  # [18] this frame, unclipped (becomes the next step's previous frame)
    obs: jax.Array  # [39] the clipped observation


class SawyerTask(Protocol):
    name: str
    plan: CollisionPlan
    hand_init_pos: np.ndarray
    hand_low: tuple
    hand_high: tuple
    goal_low: tuple
    goal_high: tuple
    reset_zero_qvel: tuple  # qvel entries the task's reset zeroes after the hand reset

    def variations(self, n: int, seed: int) -> np.ndarray: ...  # [n, k] rand_vecs
    def place(self, ids: "SceneIds", qpos: jax.Array, body_pos: jax.Array, rand_vec: jax.Array) -> Placement: ...
    def objects(self, ids: "SceneIds", data) -> jax.Array: ...  # [14] padded object poses
    def reward(self, action, r: Readout, sim: SawyerSim) -> tuple[jax.Array, jax.Array, Any]: ...


@dataclass(frozen=True)
class SceneIds:
    """Names resolved to indices once per scene."""

    model: mujoco.MjModel

    def body(self, name: str) -> int:
        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)

    def site(self, name: str) -> int:
        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, name)

    def geom(self, name: str) -> int:
        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, name)

    def joint_qpos(self, name: str) -> int:
        return int(self.model.jnt_qposadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)])


def weld_mocap(model: mujoco.MjModel) -> None:
    """metaworld's reset_mocap_welds: the mocap weld's relative pose, as every native env sets it."""
    from envs.metaworld.compat import _WELD_DATA

    for i in range(model.neq):
        if model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
            model.eq_data[i, : _WELD_DATA.size] = _WELD_DATA


def hand_reset_state(model: mujoco.MjModel, hand_init_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """qpos, qvel after metaworld's reset: 50 steps x 5 substeps holding the mocap at hand_init_pos.

    SawyerXYZEnv.reset runs reset_model, then MujocoEnv.reset runs mj_resetData
    and reset_model again, so the state that counts is one hand reset from the
    model's initial state.

    The arm never touches the task objects during the reset, so this is the
    same for every variation and computed once per task on the host.
    """
    data = mujoco.MjData(model)
    mocap = model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "mocap")]
    mujoco.mj_resetData(model, data)
    for _ in range(HAND_RESET_STEPS):
        data.mocap_pos[mocap] = hand_init_pos
        data.mocap_quat[mocap] = MOCAP_QUAT
        data.ctrl[:] = [-1.0, 1.0]
        mujoco.mj_step(model, data, nstep=FRAME_SKIP)
    return data.qpos.copy(), data.qvel.copy()


def reset_qpos_qvel(model: mujoco.MjModel, task) -> tuple[np.ndarray, np.ndarray]:
    """A task's state after metaworld's reset of the hand, with the qvel entries its reset_model zeroes zeroed."""
    qpos, qvel = hand_reset_state(model, np.asarray(task.hand_init_pos))
    qvel[list(task.reset_zero_qvel)] = 0.0
    return qpos, qvel


def post_step_positions(model, data):
    """Positions at the post-step state, as metaworld's trailing `mj_forward` leaves them.

    The readout and every task's reward read only kinematic fields (xpos, xquat, site_xpos,
    geom_xpos / geom_xmat) plus qpos and time, and the next `mjx.step` recomputes everything else
    from qpos / qvel before using it; neither `forward` writes `qacc_warmstart` (only the
    integrator does). So kinematics alone gives the same observations, rewards and future as a full
    `mjx.forward`, without a sixth collision + constraint solve per env step
    (tests/test_profile.py checks the equivalence)."""
    from mujoco import mjx

    return mjx.kinematics(model, data)


def mat_to_quat_wxyz(mat: jax.Array) -> jax.Array:
    """Rotation matrix [3, 3] -> unit quaternion (w, x, y, z) with w >= 0, branch-free."""
    m = mat
    t = jnp.trace(m)
    cands = jnp.stack(
        [
            jnp.array([1 + t, m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]),
            jnp.array([m[2, 1] - m[1, 2], 1 + m[0, 0] - m[1, 1] - m[2, 2], m[0, 1] + m[1, 0], m[0, 2] + m[2, 0]]),
            jnp.array([m[0, 2] - m[2, 0], m[0, 1] + m[1, 0], 1 - m[0, 0] + m[1, 1] - m[2, 2], m[1, 2] + m[2, 1]]),
            jnp.array([m[1, 0] - m[0, 1], m[0, 2] + m[2, 0], m[1, 2] + m[2, 1], 1 - m[0, 0] - m[1, 1] + m[2, 2]]),
        ]
    )
    diag = jnp.array([t, m[0, 0], m[1, 1], m[2, 2]])
    q = cands[jnp.argmax(diag)]
    q = q / jnp.linalg.norm(q)
    return q * jnp.where(q[0] < 0, -1.0, 1.0)


def mat_to_quat_scipy(mat: jax.Array) -> jax.Array:
    """Rotation matrix [3, 3] -> scipy's `Rotation.from_matrix(mat).as_quat()`: (x, y, z, w), branch-free.

    scipy picks the largest of (m00, m11, m22, trace), builds the quaternion
    from that branch and only normalises it: the branch's own component is
    positive and w keeps its sign (a puck spun about z by -135 deg reads
    (0, 0, 0.92, -0.38)). `mat_to_quat_wxyz` uses the same branches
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


@dataclass(frozen=True)
class SawyerEnv:
    """One Meta-World task in MJX. task_id indexes the variation table (`n_variations` rows)."""

    task: Any  # a SawyerTask
    n_variations: int = 1
    variation_seed: int = 0
    max_episode_steps: int = MAX_PATH_LENGTH
    obs_size: int = 39
    action_size: int = 4
    action_bound: ClassVar[float] = 1.0  # metaworld clips actions to its [-1, 1] action space
    cholesky: str = "auto"  # MJX's dense Cholesky: auto, lapack or unrolled (envs.metaworld.cholesky)

    # ---- host-side constants, built once
    @cached_property
    def model(self) -> mujoco.MjModel:
        model = make_mjx_ready(self.task.plan)
        weld_mocap(model)
        return model

    @cached_property
    def ids(self) -> SceneIds:
        return SceneIds(self.model)

    @cached_property
    def mjx_model(self):
        from mujoco import mjx

        with jax.ensure_compile_time_eval():  # a constant, even when first touched inside a trace
            return mjx.put_model(self.model, impl="jax")

    @cached_property
    def variation_table(self) -> jax.Array:
        with jax.ensure_compile_time_eval():
            return jnp.asarray(self.task.variations(self.n_variations, self.variation_seed), jnp.float32)

    @cached_property
    def _reset_qpos_qvel(self):
        return reset_qpos_qvel(self.model, self.task)

    @property
    def tasks(self) -> TaskSet:
        return TaskSet(tuple(f"{self.task.name}/{i}" for i in range(self.n_variations)))

    @cached_property
    def _obs_bounds(self):
        lo = np.concatenate(
            [
                HAND_SPACE[0],
                [-1.0],
                np.full(14, -np.inf),
                HAND_SPACE[0],
                [-1.0],
                np.full(14, -np.inf),
                self.task.goal_low,
            ]
        )
        hi = np.concatenate(
            [HAND_SPACE[1], [1.0], np.full(14, np.inf), HAND_SPACE[1], [1.0], np.full(14, np.inf), self.task.goal_high]
        )
        with jax.ensure_compile_time_eval():
            return jnp.asarray(lo, jnp.float32), jnp.asarray(hi, jnp.float32)

    # ---- readout
    def _frame(self, task_id, data) -> jax.Array:
        """[18]: hand, gripper opening, padded object poses."""
        ids = self.ids
        hand = data.xpos[ids.body("hand")]
        gap = jnp.linalg.norm(data.xpos[ids.body("rightclaw")] - data.xpos[ids.body("leftclaw")])
        return jnp.concatenate([hand, jnp.clip(gap / 0.1, 0.0, 1.0)[None], self._objects(task_id, data)])

    def _readout(self, task_id, data, prev_obs, target_pos) -> Readout:
        ids = self.ids
        frame = self._frame(task_id, data)
        lo, hi = self._bounds(task_id)
        obs = jnp.clip(jnp.concatenate([frame, prev_obs, target_pos]), lo, hi)
        tcp = (data.site_xpos[ids.site("rightEndEffector")] + data.site_xpos[ids.site("leftEndEffector")]) / 2
        return Readout(frame[:3], tcp, data.xpos[ids.body("leftpad")], data.xpos[ids.body("rightpad")], frame, obs)

    # ---- the task-specific parts, by task id: one task here; SharedModelScenes picks one per env
    def _reset_state(self, task_id) -> tuple[jax.Array, jax.Array, jax.Array]:
        """qpos, qvel after the hand reset, and the mocap position that holds the hand there."""
        qpos, qvel = self._reset_qpos_qvel
        return (
            jnp.asarray(qpos, jnp.float32),
            jnp.asarray(qvel, jnp.float32),
            jnp.asarray(self.task.hand_init_pos, jnp.float32),
        )

    def _place(self, task_id, qpos: jax.Array, body_pos: jax.Array) -> Placement:
        return self.task.place(self.ids, qpos, body_pos, self.variation_table[task_id])

    def _objects(self, task_id, data) -> jax.Array:
        return self.task.objects(self.ids, data)

    def _bounds(self, task_id) -> tuple[jax.Array, jax.Array]:
        return self._obs_bounds

    def _mocap_bounds(self, task_id) -> tuple[jax.Array, jax.Array]:
        return jnp.asarray(self.task.mocap_low, jnp.float32), jnp.asarray(self.task.mocap_high, jnp.float32)

    def _reward(self, task_id, action, r: Readout, sim: SawyerSim):
        return self.task.reward(action, r, sim)

    # ---- protocol
    def reset(self, key: jax.Array, task_id: jax.Array) -> EnvState:
        from mujoco import mjx

        del key  # variations are data: task_id picks one
        qpos0, qvel0, hand_init = self._reset_state(task_id)
        placed = self._place(task_id, qpos0, self.mjx_model.body_pos)
        model = self.mjx_model.replace(body_pos=placed.body_pos)
        with jax.numpy_rank_promotion("allow"):  # MJX itself relies on implicit rank promotion
            blank = mjx.make_data(model, impl="jax")
            data = blank.replace(
                qpos=placed.qpos,
                qvel=qvel0,
                mocap_pos=hand_init[None],
                mocap_quat=jnp.asarray(MOCAP_QUAT, jnp.float32)[None],
            )
            # Kinematics, not mjx.forward: the readout and reward read only kinematic fields and the first
            # mjx.step recomputes the rest (as after every step: post_step_positions), so a forward would
            # only compile a second collision + constraint + solver pipeline into every program.
            data = post_step_positions(model, data)
        frame = self._frame(task_id, data)
        r = self._readout(task_id, data, frame, placed.target_pos)
        sim = SawyerSim(
            data,
            placed.body_pos,
            placed.task_state,
            frame,
            placed.obj_init_pos,
            placed.target_pos,
            r.tcp_center,
            r.left_pad,
            r.right_pad,
        )
        _, _, metrics = self._reward(task_id, jnp.zeros(4), r, sim)
        return EnvState(
            sim=sim,
            obs=r.obs,
            reward=jnp.zeros((), jnp.float32),
            terminated=jnp.zeros((), bool),
            truncated=jnp.zeros((), bool),
            success=jnp.zeros((), bool),
            metrics=metrics,
            task_id=jnp.asarray(task_id, jnp.int32),
            steps=jnp.zeros((), jnp.int32),
        )

    @contextlib.contextmanager
    def mjx_swaps(self):
        """While tracing inside: MJX's dense Cholesky as this env's option says."""
        with factor_and_solves(self.cholesky):
            yield

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        from mujoco import mjx

        sim: SawyerSim = state.sim
        data = sim.data
        delta = jnp.clip(action[:3], -1.0, 1.0) * ACTION_SCALE
        mocap = jnp.clip(data.mocap_pos[0] + delta, *self._mocap_bounds(state.task_id))
        data = data.replace(mocap_pos=mocap[None], ctrl=jnp.stack([action[3], -action[3]]))
        model = self.mjx_model.replace(body_pos=sim.body_pos)
        with jax.numpy_rank_promotion("allow"):  # MJX itself relies on implicit rank promotion
            with self.mjx_swaps():
                data = jax.lax.fori_loop(0, FRAME_SKIP, lambda _, d: mjx.step(model, d), data)
            data = post_step_positions(model, data)
        r = self._readout(state.task_id, data, sim.prev_obs, sim.target_pos)
        sim = sim.replace(data=data, prev_obs=r.frame)
        reward, success, metrics = self._reward(state.task_id, action, r, sim)
        return state.replace(
            sim=sim,
            obs=r.obs,
            reward=reward.astype(jnp.float32),
            terminated=jnp.zeros((), bool),  # as metaworld: success does not terminate
            success=success,
            metrics=metrics,
            steps=state.steps + 1,
        )


@dataclass(frozen=True)
class SharedModelScenes(SawyerEnv):
    """Several Sawyer tasks on one model (the same collision plan) as one env: one physics batch for all.

    window-open and window-close differ only in placement, readout and reward, so a batch of both
    can share one vmapped `mjx.step` instead of stepping two scenes in turn (half the compiled
    physics and the kernel launches per env step). Task id t indexes the members' variations in
    turn: member k's variation v is v plus the earlier members' n_variations. Every member's placement, object readout and
    reward is computed for every env (under vmap a per-env switch computes all branches anyway, and
    they are cheap beside the physics) and the env's own member picks the result; `task_state` holds one
    entry per member, and so do `metrics` where the members' differ in kind (by task name). Build with `SharedModelScenes.of(members)`.
    """

    members: tuple = ()  # the SawyerEnvs merged, each keeping its own task, variations and seed

    @classmethod
    def of(cls, members) -> "SharedModelScenes":
        members = tuple(members)
        if len(members) < 2:
            raise ValueError("SharedModelScenes needs at least two tasks")
        plans = {m.task.plan for m in members}
        if len(plans) != 1:
            names = ", ".join(m.task.name for m in members)
            raise ValueError(f"{names}: tasks on one physics batch need the same collision plan (one model)")
        first = members[0]
        inherited = {f.name: getattr(first, f.name) for f in fields(SawyerEnv)}  # every setting of the first member's
        return cls(**{**inherited, "n_variations": sum(m.n_variations for m in members)}, members=members)

    @cached_property
    def _member_of(self) -> jax.Array:
        with jax.ensure_compile_time_eval():
            return jnp.asarray(
                np.repeat(np.arange(len(self.members)), [m.n_variations for m in self.members]), jnp.int32
            )

    def _pick(self, task_id, values) -> jax.Array:
        """The env's own member's entry of `values` (one array per member, equal shapes)."""
        return jnp.stack(values)[self._member_of[task_id]]

    @cached_property
    def _member_tables(self) -> tuple[np.ndarray, ...]:
        return tuple(np.asarray(m.task.variations(m.n_variations, m.variation_seed), np.float32) for m in self.members)

    @cached_property
    def variation_table(self) -> jax.Array:
        """[n_variations, k]: the members' tables in turn, zero-padded to the widest."""
        width = max(t.shape[1] for t in self._member_tables)
        with jax.ensure_compile_time_eval():
            return jnp.asarray(
                np.concatenate([np.pad(t, ((0, 0), (0, width - t.shape[1]))) for t in self._member_tables])
            )

    @cached_property
    def _reset_tables(self):
        states = [reset_qpos_qvel(self.model, m.task) for m in self.members]
        with jax.ensure_compile_time_eval():
            return (
                jnp.asarray(np.stack([q for q, _ in states]), jnp.float32),
                jnp.asarray(np.stack([v for _, v in states]), jnp.float32),
                jnp.asarray(np.stack([m.task.hand_init_pos for m in self.members]), jnp.float32),
            )

    @property
    def tasks(self) -> TaskSet:
        return TaskSet(tuple(name for m in self.members for name in m.tasks.names))

    def _reset_state(self, task_id):
        k = self._member_of[task_id]
        return tuple(table[k] for table in self._reset_tables)

    def _place(self, task_id, qpos, body_pos) -> Placement:
        rand_vec = self.variation_table[task_id]
        placed = [
            m.task.place(self.ids, qpos, body_pos, rand_vec[:w])
            for m, w in zip(self.members, (t.shape[1] for t in self._member_tables))
        ]
        pick = lambda name: self._pick(task_id, [getattr(p, name) for p in placed])
        return Placement(
            pick("qpos"),
            pick("obj_init_pos"),
            pick("target_pos"),
            pick("body_pos"),
            tuple(p.task_state for p in placed),
        )

    def _objects(self, task_id, data):
        return self._pick(task_id, [m.task.objects(self.ids, data) for m in self.members])

    def _bounds(self, task_id):
        lo, hi = zip(*(m._obs_bounds for m in self.members))
        return self._pick(task_id, list(lo)), self._pick(task_id, list(hi))

    def _mocap_bounds(self, task_id):
        lo, hi = zip(*(m._mocap_bounds(task_id) for m in self.members))
        return self._pick(task_id, list(lo)), self._pick(task_id, list(hi))

    def _reward(self, task_id, action, r: Readout, sim: SawyerSim):
        outs = [m.task.reward(action, r, sim.replace(task_state=st)) for m, st in zip(self.members, sim.task_state)]
        reward, success, metrics = zip(*outs)
        if len({jax.tree.structure(m) for m in metrics}) == 1:  # e.g. window-open and -close: the env's own task's
            picked = jax.tree.map(lambda *xs: self._pick(task_id, list(xs)), *metrics)
        else:  # each member's under its task's name (envs.base.task_terms: that task's alone)
            picked = {m.task.name: mm for m, mm in zip(self.members, metrics)}
        return self._pick(task_id, list(reward)), self._pick(task_id, list(success)), picked
