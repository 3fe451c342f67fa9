"""Evaluate a trained run's policy in native metaworld, in MJX, or both (the sim-to-sim gap).

    python -m experiments.evaluate --run DIR [--backend native|mjx|both] [--episodes 50] \
        [--workers N] [--stochastic] [--debug]

Loads DIR's latest checkpoint and runs --episodes episodes per task id of the
env it trained on (the same MT1 goal variations; for mt5 each task's
variations in turn). Deterministic by default (encoder mean latent, mean
action); --stochastic samples a latent per episode and the actions. Success
is metaworld's: success at any step of the 500-step episode, as
metaworld.evaluation counts it; returns are over the whole episode, as in MJX.

native: before any episode, every task's native reset observation is held
against the MJX env's (abs error <= 1e-3, else exit 1); episodes run in
--workers spawned processes, each with its own CPU copy of the policy.
mjx: ate_jax.evaluate.evaluate_program, as after training (with the run's
evaluation key, so --episodes = eval_episodes repeats summary.json's figures).

Writes DIR/eval-native.json and/or DIR/eval-mjx.json (eval-<backend>-stochastic.json
with --stochastic, so the two modes sit side by side) and prints a Markdown
table; with both, also MJX success minus native success per task.
Exit codes: 0 done; 1 native and MJX reset observations differ; 2 bad input.
"""

from __future__ import annotations

from envs.xla_flags import set_mjx_cpu_flags

set_mjx_cpu_flags()  # before jax starts (MJX on CPU)

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Callable  # noqa: E402

from ate_jax.checkpoint import CheckpointError  # noqa: E402
from ate_jax.cli import OneLineParser, number, report  # noqa: E402
from ate_jax.stopping import EXIT_FAILED, EXIT_OK  # noqa: E402

BACKENDS = ("native", "mjx", "both")
SUCCESS_DEFINITION = "success at any step of the episode (metaworld.evaluation's count)"


