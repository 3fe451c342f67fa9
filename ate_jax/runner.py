"""The host loop: jitted chunks of iterations, with metrics, progress and checkpoints between them."""

from __future__ import annotations

import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ate_jax import checkpoint, distributed, plots
from ate_jax.config import Config, from_dict, to_dict
from ate_jax.evaluate import EvalResult, evaluate_program
from ate_jax.logging import CsvSink, Progress, TensorBoardSink, flatten_metrics
from ate_jax.programs import ChunkRunner
from ate_jax.stopping import StopControl
from ate_jax.train import Trainer, TrainState


def checkpoint_meta(trainer: Trainer, seed: int) -> dict:
    return {"env": trainer.config.env, "algo": trainer.config.algo, "seed": seed, "config": to_dict(trainer.config)}


EVAL_MODES = (("deterministic", True), ("stochastic", False))


def eval_key(key: jax.Array, deterministic: bool) -> jax.Array:
    return jax.random.fold_in(key, int(deterministic))


def eval_programs(networks, env, config: Config, members: bool = False) -> dict[str, tuple[object, int]]:
    """mode name -> (its `evaluate_program`, its episodes per task) for each of EVAL_MODES; one program (one
    compile) where the modes' episode counts (`Config.eval_episodes_in`) agree."""
    counts = {mode: config.eval_episodes_in(deterministic) for mode, deterministic in EVAL_MODES}
    programs = {n: evaluate_program(networks, env, n, members=members) for n in set(counts.values())}
    return {mode: (programs[n], n) for mode, n in counts.items()}


def eval_report(result: EvalResult, names, episodes: int) -> dict:
    """One mode's EvalResult (host arrays) of `episodes` per task as the summary's JSON."""
    return {
        "episodes": episodes,
        "return_mean": float(np.mean(result.return_mean)),
        "success_mean": float(np.mean(result.success)),
        "per_task": {
            task: {
                "return_mean": float(result.return_mean[k]),
                "return_std": float(result.return_std[k]),
                "success": float(result.success[k]),
                "episode_length": float(result.episode_length[k]),
            }
            for k, task in enumerate(names)
        },
    }


def evaluate_policy(trainer: Trainer, params, key: jax.Array) -> dict:
    """Deterministic (encoder mean, mean action) and stochastic evaluation, per task."""
    programs = eval_programs(trainer.networks, trainer.base_env, trainer.config)
    out = {}
    for mode, deterministic in EVAL_MODES:
        evaluate, episodes = programs[mode]
        result, _ = evaluate(params, eval_key(key, deterministic), jnp.asarray(deterministic))
        out[mode] = eval_report(jax.device_get(result), trainer.base_env.tasks.names, episodes)
    return out


@dataclasses.dataclass
class LoopEnd:
    state: TrainState  # the last good state (after `done` iterations)
    done: int
    stopped: str | None  # None: finished; "time limit" / "SIGINT" / "SIGTERM": resumable; "non-finite": failed


def train_in_chunks(
    run_chunk, state, start: int, n_epochs: int, log_every: int, every: int, on_chunk, save, stop: StopControl | None
) -> LoopEnd:
    """The host loop shared by single runs and sweeps: jitted chunks of `log_every` iterations from `start`.

    `on_chunk(host metrics, done before the chunk)` writes the rows and returns True when the
    chunk went non-finite: its state is dropped and the last good one checkpointed. `save(state,
    done)` runs every `every` iterations, at the end and when `stop` asks, always at a chunk
    boundary: chunks of a resumed run are those of an uninterrupted one, hence bitwise equal on CPU.
    """
    done = last_saved = start
    while done < n_epochs:
        n = min(log_every, n_epochs - done)
        new_state, metrics = run_chunk(state, n)
        if on_chunk(distributed.to_host(metrics), done):
            if done > last_saved:
                save(state, done)
            return LoopEnd(state, done, "non-finite")
        state, done = new_state, done + n
        reason = stop.reason() if stop is not None and done < n_epochs else None  # a finished run is not interrupted
        reason = distributed.agree(reason)  # several processes: process 0's, so all leave at the same chunk
        if done - last_saved >= every or done == n_epochs or reason:
            save(state, done)
            last_saved = done
        if reason:
            return LoopEnd(state, done, reason)
    return LoopEnd(state, done, None)


# Metrics.finite's groups in causal order (a bad reward spoils the losses, then gradients, then parameters)
FINITE_WORDS = {"rollout": "from the env", "loss": "loss", "grad": "gradient", "params": "parameters"}


