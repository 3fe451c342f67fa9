"""The size of a Meta-World env's training program (its preset, one iteration, one rollout per iteration, every
task id once) at several episode lengths: lowering time and StableHLO size, and with --compile the XLA compile time.
Asks whether a slow compile grows with the episode length, the task count (--variations) or the baseline.

    python tools/program_size.py [--env push-wall] [--variations N] [--episode-steps 20,100,500] [--algo te-ppo] [--baseline linear|mlp] [--compile]
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ate_jax.config import ALGOS  # noqa: E402  (no jax import: the flags below still come first)
from envs.xla_flags import set_mjx_cpu_flags  # noqa: E402

set_mjx_cpu_flags()  # before jax starts (MJX on CPU)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="push-wall", help="a Meta-World task or mt5")
    p.add_argument("--algo", default="te-ppo", choices=ALGOS)
    p.add_argument("--variations", type=int, default=None, help="goal variations per task; default: the env's")
    p.add_argument("--episode-steps", default="20,100,500")
    p.add_argument("--baseline", choices=("linear", "mlp"), default=None, help="default: the preset's")
    p.add_argument("--compile", action="store_true")
    args = p.parse_args(argv)

    import jax

    from ate_jax.config import preset
    from ate_jax.train import make_train
    from envs import registry

    for steps in (int(s) for s in args.episode_steps.split(",")):
        env = dataclasses.replace(
            registry.make(args.env, **({} if args.variations is None else {"n_variations": args.variations})),
            max_episode_steps=steps,
        )
        config = preset(f"{args.env}/{args.algo}").replace(
            batch_size=steps * env.tasks.n_tasks,
            rollouts_per_iteration=1,
            eval_episodes=1,
            opt_epochs=1,
            n_epochs=1,
            **({} if args.baseline is None else {"baseline": args.baseline}),
        )
        start = time.perf_counter()
        lowered = jax.jit(make_train(config, env)).lower(jax.random.PRNGKey(0))
        lowered_s = time.perf_counter() - start
        text = lowered.as_text()
        line = (
            f"{args.env} {args.algo}, {config.baseline} baseline, {env.tasks.n_tasks} task ids, {steps} steps per episode: lowered in {lowered_s:.1f} s, StableHLO "
            f"{len(text) / 1e6:.2f} MB, {text.count(chr(10))} lines, {text.count('stablehlo.while')} while loops"
        )
        if args.compile:
            start = time.perf_counter()
            lowered.compile()
            line += f", compiled in {time.perf_counter() - start:.1f} s"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
