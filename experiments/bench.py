"""Throughput benchmarks, side by side on the machine it runs on.

    python -m experiments.bench --suite envs [--envs push,drawer-open] [--batch-sizes 256,2048,8192]
        [--steps 100] [--native-steps 2000] [--jobs 1] [--out BENCHMARKS-envs.md]

Measures, in one run: env-steps/s of each registered env under jit + vmap with
random actions (after compilation; compile time reported apart), and, for
Meta-World tasks, native metaworld on one core and on all cores (one process
per core). Writes a Markdown table (machine and command included) and the same
figures as JSON beside it.

MJX compiles take about a minute per scene and dominate a sweep over many
tasks: `--jobs N` compiles N benchmarks at once in separate processes, while a
file lock lets only one of them run on the device at a time, so the timed
figures are those of a device used alone (compile times are then contended).
"""
from __future__ import annotations

from envs.xla_flags import set_mjx_cpu_flags

set_mjx_cpu_flags()

import argparse  # noqa: E402
import contextlib  # noqa: E402
import fcntl  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import os  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ThreadPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from ate_jax.cli import OneLineParser  # noqa: E402
from envs import registry  # noqa: E402
from envs.metaworld import catalog  # noqa: E402
from envs.wrappers import compose  # noqa: E402


@contextlib.contextmanager
def device_lock(path: str | None):
    """Exclusive use of the device among bench processes sharing `path` (no-op without one)."""
    if path is None:
        yield
        return
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def env_throughput(name: str, n_envs: int, steps: int, seed: int = 0, lock: str | None = None) -> dict:
    """Random-action env-steps/s of `name` with n_envs instances (per task), after compile.

    Compilation runs outside `lock`; the warm-up and the timed run inside it."""
    env = registry.make(name)
    batch = compose(env, max(1, n_envs // env.tasks.n_tasks))

    def run(key):
        state = batch.reset(key)

        def body(carry, k):
            s = batch.step(carry, jax.random.uniform(k, (batch.n_envs, env.action_size), minval=-1.0, maxval=1.0))
            return s, s.reward.mean()

        state, rewards = jax.lax.scan(body, state, jax.random.split(key, steps))
        return rewards

    t0 = time.perf_counter()
    fn = jax.jit(run).lower(jax.random.PRNGKey(seed)).compile()
    compile_s = time.perf_counter() - t0
    with device_lock(lock):
        jax.block_until_ready(fn(jax.random.PRNGKey(seed)))
        t0 = time.perf_counter()
        jax.block_until_ready(fn(jax.random.PRNGKey(seed + 1)))
        run_s = time.perf_counter() - t0
    return {"env": name, "n_envs": batch.n_envs, "steps": steps, "compile_s": compile_s, "steps_per_s": batch.n_envs * steps / run_s}


def env_throughputs_parallel(jobs_list: list[tuple[str, int]], steps: int, jobs: int) -> list[dict]:
    """env_throughput of each (name, n_envs) in its own process, `jobs` compiling at once."""
    lock = os.path.join(tempfile.mkdtemp(prefix="bench-"), "device.lock")
    child_env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}

    def one(job):
        name, n = job
        cmd = [sys.executable, "-m", "experiments.bench", "--worker", f"{name}:{n}", "--steps", str(steps), "--lock", lock]
        done = subprocess.run(cmd, capture_output=True, text=True, env=child_env)
        if done.returncode != 0:
            row = {"env": name, "n_envs": n, "steps": steps, "error": done.stderr.strip().splitlines()[-1:] or ["exit %d" % done.returncode]}
        else:
            row = json.loads(done.stdout.strip().splitlines()[-1])
        print(json.dumps(row), flush=True)
        return row

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(one, jobs_list))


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


def native_throughputs(names: list[str], steps: int, processes: int) -> dict[str, dict]:
    """Native metaworld env-steps/s per task: one process, and `processes` processes summed.

    One spawn pool serves every task, so its start-up is paid once."""
    out = {}
    with mp.get_context("spawn").Pool(processes) as pool:
        for name in names:
            one = _native_worker((name, steps, 0))
            allc = float(sum(pool.map(_native_worker, [(name, steps, i) for i in range(processes)])))
            out[name] = {"one_core": one, "all_cores": allc}
            print(json.dumps({"native": name, **out[name]}), flush=True)
    return out


def machine() -> dict:
    dev = jax.devices()[0]
    return {"backend": jax.default_backend(), "device": dev.device_kind, "cpu_cores": os.cpu_count(), "jax": jax.__version__, "host": platform.node()}


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m experiments.bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", default="envs", choices=("envs",), help="what to measure (train comes with the benchmark issue)")
    p.add_argument("--envs", default="push", help="comma-separated env names")
    p.add_argument("--batch-sizes", default="256,2048,8192", help="comma-separated numbers of envs")
    p.add_argument("--steps", type=int, default=100, help="steps per timed run")
    p.add_argument("--native-steps", type=int, default=2000, help="native steps per process (0: skip native)")
    p.add_argument("--out", default="BENCHMARKS-envs.md", help="Markdown output; JSON beside it")
    p.add_argument("--jobs", type=int, default=1, help="benchmarks compiled at once, each in its own process (timed runs never overlap)")
    p.add_argument("--worker", help=argparse.SUPPRESS)  # NAME:N_ENVS, one benchmark in this process
    p.add_argument("--lock", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        name, n = args.worker.rsplit(":", 1)
        print(json.dumps(env_throughput(name, int(n), args.steps, lock=args.lock)), flush=True)
        return 0
    names = [n for n in args.envs.split(",") if n]
    try:
        for n in names:
            registry.check_env_name(n)
        sizes = [int(b) for b in args.batch_sizes.split(",")]
    except ValueError as e:
        p.error(str(e) if names else "--envs: give at least one env")
    for label, value in (("--steps", args.steps), ("--jobs", args.jobs), *(("--batch-sizes", b) for b in sizes)):
        if value < 1:
            p.error(f"{label} must be >= 1, got {value}")
    if args.native_steps < 0:
        p.error(f"--native-steps must be >= 0, got {args.native_steps}")
    if args.jobs > 1:  # several processes share the device: none may grab most of its memory
        os.environ["XLA_PYTHON_CLIENT_PREALLOCATE"] = "false"
    info = machine()
    grid = [(name, n) for name in names for n in sizes]
    if args.jobs > 1:
        rows = env_throughputs_parallel(grid, args.steps, args.jobs)
    else:
        rows = []
        for name, n in grid:
            rows.append(env_throughput(name, n, args.steps))
            print(json.dumps(rows[-1]), flush=True)
    native_names = [n for n in names if n in catalog.TASKS]
    native = native_throughputs(native_names, args.native_steps, os.cpu_count() or 1) if args.native_steps and native_names else {}
    command = "python -m experiments.bench " + " ".join(sys.argv[1:] if argv is None else argv)
    lines = [
        f"Machine: {info['device']} ({info['backend']}), {info['cpu_cores']} CPU cores, jax {info['jax']}.",
        f"Command: `{command}`",
        "",
        "| env | envs | env-steps/s | compile s | native 1 core | native all cores | x 1 core | x all cores |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['env']} | {r['n_envs']} | failed: {r['error'][0]} | - | - | - | - | - |")
            continue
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
