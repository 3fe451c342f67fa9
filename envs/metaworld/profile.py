"""Where an MJX physics step of a Meta-World scene spends its time, stage by stage.

    from envs.metaworld import profile
    row = profile.stage_times(registry.make("drawer-open"), n_envs=8192)

`mjx.step` is `forward` (position stages, collision, constraint assembly, velocity /
actuation / acceleration, the constraint solver) then the integrator. Each stage here is
jitted and vmapped on its own over a batch of `mjx.Data` taken a few random env steps
after reset (so contacts are those of a live scene), called after a warm-up, and timed
as the median of `repeats` calls. Separate jits lose the fusion across stages, so the
stages add up to somewhat more than `step_ms`, the whole `mjx.step` timed the same way;
the shares say which stage to diet. An env step is FRAME_SKIP mjx.steps plus the
positions after them (`sawyer.post_step_positions`).

Uses MJX's private stage functions (`mujoco.mjx._src`, mjx 3.17): the stage list is the
body of `mjx._src.forward.forward` / `step`, and a test checks it still is.
"""

from __future__ import annotations

import contextlib
import statistics
import time
from typing import Callable, ContextManager

import jax
import jax.numpy as jnp

from envs.wrappers import compose

STAGES = ("position", "collision", "constraint", "velocity", "solver", "integrate")


def _stage_fns(model) -> dict[str, Callable]:
    """The stages of mjx.step for `model`, each Data -> Data, in order."""
    from mujoco.mjx._src import collision_driver, constraint, forward, sensor, smooth, solver
    from mujoco.mjx._src.types import IntegratorType

    def position(d):
        for f in (
            smooth.kinematics,
            smooth.com_pos,
            smooth.camlight,
            smooth.tendon,
            smooth.crb,
            smooth.tendon_armature,
            smooth.factor_m,
        ):
            d = f(model, d)
        return d

    def make_constraint(d):
        return smooth.transmission(model, constraint.make_constraint(model, d))

    def velocity(d):
        d = sensor.sensor_pos(model, d)
        d = forward.fwd_velocity(model, d)
        d = sensor.sensor_vel(model, d)
        return forward.fwd_acceleration(model, forward.fwd_actuation(model, d))

    def solve(d):
        return sensor.sensor_acc(model, solver.solve(model, d)) if d._impl.efc_J.size else d.replace(qacc=d.qacc_smooth)

    integrators = {
        IntegratorType.EULER: forward.euler,
        IntegratorType.IMPLICITFAST: forward.implicit,
        IntegratorType.RK4: forward.rungekutta4,
    }
    integrate = integrators[model.opt.integrator]
    fns = (
        position,
        lambda d: collision_driver.collision(model, d),
        make_constraint,
        velocity,
        solve,
        lambda d: integrate(model, d),
    )
    return dict(zip(STAGES, fns))


def _median_ms(fn, arg, repeats: int) -> float:
    jax.block_until_ready(fn(arg))  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(arg))
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def live_data(env, n_envs: int, warm_steps: int = 5, seed: int = 0):
    """[n_envs] mjx.Data of `env` (one Sawyer scene) after `warm_steps` random env steps."""
    batch = compose(env, max(1, n_envs // env.tasks.n_tasks), auto_reset=False)

    @jax.jit
    def run(key):
        state = batch.reset(key)

        def body(s, k):
            return batch.step(s, jax.random.uniform(k, (batch.n_envs, env.action_size), minval=-1.0, maxval=1.0)), None

        return jax.lax.scan(body, state, jax.random.split(key, warm_steps))[0].sim.data

    return run(jax.random.PRNGKey(seed))


def stage_times(env, n_envs: int, repeats: int = 5, warm_steps: int = 5, lock: ContextManager | None = None) -> dict:
    """ms per mjx.step of each stage (and of the whole step) for n_envs instances of `env`.

    Everything compiles first; only the timed calls run inside `lock` (the bench's device lock)."""
    from mujoco import mjx

    model = env.mjx_model  # body_pos of the default placement: one variation's fixtures for all
    data = live_data(env, n_envs, warm_steps)
    with jax.numpy_rank_promotion("allow"), env.mjx_swaps():  # MJX relies on implicit rank promotion
        # every stage maps Data to Data of the same shapes, so each compiles against `data`
        compiled = {name: jax.jit(jax.vmap(fn)).lower(data).compile() for name, fn in _stage_fns(model).items()}
        whole = jax.jit(jax.vmap(lambda x: mjx.step(model, x))).lower(data).compile()
    row: dict = {"n_envs": int(data.qpos.shape[0])}
    with lock or contextlib.nullcontext():
        d = data
        for name, fn in compiled.items():
            row[f"{name}_ms"] = _median_ms(fn, d, repeats)
            d = fn(d)
        row["step_ms"] = _median_ms(whole, data, repeats)
    # what the step worked on: contacts MJX found (dist < 0 of its slots) and constraint rows
    row["contact_slots"] = int(data._impl.contact.dist.shape[-1])
    row["active_contacts"] = float(jnp.mean(jnp.sum(data._impl.contact.dist < 0, axis=-1)))
    row["constraint_rows"] = int(data._impl.efc_J.shape[-2])
    total = sum(row[f"{s}_ms"] for s in STAGES)
    row["shares"] = {s: row[f"{s}_ms"] / total for s in STAGES}
    return row
