"""Throughput benchmarks, side by side on the machine it runs on.

    python -m experiments.bench --suite envs [--envs push,drawer-open] [--batch-sizes 256,2048,8192]
        [--steps 100] [--native-steps 2000] [--out BENCHMARKS-envs.md]

Measures, in one run: env-steps/s of each registered env under jit + vmap with
random actions (after compilation; compile time reported apart), and, for
Meta-World tasks, native metaworld on one core and on all cores (one process
per core). Writes a Markdown table (machine and command included) and the same
figures as JSON beside it.
"""
from __future__ import annotations

from envs.xla_flags import set_mjx_cpu_flags

set_mjx_cpu_flags()

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import os  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from envs import registry  # noqa: E402
from envs.metaworld import catalog  # noqa: E402
from envs.wrappers import compose  # noqa: E402


def env_throughput(name: str, n_envs: int, steps: int, seed: int = 0) -> dict:
    """Random-action env-steps/s of `name` with n_envs instances (per task), after compile."""
    env = registry.make(name)
    batch = compose(env, max(1, n_envs // env.tasks.n_tasks))

    def run(key):
        state = batch.reset(key)

        def body(carry, k):
            s = batch.step(carry, jax.random.uniform(k, (batch.n_envs, env.action_size), minval=-1.0, maxval=1.0))
            return s, s.reward.mean()

        state, rewards = jax.lax.scan(body, state, jax.random.split(key, steps))
        return rewards

    fn = jax.jit(run)
    t0 = time.perf_counter()
    jax.block_until_ready(fn(jax.random.PRNGKey(seed)))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(fn(jax.random.PRNGKey(seed + 1)))
    run_s = time.perf_counter() - t0
    return {"env": name, "n_envs": batch.n_envs, "steps": steps, "compile_s": compile_s, "steps_per_s": batch.n_envs * steps / run_s}


def _native_worker(args) -> float:
    name, steps, seed = args
    from envs.metaworld.native import make_native_env

    env = make_native_env(f"{name}-v3")
    rng = np.random.default_rng(seed)
    env.reset()
    t0 = time.perf_counter()
    for i in range(steps):
        _, _, _, truncated, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        if truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def native_throughput(name: str, steps: int, processes: int) -> float:
    """Summed env-steps/s of `processes` native metaworld envs, one per process."""
    if processes == 1:
        return _native_worker((name, steps, 0))
    with mp.get_context("spawn").Pool(processes) as pool:
        return float(sum(pool.map(_native_worker, [(name, steps, i) for i in range(processes)])))


def machine() -> dict:
    dev = jax.devices()[0]
    return {"backend": jax.default_backend(), "device": dev.device_kind, "cpu_cores": os.cpu_count(), "jax": jax.__version__, "host": platform.node()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", default="envs", choices=("envs",), help="what to measure (train comes with the benchmark issue)")
    p.add_argument("--envs", default="push", help="comma-separated env names")
    p.add_argument("--batch-sizes", default="256,2048,8192", help="comma-separated numbers of envs")
    p.add_argument("--steps", type=int, default=100, help="steps per timed run")
    p.add_argument("--native-steps", type=int, default=2000, help="native steps per process (0: skip native)")
    p.add_argument("--out", default="BENCHMARKS-envs.md", help="Markdown output; JSON beside it")
    args = p.parse_args(argv)
    names = [n for n in args.envs.split(",") if n]
    for n in names:
        registry.check_env_name(n)
    sizes = [int(b) for b in args.batch_sizes.split(",")]
    info = machine()
    rows, native = [], {}
    for name in names:
        for n in sizes:
            row = env_throughput(name, n, args.steps)
            print(json.dumps(row), flush=True)
            rows.append(row)
        if args.native_steps and name in catalog.TASKS:
            one = native_throughput(name, args.native_steps, 1)
            allc = native_throughput(name, args.native_steps, os.cpu_count() or 1)
            native[name] = {"one_core": one, "all_cores": allc}
            print(json.dumps({"native": name, **native[name]}), flush=True)
    command = "python -m experiments.bench " + " ".join(sys.argv[1:] if argv is None else argv)
    lines = [
        f"Machine: {info['device']} ({info['backend']}), {info['cpu_cores']} CPU cores, jax {info['jax']}.",
        f"Command: `{command}`",
        "",
        "| env | envs | env-steps/s | compile s | native 1 core | native all cores | x 1 core | x all cores |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        nat = native.get(r["env"])
        extra = (
            f"{nat['one_core']:,.0f} | {nat['all_cores']:,.0f} | {r['steps_per_s'] / nat['one_core']:,.1f} | {r['steps_per_s'] / nat['all_cores']:,.1f}"
            if nat
            else "- | - | - | -"
        )
        lines.append(f"| {r['env']} | {r['n_envs']} | {r['steps_per_s']:,.0f} | {r['compile_s']:.0f} | {extra} |")
    out = Path(args.out)
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps({"machine": info, "command": command, "envs": rows, "native": native}, indent=1))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