def non_finite_quantities(row: dict[str, float]) -> list[str]:
    """Names of the quantities flagged non-finite in a metric row, cause first: 'reward from the env', ..., 'policy parameters'."""
    flagged = [
        key.split("/")[1:]
        for key, value in row.items()
        if key.startswith("finite/") and key.count("/") == 2 and not value
    ]
    order = list(FINITE_WORDS)
    flagged.sort(key=lambda parts: order.index(parts[0]) if parts[0] in order else len(order))
    return [f"{name} {FINITE_WORDS.get(group, group)}" for group, name in flagged]


def first_non_finite(rows: list[dict[str, float]]) -> tuple[int, str] | None:
    """(iteration, 'non-finite at iteration N: <quantities>') of the first row that is not all finite."""
    for row in rows:
        if not row["all_finite"]:
            quantities = non_finite_quantities(row) or ["a logged metric"]
            return int(row["iteration"]), f"non-finite at iteration {int(row['iteration'])}: {', '.join(quantities)}"
    return None


def resume_rows(
    out: Path, like: TrainState, expect: dict, step: int | None = None
) -> tuple[TrainState, list[dict[str, float]]]:
    """The checkpoint of run folder `out` at `step` and its metric rows; metrics.csv rewritten to match.

    By default the latest readable step: an unreadable one (truncated or overwritten files) is set aside as
    `<step>.unreadable` with a one-line warning and the step before it is taken; only where none is readable
    does the last CheckpointUnreadable propagate."""
    folder = out / "checkpoints"
    candidates = [step] if step is not None else (checkpoint.all_steps(folder)[::-1] or [None])
    for i, candidate in enumerate(candidates):
        try:
            state, meta = checkpoint.restore(folder, like, expect, candidate)
            rows = checkpoint.restore_rows(folder, meta)
            break
        except checkpoint.CheckpointUnreadable as e:
            if i + 1 == len(candidates):
                raise
            if distributed.is_writer():
                checkpoint.set_aside(folder, candidate)
            print(f"warning: {e}; set aside, resuming from checkpoint {candidates[i + 1]}", file=sys.stderr)
    if distributed.is_writer():
        (out / "metrics.csv").unlink(missing_ok=True)
        sink = CsvSink(out / "metrics.csv")
        sink.write(rows)
        sink.close()
    return state, rows


def run_training(
    trainer: Trainer,
    seed: int,
    out: Path,
    checkpoint_every: int | None = None,
    initial: tuple[TrainState, list[dict]] | None = None,
    stop: StopControl | None = None,
    shard: bool = False,
    programs: str = "auto",
    exports=None,
) -> dict:
    """Trains `trainer.config.n_epochs` iterations from `seed`, writing the run folder `out`; or,
    given `initial` = (state, metric rows) from `resume_rows`, continues that run. Stops early when
    `stop` asks. With `shard` (and several devices where the rollout's episodes divide evenly), the
    episodes are spread over all devices (`distributed.env_sharding`), the state replicated.
    `programs`: how a chunk compiles (`ate_jax.programs`: auto, fused or split); `exports`: the
    ProgramExports its split programs load from and save to (`ate_jax.exported`). Only
    process 0 writes files. Returns the summary (also summary.json)."""
    c = trainer.config
    out = Path(out)
    names = trainer.base_env.tasks.names
    meta = checkpoint_meta(trainer, seed)
    k_train, k_eval = seed_keys(seed)
    if initial is None:
        state: TrainState = jax.jit(trainer.init)(k_train)
        rows: list[dict[str, float]] = []
        write_run_config(out, trainer, meta)
    else:
        state, rows = initial[0], list(initial[1])
    if shard and trainer.env_sharding is None:
        trainer = dataclasses.replace(trainer, env_sharding=distributed.env_sharding(trainer.env.n_envs))
    if trainer.env_sharding is not None:
        state = distributed.place(state, distributed.replicated(trainer.env_sharding))
    run = ChunkRunner(trainer, programs, exports=exports)
    csv_sink, tb_sink = CsvSink(out / "metrics.csv"), TensorBoardSink(out / "tb")
    progress = Progress(c.n_epochs, c.env_steps_per_iteration)
    failure: list[str] = []

    prior_wall = wall_before(rows)

    def on_chunk(metrics, done: int) -> bool:
        chunk_rows = metric_rows(metrics, names, done, prior_wall + time.perf_counter() - t_start)
        bad = first_non_finite(chunk_rows)
        if bad:  # rows up to the first bad iteration only
            chunk_rows = [r for r in chunk_rows if r["iteration"] <= bad[0]]
            failure.append(bad[1])
        rows.extend(chunk_rows)
        csv_sink.write(chunk_rows)
        tb_sink.write(chunk_rows)
        progress.update(chunk_rows[-1]["iteration"], chunk_rows[-1])
        return bool(bad)

    def save(state, done: int) -> None:
        checkpoint.save(out / "checkpoints", done, state, meta, rows[:done])  # process 0 writes

    t_start = time.perf_counter()
    if len(rows) < c.n_epochs:  # the compile line comes once the last program has compiled
        run.start_compile(state, report=lambda line: print(line, flush=True))
    try:
        end = train_in_chunks(
            run, state, len(rows), c.n_epochs, c.log_every, checkpoint_every or 10 * c.log_every, on_chunk, save, stop
        )
    finally:
        csv_sink.close()
        tb_sink.close()
    wall_s = prior_wall + time.perf_counter() - t_start
    stopped = failure[0] if end.stopped == "non-finite" else end.stopped
    if distributed.is_writer():
        plots.learning_curve(rows, names, out / "learning_curve.png", f"{c.env} {c.algo} seed {seed}")
    params = (
        distributed.to_host(end.state.params) if jax.process_count() > 1 else end.state.params
    )  # each host evaluates on its own devices
    evaluation = evaluate_policy(trainer, params, k_eval) if end.stopped is None else None
    return write_summary(out, c, seed, rows, wall_s, stopped, evaluation, {"status": run_status(end.stopped)})


