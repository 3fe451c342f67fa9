"""Orbax save / restore of the whole TrainState (optimizer states included).

A checkpoint folder holds one orbax step per save (`<dir>/<iteration>/`) with
the state, the metric rows written so far (a float64 array; their column
names in the meta) and a JSON `meta` item: schema version, env, algo and the
config, checked on restore so a checkpoint from another env or config schema
is refused with a clear message. Orbax writes each step to a temporary folder
and renames it when complete, so a crash never leaves a half-written step.
Everything is read as arrays or JSON: nothing is unpickled.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

SCHEMA_VERSION = 3  # 2: TrainState.hyper (traced hyperparameters); 3: metric rows and finite flags
INT_COLUMNS = ("iteration", "env_steps")


class CheckpointError(ValueError):
    pass


class CheckpointUnreadable(CheckpointError):
    """A step whose files cannot be read (truncated, overwritten): an earlier step may still serve."""


def _manager(directory: str | os.PathLike, max_to_keep: int | None = 2) -> ocp.CheckpointManager:
    extra = {}
    if jax.process_count() > 1:  # host arrays only: each process reads (and process 0 writes) on its own, no barriers
        me = jax.process_index()
        extra["multiprocessing_options"] = ocp.options.MultiprocessingOptions(primary_host=me, active_processes={me})
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True, **extra)
    return ocp.CheckpointManager(Path(directory).absolute(), options=options)


def _rows_array(rows: list[dict[str, float]]) -> tuple[list[str], np.ndarray]:
    columns = list(rows[0]) if rows else []
    return columns, np.asarray([[row[c] for c in columns] for row in rows], np.float64).reshape(len(rows), len(columns))


def save(
    directory: str | os.PathLike, step: int, state: Any, meta: dict, rows: list[dict[str, float]] | None = None
) -> None:
    """Saves `state` (and the metric `rows` of iterations 1..step) as step `step`; blocks until written.

    Arrays are saved from the host, without their device placement, so a checkpoint written on a GPU
    or by a sharded sweep restores on any machine. With several processes every process calls this
    (arrays spread over hosts are gathered: a collective) and process 0 writes."""
    from ate_jax.distributed import is_writer, to_host

    state = to_host(state)
    if not is_writer():
        return
    manager = _manager(directory)
    columns, values = _rows_array(rows or [])
    meta = {**meta, "schema_version": SCHEMA_VERSION, "step": int(step), "metric_columns": columns}
    items = dict(
        state=ocp.args.StandardSave(state), rows=ocp.args.StandardSave({"rows": values}), meta=ocp.args.JsonSave(meta)
    )
    manager.save(step, args=ocp.args.Composite(**items), force=True)
    manager.wait_until_finished()
    manager.close()


def latest_step(directory: str | os.PathLike) -> int | None:
    if not Path(directory).is_dir():
        return None
    manager = _manager(directory)
    step = manager.latest_step()
    manager.close()
    return step


def all_steps(directory: str | os.PathLike) -> list[int]:
    """The saved steps, oldest first ([] where there is no folder)."""
    if not Path(directory).is_dir():
        return []
    manager = _manager(directory)
    steps = sorted(manager.all_steps())
    manager.close()
    return steps


def set_aside(directory: str | os.PathLike, step: int) -> Path:
    """Renames an unreadable step's folder to `<step>.unreadable` (kept, but no longer a step), so training
    can write that step again."""
    folder = Path(directory) / str(step)
    target = folder.with_name(f"{step}.unreadable")
    n = 1
    while target.exists():
        target, n = folder.with_name(f"{step}.unreadable.{n}"), n + 1
    folder.rename(target)
    return target


def read_meta(directory: str | os.PathLike, expect: dict, step: int | None = None) -> dict:
    """The meta of the checkpoint at `step` (default the latest), checked against `expect` and the
    schema version; CheckpointError naming what is wrong. Reads no arrays."""
    if not Path(directory).is_dir():
        raise CheckpointError(f"checkpoint folder {directory} does not exist")
    manager = _manager(directory)
    try:
        step = manager.latest_step() if step is None else step
        if step is None:
            raise CheckpointError(f"checkpoint folder {directory} holds no checkpoint")
        try:
            meta = manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta
        except Exception as e:  # orbax raises many types for unreadable files
            raise CheckpointUnreadable(
                f"checkpoint {directory}/{step}: metadata unreadable ({type(e).__name__})"
            ) from None
    finally:
        manager.close()
    if not isinstance(meta, dict) or meta.get("schema_version") != SCHEMA_VERSION:
        version = meta.get("schema_version") if isinstance(meta, dict) else None
        raise CheckpointError(
            f"checkpoint {directory}/{step}: schema version {version}, expected {SCHEMA_VERSION} (written by another version of ate-jax)"
        )
    for key, value in expect.items():
        if meta.get(key) != value:
            if key == "config" and isinstance(meta.get(key), dict):
                fields = sorted(k for k in set(value) | set(meta[key]) if meta[key].get(k) != value.get(k))
                shown = f"written with another config (differs in {', '.join(fields)})"
            else:
                shown = f"{key}={meta.get(key)!r}, expected {value!r}"
            raise CheckpointError(f"checkpoint {directory}/{step}: {shown}")
    return meta


def restore(directory: str | os.PathLike, like: Any, expect: dict, step: int | None = None) -> tuple[Any, dict]:
    """Restores the state shaped like `like` (arrays or ShapeDtypeStructs, e.g. from jax.eval_shape);
    `expect` keys (env, algo, ...) must match the saved meta."""
    meta = read_meta(directory, expect, step)
    step = meta.get("step", step)
    manager = _manager(directory)
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)

    try:
        state = manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract))).state
        if getattr(like, "visited", None) is not None and state.visited is None:
            # written before TrainState.visited (orbax gives the missing leaf as None): no cell visited yet
            state = state.replace(visited=jnp.zeros(like.visited.shape, like.visited.dtype))
    except Exception as e:
        raise CheckpointUnreadable(
            f"checkpoint {directory}/{step}: state unreadable or of another shape ({type(e).__name__})"
        ) from None
    finally:
        manager.close()
    return state, meta


def restore_rows(directory: str | os.PathLike, meta: dict) -> list[dict[str, float]]:
    """The metric rows saved with the checkpoint of `meta` (from `restore`)."""
    manager = _manager(directory)
    step = meta["step"]
    try:
        values = np.asarray(
            manager.restore(step, args=ocp.args.Composite(rows=ocp.args.StandardRestore())).rows["rows"]
        )
    except Exception as e:
        raise CheckpointUnreadable(
            f"checkpoint {directory}/{step}: metric rows unreadable ({type(e).__name__})"
        ) from None
    finally:
        manager.close()
    columns = meta["metric_columns"]
    if values.shape != (values.shape[0], len(columns)) or values.shape[0] != step:
        raise CheckpointError(
            f"checkpoint {directory}/{step}: {values.shape[0]} metric rows of {values.shape[-1]} columns, expected {step} of {len(columns)}"
        )
    return [{c: (int(v) if c in INT_COLUMNS else float(v)) for c, v in zip(columns, row)} for row in values]
