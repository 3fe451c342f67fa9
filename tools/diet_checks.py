"""The one-off contact-diet measurements quoted in BENCHMARKS.md and the task docstrings, kept runnable.

    python tools/diet_checks.py post-step push 64 30     # trailing mjx.forward vs kinematics: obs / reward diff, time ratio
    python tools/diet_checks.py coffee-pusher 64          # coffee-button: stand-in pusher vs the 64-vertex-hull mesh, stage times

On the CPU, prefix XLA_FLAGS="--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
(the figures quoted were made so; full-optimisation MJX compiles take 15+ minutes per scene there).
"""
import dataclasses
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from envs import xla_flags  # noqa: E402

xla_flags.set_mjx_cpu_flags()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402


def post_step(name: str, n: int, steps: int) -> dict:
    """The Sawyer step with a full mjx.forward after the substeps (as before) against kinematics (now)."""
    from mujoco import mjx

    from envs import registry
    from envs.metaworld import sawyer
    from envs.wrappers import compose

    def compiled(post):
        batch = compose(registry.make(name), n, auto_reset=False)

        def run(key):
            def body(s, k):
                s = batch.step(s, jax.random.uniform(k, (batch.n_envs, 4), minval=-1, maxval=1))
                return s, (s.obs, s.reward)

            return jax.lax.scan(body, batch.reset(key), jax.random.split(key, steps))[1]

        sawyer.post_step_positions = post  # read when the step is traced, i.e. in lower() below
        return jax.jit(run).lower(jax.random.PRNGKey(0)).compile()

    fns = {"forward": compiled(mjx.forward), "kinematics": compiled(sawyer.post_step_positions)}
    out, secs = {}, {}
    for k, f in fns.items():
        jax.block_until_ready(f(jax.random.PRNGKey(1)))
        t0 = time.perf_counter()
        out[k] = jax.block_until_ready(f(jax.random.PRNGKey(2)))
        secs[k] = time.perf_counter() - t0
    return {
        "env": name, "n_envs": n, "steps": steps,
        "max_obs_diff": float(jnp.abs(out["forward"][0] - out["kinematics"][0]).max()),
        "max_reward_diff": float(jnp.abs(out["forward"][1] - out["kinematics"][1]).max()),
        "speedup": secs["forward"] / secs["kinematics"],
    }


def coffee_pusher(n: int) -> list[dict]:
    """Stage times of coffee-button with its stand-in pusher (PLAN) and with the gripper-base mesh at 64 hull vertices."""
    from envs.metaworld import profile
    from envs.metaworld.sawyer import SawyerEnv
    from envs.metaworld.tasks import coffee_button as cb

    rows = []
    for label, plan in (("stand-in (PLAN)", cb.PLAN), ("mesh, hull 64", dataclasses.replace(cb.GRIPPER_BASE_PLAN, hull_vertices=64))):
        r = profile.stage_times(SawyerEnv(cb.CoffeeButton(plan=plan)), n)
        rows.append({"plan": label, **{k: round(v, 2) for k, v in r.items() if k.endswith("_ms")}})
    return rows


if __name__ == "__main__":
    what, *rest = sys.argv[1:]
    if what == "post-step":
        print(json.dumps(post_step(rest[0], int(rest[1]), int(rest[2]))))
    elif what == "coffee-pusher":
        print(json.dumps(coffee_pusher(int(rest[0]))))
    else:
        sys.exit(f"unknown check {what!r}: expected post-step or coffee-pusher")