def run_status(stopped: str | None) -> str:
    return "done" if stopped is None else "failed" if stopped == "non-finite" else "interrupted"


def read_run_config(run: Path, flag: str) -> tuple[dict, Config, int]:
    """(config.json's contents, its Config, its seed) of a run folder; ValueError naming `flag` on bad input."""
    if not run.is_dir():
        raise ValueError(f"{flag} {run}: not a folder")
    config_file = run / "config.json"
    if not config_file.is_file():
        raise ValueError(f"{flag} {run}: no config.json (not a run folder)")
    try:
        saved = json.loads(config_file.read_text())
        config, seed = from_dict(saved["config"]), saved["seed"]
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError) as e:
        raise ValueError(f"{flag} {run}: config.json unreadable ({type(e).__name__})") from None
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"{flag} {run}: config.json seed={seed!r}, expected an integer >= 0")
    return saved, config, seed


def seed_keys(seed: int) -> tuple[jax.Array, jax.Array]:
    """(training key, evaluation key) of a seed: the same in a single run and a sweep member."""
    k_train, k_eval = jax.random.split(jax.random.PRNGKey(seed))
    return k_train, k_eval


def write_run_config(out: Path, trainer: Trainer, meta: dict, extra: dict | None = None) -> None:
    names = trainer.base_env.tasks.names
    info = {
        **meta,
        "derived": dataclasses.asdict(trainer.derived),
        "tasks": list(names),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
    }
    if jax.process_count() > 1:
        info["processes"] = jax.process_count()
    if not distributed.is_writer():
        return
    (out / "config.json").write_text(json.dumps({**info, **(extra or {})}, indent=1))


def wall_before(rows: list[dict[str, float]]) -> float:
    """The training time of the processes that wrote `rows` (restored on resume): wall_s adds up over resumes."""
    return rows[-1]["wall_s"] if rows else 0.0


def metric_rows(metrics, names, done: int, wall_s: float) -> list[dict[str, float]]:
    """A chunk's stacked Metrics (host or device, [n] leading) as CSV rows numbered from `done` + 1."""
    rows = flatten_metrics(metrics, names)
    for i, row in enumerate(rows):
        row["iteration"] = done + i + 1
        row["env_steps"] = int(row["env_steps"])
        row["wall_s"] = wall_s
    return rows


def write_summary(
    out: Path,
    c,
    seed: int,
    rows: list[dict],
    wall_s: float,
    stopped: str | None,
    evaluation: dict | None,
    extra: dict | None = None,
) -> dict:
    summary = {
        "run_dir": str(out),
        "env": c.env,
        "algo": c.algo,
        "seed": seed,
        "iterations": int(rows[-1]["iteration"]) if rows else 0,
        "env_steps": int(rows[-1]["env_steps"]) if rows else 0,
        "wall_s": wall_s,
        "machine": {
            "backend": jax.default_backend(),
            "device": str(jax.devices()[0].device_kind),
            "host": platform.node(),
        },
        "stopped": stopped,
        "train_return_mean": rows[-1]["train_return/mean"] if rows else None,
        "train_success_mean": rows[-1]["train_success/mean"] if rows else None,
        "eval_return_mean": evaluation["deterministic"]["return_mean"] if evaluation else None,
        "eval_success_mean": evaluation["deterministic"]["success_mean"] if evaluation else None,
        "eval": evaluation,
        **(extra or {}),
    }
    if distributed.is_writer():
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
