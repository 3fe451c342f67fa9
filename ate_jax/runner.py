"""The host loop: jitted chunks of iterations, with metrics, progress and checkpoints between them."""
from __future__ import annotations

import dataclasses
import json
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ate_jax import checkpoint, plots
from ate_jax.config import to_dict
from ate_jax.evaluate import EvalResult, make_evaluate
from ate_jax.logging import CsvSink, Progress, TensorBoardSink, flatten_metrics
from ate_jax.train import Trainer, TrainState


def checkpoint_meta(trainer: Trainer, seed: int) -> dict:
    return {"env": trainer.config.env, "algo": trainer.config.algo, "seed": seed, "config": to_dict(trainer.config)}


EVAL_MODES = (("deterministic", True), ("stochastic", False))


def eval_key(key: jax.Array, deterministic: bool) -> jax.Array:
    return jax.random.fold_in(key, int(deterministic))


def eval_report(result: EvalResult, names) -> dict:
    """One mode's EvalResult (host arrays) as the summary's JSON."""
    return {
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
    evaluate = jax.jit(make_evaluate(trainer.networks, trainer.base_env, trainer.config.eval_episodes))
    out = {}
    for mode, deterministic in EVAL_MODES:
        result, _ = evaluate(params, eval_key(key, deterministic), jnp.asarray(deterministic))
        out[mode] = eval_report(jax.device_get(result), trainer.base_env.tasks.names)
    return out


def run_training(trainer: Trainer, seed: int, out: Path, checkpoint_every: int | None = None) -> dict:
    """Trains `trainer.config.n_epochs` iterations from `seed`, writing the run folder `out`."""
    c = trainer.config
    out = Path(out)
    names = trainer.base_env.tasks.names
    meta = checkpoint_meta(trainer, seed)
    write_run_config(out, trainer, meta)
    k_train, k_eval = seed_keys(seed)
    state: TrainState = jax.jit(trainer.init)(k_train)
    run = jax.jit(trainer.run, static_argnums=1)
    csv_sink, tb_sink = CsvSink(out / "metrics.csv"), TensorBoardSink(out / "tb")
    progress = Progress(c.n_epochs, c.batch_size)
    every = checkpoint_every or 10 * c.log_every
    t_start = time.perf_counter()
    rows: list[dict[str, float]] = []
    done, last_saved, stopped = 0, 0, None
    try:
        while done < c.n_epochs:
            n = min(c.log_every, c.n_epochs - done)
            state, metrics = run(state, n)
            chunk_rows = metric_rows(metrics, names, done, time.perf_counter() - t_start)
            done += n
            rows += chunk_rows
            csv_sink.write(chunk_rows)
            tb_sink.write(chunk_rows)
            progress.update(done, chunk_rows[-1])
            if not all(r["all_finite"] for r in chunk_rows):
                stopped = "non-finite loss or parameter"
                print(f"stopping: {stopped} in iterations {done - n + 1}..{done}; last good checkpoint kept")
                break
            if done - last_saved >= every or done == c.n_epochs:
                checkpoint.save(out / "checkpoints", done, state, meta)
                last_saved = done
    finally:
        csv_sink.close()
        tb_sink.close()
    wall_s = time.perf_counter() - t_start
    plots.learning_curve(rows, names, out / "learning_curve.png", f"{c.env} {c.algo} seed {seed}")
    evaluation = evaluate_policy(trainer, state.params, k_eval) if stopped is None else None
    return write_summary(out, c, seed, rows, wall_s, stopped, evaluation)


def seed_keys(seed: int) -> tuple[jax.Array, jax.Array]:
    """(training key, evaluation key) of a seed: the same in a single run and a sweep member."""
    k_train, k_eval = jax.random.split(jax.random.PRNGKey(seed))
    return k_train, k_eval


def write_run_config(out: Path, trainer: Trainer, meta: dict, extra: dict | None = None) -> None:
    names = trainer.base_env.tasks.names
    info = {**meta, "derived": dataclasses.asdict(trainer.derived), "tasks": list(names), "jax": jax.__version__, "backend": jax.default_backend()}
    (out / "config.json").write_text(json.dumps({**info, **(extra or {})}, indent=1))


def metric_rows(metrics, names, done: int, wall_s: float) -> list[dict[str, float]]:
    """A chunk's stacked Metrics (host or device, [n] leading) as CSV rows numbered from `done` + 1."""
    rows = flatten_metrics(metrics, names)
    for i, row in enumerate(rows):
        row["iteration"] = done + i + 1
        row["env_steps"] = int(row["env_steps"])
        row["wall_s"] = wall_s
    return rows


def write_summary(out: Path, c, seed: int, rows: list[dict], wall_s: float, stopped: str | None, evaluation: dict | None, extra: dict | None = None) -> dict:
    summary = {
        "run_dir": str(out),
        "env": c.env,
        "algo": c.algo,
        "seed": seed,
        "iterations": int(rows[-1]["iteration"]) if rows else 0,
        "env_steps": int(rows[-1]["env_steps"]) if rows else 0,
        "wall_s": wall_s,
        "machine": {"backend": jax.default_backend(), "device": str(jax.devices()[0].device_kind), "host": platform.node()},
        "stopped": stopped,
        "train_return_mean": rows[-1]["train_return/mean"] if rows else None,
        "train_success_mean": rows[-1]["train_success/mean"] if rows else None,
        "eval_return_mean": evaluation["deterministic"]["return_mean"] if evaluation else None,
        "eval_success_mean": evaluation["deterministic"]["success_mean"] if evaluation else None,
        "eval": evaluation,
        **(extra or {}),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
