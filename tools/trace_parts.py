"""Tracing (lowering) seconds of each physics batch's rollout program, one after another, no threads: the part of a
split compile that holds the GIL (ate_jax.programs).

    python tools/trace_parts.py [ENV] [--members N] [--repeats R]

ENV (default mt5) with its ATE-PPO paper preset cut to one episode per task; --members N (default 1) vmaps the
program over N stacked members as a sweep builds it, 0 lowers the plain single-run program. Prints one JSON line
per repeat: each part's seconds and their total."""

import argparse
import functools
import json
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("env", nargs="?", default="mt5")
    p.add_argument("--members", type=int, default=1)
    p.add_argument("--repeats", type=int, default=1)
    a = p.parse_args()
    from envs.xla_flags import set_mjx_cpu_flags

    set_mjx_cpu_flags()
    import jax

    from ate_jax.config import preset
    from ate_jax.sweep import _stack
    from ate_jax.train import make_trainer
    from envs import registry

    env = registry.make(a.env)
    config = preset(f"{a.env}/ate-ppo")
    config = config.replace(env=a.env, batch_size=env.tasks.n_tasks * env.max_episode_steps, opt_epochs=1)
    trainer = make_trainer(config, env)
    state = jax.block_until_ready(jax.jit(trainer.init)(jax.random.PRNGKey(0)))
    if a.members:
        state = _stack([state] * a.members)
    for _ in range(a.repeats):
        seconds = {}
        for i, part in enumerate(
            trainer.env.parts
        ):  # a fresh jit per part (jax keeps nested functions' traces within a process: --repeats shows how much)
            program = jax.jit(functools.partial(trainer.collect, part=part, members=a.members > 0))
            t0 = time.perf_counter()
            program.lower(state)
            seconds[getattr(part, "label", f"part {i}")] = round(time.perf_counter() - t0, 2)
        print(
            json.dumps(
                {"env": a.env, "members": a.members, "lower_s": seconds, "total_s": round(sum(seconds.values()), 2)}
            ),
            flush=True,
        )


if __name__ == "__main__":
    main()
