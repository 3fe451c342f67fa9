"""Compile time of one training chunk, fused program against split programs (ate_jax.programs), one
process per side so neither reuses the other's compiles.

    python tools/compile_programs_ab.py [ENV] [ALGO] [EPISODES_PER_TASK] [--sides fused,split] [--out FILE]

ENV (default mt5) trains with its paper preset, cut to EPISODES_PER_TASK episodes per task (default 1)
and one optimisation epoch: the compile doesn't depend on the batch. Prints one JSON line per side
(lower = tracing, compile = XLA) and writes them to FILE."""

import argparse
import json
import os
import subprocess
import sys
import time


def one_side(env_name: str, algo: str, episodes: int, programs: str) -> dict:
    from envs.xla_flags import set_mjx_cpu_flags

    set_mjx_cpu_flags()
    import jax

    from ate_jax.config import preset
    from ate_jax.programs import ChunkRunner
    from ate_jax.train import make_trainer
    from envs import registry

    env = registry.make(env_name)
    config = preset(f"{env_name}/{algo}")
    config = config.replace(
        env=env_name, batch_size=episodes * env.tasks.n_tasks * env.max_episode_steps, opt_epochs=1, log_every=1
    )
    trainer = make_trainer(config, env)
    state = jax.block_until_ready(jax.jit(trainer.init)(jax.random.PRNGKey(0)))
    runner = ChunkRunner(trainer, programs)
    t0 = time.perf_counter()
    runner.compile(state, 1)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(runner(state, 1))
    return {
        "env": env_name,
        "algo": algo,
        "programs": runner.program,
        "parts": len(trainer.env.parts),
        "compile_s": compile_s,
        "first_iteration_s": time.perf_counter() - t0,
        "device": jax.devices()[0].device_kind,
        "cores": os.cpu_count(),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("env", nargs="?", default="mt5")
    p.add_argument("algo", nargs="?", default="ate-ppo")
    p.add_argument("episodes", nargs="?", type=int, default=1)
    p.add_argument("--side", choices=("fused", "split"), help=argparse.SUPPRESS)
    p.add_argument("--sides", default="fused,split", help="which sides, in this order")
    p.add_argument("--out", default=None)
    a = p.parse_args()
    if a.side:
        print(json.dumps(one_side(a.env, a.algo, a.episodes, a.side)), flush=True)
        return
    rows = []
    for side in a.sides.split(","):
        out = subprocess.run(
            [sys.executable, __file__, a.env, a.algo, str(a.episodes), "--side", side], capture_output=True, text=True
        )
        if out.returncode:
            sys.exit(f"{side}: exit {out.returncode}\n{out.stderr[-2000:]}")
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), flush=True)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
