"""Metric sinks (CSV, TensorBoard) and progress lines, fed between jitted chunks."""

from __future__ import annotations

import csv
import math
import sys
import time
from pathlib import Path
from typing import Any, Iterable

import jax
import numpy as np

from ate_jax.distributed import is_writer


def _key_name(entry) -> str:
    for attr in ("name", "key", "idx"):
        if hasattr(entry, attr):
            return str(getattr(entry, attr))
    return str(entry)


def flatten_metrics(metrics: Any, task_names: Iterable[str]) -> list[dict[str, float]]:
    """Stacked Metrics pytree (leading axis = iterations) -> one flat dict per iteration.

    Leaves of shape [n, K] become `<name>/<task>` columns; names are the pytree
    path joined by '/', e.g. `protagonist/surrogate/clip_fraction`.
    """
    tasks = list(task_names)
    leaves, _ = jax.tree_util.tree_flatten_with_path(jax.device_get(metrics))
    columns: dict[str, np.ndarray] = {}
    for path, value in leaves:
        name = "/".join(_key_name(p) for p in path)
        value = np.asarray(value)
        if value.ndim == 2 and value.shape[1] == len(tasks):
            for k, task in enumerate(tasks):
                columns[f"{name}/{task}"] = value[:, k]
            columns[f"{name}/mean"] = value.mean(axis=1)
        else:
            columns[name] = value.reshape(value.shape[0], -1).mean(axis=1)
    n = len(next(iter(columns.values())))
    return [{k: float(v[i]) for k, v in columns.items()} for i in range(n)]


def _header(path: Path) -> list[str]:
    with open(path, newline="") as f:
        return next(csv.reader(f))


class CsvSink:
    """metrics.csv, one row per iteration; flushed after each chunk (nothing lost on a crash).
    A no-op on processes other than 0."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._writer = None
        self._file = None
        self._active = is_writer()

    def write(self, rows: list[dict[str, float]]) -> None:
        if not rows or not self._active:
            return
        if self._writer is None:
            new = not self.path.exists() or self.path.stat().st_size == 0
            # a resumed run keeps the file's columns: a column added since is not written, one dropped is empty
            fields = list(rows[0]) if new else _header(self.path)
            self._file = open(self.path, "a", newline="")
            self._writer = csv.DictWriter(self._file, fieldnames=fields, extrasaction="ignore")
            if new:
                self._writer.writeheader()
        self._writer.writerows(rows)
        self._file.flush()

    def close(self) -> None:
        if self._file:
            self._file.close()


class TensorBoardSink:
    """TensorBoard scalar events, written with tensorboard's own writer (no TensorFlow). A no-op
    on processes other than 0."""

    def __init__(self, logdir: Path):
        self._writer = None
        if not is_writer():
            return
        from tensorboard.compat.proto import event_pb2, summary_pb2
        from tensorboard.summary.writer.event_file_writer import EventFileWriter

        self._event, self._summary = event_pb2.Event, summary_pb2.Summary
        self._writer = EventFileWriter(str(logdir))

    def write(self, rows: list[dict[str, float]], step_key: str = "env_steps") -> None:
        if self._writer is None:
            return
        for row in rows:
            values = [
                self._summary.Value(tag=k, simple_value=v) for k, v in row.items() if k != step_key and math.isfinite(v)
            ]
            self._writer.add_event(
                self._event(wall_time=time.time(), step=int(row[step_key]), summary=self._summary(value=values))
            )
        self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()


def _duration(seconds: float) -> str:
    seconds = int(max(seconds, 0))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """One line per chunk: iteration, env steps, return, success, env-steps/s, ETA."""

    def __init__(self, total_iterations: int, steps_per_iteration: int, stream=None, prefix: str = ""):
        self.prefix = prefix
        self.total = total_iterations
        self.steps_per_iteration = steps_per_iteration
        self.stream = stream
        self._start = time.perf_counter()
        self._first_done = None  # iterations done when timing started (after compile)
        self._t_first = None

    def update(self, iteration: int, row: dict[str, float]) -> str:
        now = time.perf_counter()
        if self._first_done is None:  # first chunk includes compilation: time from its end
            self._first_done, self._t_first = iteration, now
            rate = float("nan")
        else:
            rate = (iteration - self._first_done) * self.steps_per_iteration / max(now - self._t_first, 1e-9)
        eta = (self.total - iteration) * self.steps_per_iteration / rate if rate == rate and rate > 0 else float("nan")
        line = self.prefix + (
            f"iter {iteration:>5d}/{self.total}  env_steps {int(row['env_steps']):>10,d}  "
            f"return {row['train_return/mean']:9.2f}  success {row['train_success/mean']:.2f}  "
            f"{f'{rate:,.0f}' if rate == rate else '-':>10} steps/s  elapsed {_duration(now - self._start)}  "
            f"ETA {_duration(eta) if eta == eta else '?'}"
        )
        print(line, file=self.stream or sys.stdout, flush=True)  # sys.stdout as it is now (tests swap it)
        return line