def parse_args(argv=None) -> argparse.Namespace:
    p = OneLineParser(
        prog="python -m experiments.evaluate", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--run", required=True, help="a run folder (experiments.train or a sweep member)")
    p.add_argument(
        "--backend", choices=BACKENDS, default="native", help="native metaworld, MJX, or both (default native)"
    )
    p.add_argument("--episodes", type=number(int), default=50, help="episodes per task id (default 50)")
    p.add_argument(
        "--workers",
        type=number(int),
        default=1,
        help="native: host processes running episodes (default 1: in this process)",
    )
    p.add_argument(
        "--stochastic",
        action="store_true",
        help="sample the latent (per episode) and the actions instead of taking means",
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    return p.parse_args(argv)


def backends(choice: str) -> tuple[str, ...]:
    return ("native", "mjx") if choice == "both" else (choice,)


def check_inputs(run: Path, backend: str) -> None:
    """Everything checkable from the run folder alone, before jax traces anything."""
    from ate_jax.checkpoint import latest_step
    from ate_jax.runner import read_run_config
    from envs.metaworld.native import check_native

    _, config, _ = read_run_config(run, "--run")
    if "native" in backends(backend):
        check_native(config.env)
    if latest_step(run / "checkpoints") is None:
        raise CheckpointError(f"--run {run}: no checkpoint in {run / 'checkpoints'}")


def progress_line(total: int, desc: str) -> tuple[Callable[[], None], Callable[[], None]]:
    """(tick, close) of a progress bar: tqdm if installed, else one rewritten stderr line."""
    try:
        from tqdm import tqdm
    except ImportError:
        done = [0]

        def tick() -> None:
            done[0] += 1
            print(f"\r{desc}: {done[0]}/{total} episodes", end="", file=sys.stderr, flush=True)

        return tick, lambda: print(file=sys.stderr)
    bar = tqdm(total=total, desc=desc, unit="episode")
    return lambda: bar.update(1), bar.close


def run_mjx(trainer, params, episodes: int, key, deterministic: bool) -> dict:
    import jax
    import jax.numpy as jnp

    from ate_jax.evaluate import evaluate_program
    from ate_jax.runner import eval_report

    evaluate = evaluate_program(trainer.networks, trainer.base_env, episodes)
    result, _ = evaluate(params, key, jnp.asarray(deterministic))
    return eval_report(jax.device_get(result), trainer.base_env.tasks.names, episodes)


def run_native(trainer, params, episodes: int, workers: int, key, stochastic: bool) -> dict:
    """The reset check, then the native episodes; ResetMismatch if the envs differ from the run's."""
    from ate_jax.runner import eval_report
    from envs.metaworld import native
    from experiments.native_eval import evaluate_native

    env = trainer.base_env
    tasks = native.tasks_of(env)
    reset_err = native.check_reset_obs(native.native_reset_obs(tasks), native.mjx_reset_obs(env, tasks), tasks)
    n_tasks = env.tasks.n_tasks
    tick, close = progress_line(n_tasks * episodes, "native")
    try:
        result = evaluate_native(trainer.networks, params, tasks, n_tasks, episodes, workers, stochastic, key, tick)
    finally:
        close()
    return {
        "reset_obs_max_err": reset_err,
        "reset_obs_tol": native.RESET_OBS_TOL,
        **eval_report(result, env.tasks.names, episodes),
    }


def _success(result: dict, name: str) -> float:
    return result["success_mean"] if name == "mean" else result["per_task"][name]["success"]


def table(results: dict[str, dict], names) -> str:
    """Markdown: success and return mean +- std per task and backend; MJX - native success when both ran."""
    both = "native" in results and "mjx" in results
    head = [f"{b} success | {b} return" for b in results] + (["gap (MJX - native success)"] if both else [])
    lines = ["| task | " + " | ".join(head) + " |", "|---" * (1 + 2 * len(results) + both) + "|"]
    for name in [*names, "mean"]:
        cells = []
        for r in results.values():
            t = r if name == "mean" else r["per_task"][name]
            spread = "" if name == "mean" else f" ± {t['return_std']:.1f}"
            cells += [f"{_success(r, name):.2f}", f"{t['return_mean']:.1f}{spread}"]
        if both:
            cells.append(f"{_success(results['mjx'], name) - _success(results['native'], name):+.2f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def eval_file_name(backend: str, stochastic: bool) -> str:
    return f"eval-{backend}{'-stochastic' if stochastic else ''}.json"


def evaluate_run(
    run: Path, trainer, params, seed: int, backend: str, episodes: int, workers: int = 1, stochastic: bool = False
) -> dict:
    """One backend's evaluation of a run's `params`, written to run/eval-<backend>.json and returned.
    Native raises ResetMismatch when the native envs differ from the run's."""
    from ate_jax.checkpoint import latest_step
    from ate_jax.runner import eval_key, seed_keys

    deterministic = not stochastic
    key = eval_key(seed_keys(seed)[1], deterministic)
    header = {
        "run": str(run),
        "env": trainer.config.env,
        "algo": trainer.config.algo,
        "seed": seed,
        "checkpoint_step": latest_step(run / "checkpoints"),
        "mode": "deterministic" if deterministic else "stochastic",
        "episodes": episodes,
        "success_definition": SUCCESS_DEFINITION,
    }
    t0 = time.perf_counter()
    if backend == "native":
        body = {"workers": workers, **run_native(trainer, params, episodes, workers, key, stochastic)}
    else:
        body = run_mjx(trainer, params, episodes, key, deterministic)
    result = {"backend": backend, **header, "wall_s": time.perf_counter() - t0, **body}
    (run / eval_file_name(backend, stochastic)).write_text(json.dumps(result, indent=1))
    return result


def main(argv=None) -> int:
    args = parse_args(argv)
    run = Path(args.run)
    try:
        check_inputs(run, args.backend)
        from experiments.analyze import load_run

        trainer, params, seed = load_run(run)
    except ValueError as e:  # UsageError, ConfigError and CheckpointError are ValueErrors
        return report(e, args.debug)
    from envs.metaworld.native import ResetMismatch

    results = {}
    for backend in backends(args.backend):
        try:
            results[backend] = evaluate_run(
                run, trainer, params, seed, backend, args.episodes, args.workers, args.stochastic
            )
        except ResetMismatch as e:
            print(f"error: {e}", file=sys.stderr)
            return EXIT_FAILED
    print(table(results, trainer.base_env.tasks.names))
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
