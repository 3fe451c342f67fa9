"""Whether split programs traced in worker processes give the numbers of those traced here, for a real env, and
what the workers cost in memory: one chunk of ENV's split programs run twice from the same state, each side with
its own empty exports folder, first with every program traced in this process (--trace-processes 0), then with
the parts traced in N worker processes at once (ate_jax.exported.ProgramExports.export_apart).

    python tools/apart_check.py [ENV] [--members N] [--processes N] [--out FILE]

ENV (default mt5) with its ATE-PPO paper preset cut to one episode per task and one optimisation epoch; --members
(default 2) stacked sweep members, as the sweep runs them. Prints and writes (--out) one JSON object: each side's
compile line, whether every leaf of the two (state, metrics) results is bit-for-bit equal, the largest absolute
difference where not, peak resident memory of this process, and the workers' memory sampled from /proc (Linux)."""

import argparse
import json
import os
import resource
import tempfile
import threading
import time


def _status(pid: str) -> dict[str, int]:
    """The kB fields of /proc/PID/status (VmHWM, VmRSS, ...); empty if the process ended before the read."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return {k: int(v.split()[0]) for k, v in (line.split(":", 1) for line in f) if v.strip().endswith("kB")}
    except OSError:
        return {}


def _children() -> list[str]:
    me, pids = str(os.getpid()), []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[1] == me:
                    pids.append(pid)
        except (OSError, IndexError):
            pass
    return pids


class ChildMemory:
    """Samples this process's children every `every_s`: the largest VmHWM one reached and the largest VmRSS all
    held at once. VmHWM, not RUSAGE_CHILDREN: a spawned worker is forked before its exec, and the kernel carries
    the parent's resident size at the fork into the child's ru_maxrss, so that reads this process's size."""

    def __init__(self, every_s: float = 0.25):
        self.largest_kib, self.together_kib, self.seen = 0, 0, set()
        self._stop, self._every_s = threading.Event(), every_s
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def _sample(self) -> None:
        while not self._stop.wait(self._every_s):
            pids = _children()
            self.seen.update(pids)
            status = [_status(p) for p in pids]
            self.largest_kib = max([self.largest_kib, *(s.get("VmHWM", 0) for s in status)])
            self.together_kib = max(self.together_kib, sum(s.get("VmRSS", 0) for s in status))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("env", nargs="?", default="mt5")
    p.add_argument("--members", type=int, default=2)
    p.add_argument("--processes", type=int, default=4)
    p.add_argument("--out", default=None)
    a = p.parse_args()
    if a.members < 1 or a.processes < 1:
        p.error(f"--members and --processes must be >= 1, got {a.members} and {a.processes}")
    from envs.xla_flags import set_mjx_cpu_flags

    set_mjx_cpu_flags()
    import jax
    import numpy as np

    from ate_jax.config import preset
    from ate_jax.exported import ProgramExports
    from ate_jax.programs import ChunkRunner
    from ate_jax.sweep import _stack
    from ate_jax.train import make_trainer
    from envs.registry import build_env

    config = preset(f"{a.env}/ate-ppo").replace(env=a.env, opt_epochs=1)
    env = build_env(config)
    config = config.replace(batch_size=env.tasks.n_tasks * env.max_episode_steps)
    trainer = make_trainer(config, env)
    state = _stack([jax.jit(trainer.init)(jax.random.PRNGKey(s)) for s in range(a.members)])
    state = jax.block_until_ready(state)
    results, sides = {}, {}
    for processes in (0, a.processes):
        with tempfile.TemporaryDirectory() as folder:
            runner = ChunkRunner(
                trainer, "split", members=True, exports=ProgramExports(folder), trace_workers=processes
            )
            t0 = time.perf_counter()
            with ChildMemory() as workers:
                line = runner.compile_ahead(state)
            compile_s = time.perf_counter() - t0
            results[processes] = jax.device_get(jax.block_until_ready(runner(state, 1)))
            sides[processes] = {
                "compile_line": line,
                "compile_s": compile_s,
                "traced_apart": runner.traced_apart,
                "loaded": runner.loaded,
                "max_rss_gb_here": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
                "child_processes": len(workers.seen),
                "max_rss_gb_largest_child": workers.largest_kib / 2**20,
                "max_rss_gb_children_together": workers.together_kib / 2**20,
            }
        print(json.dumps({"processes": processes, **sides[processes]}), flush=True)
    here, apart = (jax.tree.leaves(results[n]) for n in (0, a.processes))
    unequal = [i for i, (x, y) in enumerate(zip(here, apart)) if not np.array_equal(x, y, equal_nan=True)]
    report = {
        "env": a.env,
        "members": a.members,
        "batch_size": config.batch_size,
        "processes": a.processes,
        "sides": {str(k): v for k, v in sides.items()},
        "leaves": len(here),
        "bit_equal": not unequal and len(here) == len(apart),
        "unequal_leaves": len(unequal),
        "max_abs_difference": max(
            (float(np.max(np.abs(np.asarray(here[i], float) - np.asarray(apart[i], float)))) for i in unequal),
            default=0.0,
        ),
        "jax": jax.__version__,
    }
    print(json.dumps(report), flush=True)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
