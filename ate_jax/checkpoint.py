"""Orbax save / restore of the whole TrainState (optimizer states included).

A checkpoint folder holds one orbax step per save (`<dir>/<iteration>/`) with
the state and a JSON `meta` item: schema version, env, algo and the config,
checked on restore so a checkpoint from another env or config schema is
refused with a clear message. Orbax writes each step to a temporary folder
and renames it when complete, so a crash never leaves a half-written step.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp

SCHEMA_VERSION = 2  # 2: TrainState.hyper (traced hyperparameters)


class CheckpointError(ValueError):
    pass


def _manager(directory: str | os.PathLike, max_to_keep: int | None = 2) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
    return ocp.CheckpointManager(Path(directory).absolute(), options=options)


def save(directory: str | os.PathLike, step: int, state: Any, meta: dict) -> None:
    """Saves `state` as step `step`; blocks until written."""
    manager = _manager(directory)
    meta = {**meta, "schema_version": SCHEMA_VERSION}
    manager.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta)), force=True)
    manager.wait_until_finished()
    manager.close()


def latest_step(directory: str | os.PathLike) -> int | None:
    if not Path(directory).is_dir():
        return None
    manager = _manager(directory)
    step = manager.latest_step()
    manager.close()
    return step


def restore(directory: str | os.PathLike, like: Any, expect: dict, step: int | None = None) -> tuple[Any, dict]:
    """Restores the state shaped like `like`; `expect` keys (env, algo, ...) must match the saved meta."""
    if not Path(directory).is_dir():
        raise CheckpointError(f"checkpoint folder {directory} does not exist")
    manager = _manager(directory)
    step = manager.latest_step() if step is None else step
    if step is None:
        raise CheckpointError(f"checkpoint folder {directory} holds no checkpoint")
    try:
        meta = manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta
    except Exception as e:  # orbax raises many types for unreadable files
        raise CheckpointError(f"checkpoint {directory}/{step}: metadata unreadable ({type(e).__name__})") from None
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise CheckpointError(f"checkpoint {directory}/{step}: schema version {meta.get('schema_version')}, expected {SCHEMA_VERSION}")
    for key, value in expect.items():
        if meta.get(key) != value:
            raise CheckpointError(f"checkpoint {directory}/{step}: {key}={meta.get(key)!r}, expected {value!r}")
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
    try:
        state = manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract))).state
    except Exception as e:
        raise CheckpointError(f"checkpoint {directory}/{step}: state unreadable or of another shape ({type(e).__name__}: {e})") from None
    manager.close()
    return state, meta
