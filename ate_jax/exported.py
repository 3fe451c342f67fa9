"""Traced programs kept on disk (`jax.export`), so a rerun or resume skips tracing as well as compiling.

jax's persistent compilation cache skips XLA's compile, but every process still traces and lowers
each program first: for MT5 about 50 s on the H100 host (five MJX scenes, traced one after another
because lowering holds the GIL; `ate_jax.programs.compiling_in_order`). Here the first process exports
each program's lowered module (StableHLO, serialized) under a key; a later one with the same key
deserializes it and lowers only a call of it, about a second, and the compilation cache then serves
the compile.

The key is what decides the traced program and is known without tracing: the trainer's config (env
name and options included), the program's name and its closed-over arrays (a fused sweep's
per-member adversary flags), the input tree and shapes, the jax / mujoco / metaworld versions, the
device kind and a hash of every file of the `ate_jax` and `envs` packages. Caller's contract: the
trainer's env is the one `envs.registry.build_env(trainer.config)` builds (the CLIs'), so the
config names it. Programs go in and out as flat leaf lists (their tree structures are ours; the
output's is pickled beside the module and read back by an unpickler that admits only pytree node
classes). An entry that cannot be read is traced again and rewritten.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import importlib.metadata
import json
import os
import pickle
import re
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np

FORMAT = 1
_PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "metaworld", "flax", "optax", "numpy")
# jax settings that change what a trace produces
_JAX_SETTINGS = (
    "jax_enable_x64",
    "jax_default_matmul_precision",
    "jax_threefry_partitionable",
    "jax_default_prng_impl",
    "jax_include_full_tracebacks_in_locations",
)
_SOURCE_PACKAGES = ("ate_jax", "envs")
# how long `ProgramExports.export_apart` waits for its workers: an MT5 part traces in 10-14 s on the H100 host and in
# 42-46 s with four at once on two CPU cores (docs/benchmarks.md)
APART_TIMEOUT_S = 300.0
# every program this process lowered from an entry an earlier process wrote, by name (`ProgramExports.lower`)
LOADED: collections.Counter = collections.Counter()


def available() -> bool:
    """Whether this jax can serialize exported programs (it needs the `flatbuffers` package)."""
    try:
        import flatbuffers  # noqa: F401
    except ImportError:
        return False
    return True


def source_digest() -> str:
    """sha256 over the path and bytes of every file (bytecode caches aside) of the packages whose code is traced."""
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent
    for package in _SOURCE_PACKAGES:
        for path in sorted((root / package).rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def _version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "absent"


def environment() -> dict[str, Any]:
    """What besides the config and the source decides a trace: versions, device, jax settings, XLA_FLAGS (an env
    may choose what it traces by them, as the Meta-World scenes' `cholesky=auto` does)."""
    device = jax.devices()[0]
    return {
        "format": FORMAT,
        "versions": {p: _version(p) for p in _PACKAGES},
        "device": [device.platform, device.device_kind],
        "settings": {name: str(getattr(jax.config, name, None)) for name in _JAX_SETTINGS},
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


# Packages whose classes may appear in a stored tree structure as its nodes (jax treedefs pickle as their node types)
_NODE_PACKAGES = ("ate_jax", "envs", "jax", "jaxlib", "optax", "flax", "chex", "mujoco", "builtins", "collections")


class _TreeUnpickler(pickle.Unpickler):
    """Reads what `_write` pickles (bytes, a dict and a PyTreeDef) and nothing that runs code: it
    resolves only classes of the packages above and jax's pytree registry, by plain names."""

    def find_class(self, module: str, name: str):
        if "." not in name and module.split(".")[0] in _NODE_PACKAGES:
            obj = super().find_class(module, name)
            if isinstance(obj, type) or (module, name) == ("jax._src.tree_util", "default_registry"):
                return obj
        raise pickle.UnpicklingError(f"{module}.{name}: not a pytree node type")


def _abstract(leaves) -> list[jax.ShapeDtypeStruct]:
    return [
        jax.ShapeDtypeStruct(np.shape(x), jax.dtypes.result_type(x), weak_type=bool(getattr(x, "weak_type", False)))
        for x in leaves
    ]


@dataclasses.dataclass
class FlatLowered:
    """A program lowered from its exported module: `compile()` and `out_info` as jax.stages.Lowered
    gives them, on the program's own trees (the module itself takes and gives flat leaves)."""

    lowered: Any  # jax.stages.Lowered of jit(exported.call) over the flat input leaves
    out_tree: Any

    @property
    def out_info(self):
        return jax.tree.unflatten(self.out_tree, self.lowered.out_info)

    def compile(self) -> Callable:
        compiled, out_tree = self.lowered.compile(), self.out_tree
        return lambda *args: jax.tree.unflatten(out_tree, compiled(*jax.tree.leaves(args)))


@dataclasses.dataclass(frozen=True)
class ApartJob:
    """A program for `ProgramExports.export_apart`: `build()` (picklable, e.g. a functools.partial of a
    module-level function) makes in a worker process the jitted program that the caller would lower
    as `lower(name, program, args, config, constants)`."""

    name: str
    build: Callable[[], Callable]
    args: tuple
    config: dict
    constants: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)


def _init_worker(settings: dict[str, Any]) -> None:
    # a worker only traces: the parent holds the accelerator's memory, so take none ahead
    os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    for name, value in settings.items():
        jax.config.update(name, value)


def _export_in_worker(build: Callable[[], Callable], in_tree, avals: list, path: str) -> float:
    t0 = time.perf_counter()
    ProgramExports._write(Path(path), ProgramExports._export(build(), in_tree, avals))
    return time.perf_counter() - t0


class ProgramExports:
    """Exported programs in `folder`, one file per key; `lower` is the entry point."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        self.environment = environment()
        self.source = source_digest()
        self.hits: list[
            str
        ] = []  # names of the programs loaded rather than traced, in order (those traced apart aside)
        self.traced_apart: set[str] = set()  # names of the programs `export_apart` traced
        self._apart_unread: set[Path] = set()  # their entries not lowered yet: the first lowering of each is no hit
        self.failures: dict[str, str] = {}  # programs that could not be exported: why

    def key(self, name: str, config: dict, constants: dict[str, np.ndarray], args: tuple) -> str:
        leaves, tree = jax.tree.flatten(args)
        identity = {
            "name": name,
            "config": config,
            "constants": {
                k: [str(v.dtype), list(v.shape), hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()]
                for k, v in sorted(constants.items())
            },
            "in_tree": str(tree),
            "in_avals": [[list(a.shape), str(a.dtype), a.weak_type] for a in _abstract(leaves)],
            "environment": self.environment,
            "source": self.source,
        }
        return hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()[:32]

    def path(self, name: str, args: tuple, config: dict, constants: dict[str, np.ndarray] | None = None) -> Path:
        """Where the entry of `name` with these inputs, config and constants is kept."""
        return (
            self.folder
            / f"{re.sub(r'[^A-Za-z0-9_.-]', '_', name)}-{self.key(name, config, constants or {}, args)}.exported"
        )

    def lower(
        self, name: str, program: Callable, args: tuple, config: dict, constants: dict[str, np.ndarray] | None = None
    ):
        """`program(*args)` (a jitted function; args: arrays or ShapeDtypeStructs) lowered from its
        exported module: read from the folder under its key, else traced, exported and written there.
        A program jax cannot export (a custom call it does not vouch for) is lowered as it is."""
        leaves, in_tree = jax.tree.flatten(args)
        path = self.path(name, args, config, constants)
        entry = self._read(path)
        if entry is None:
            try:
                entry = self._export(program, in_tree, leaves)
            except Exception as e:  # noqa: BLE001 - whatever stops the export, the plain lowering still serves
                self.failures[name] = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
                warnings.warn(
                    f"ate_jax.exported: {name} not exported ({self.failures[name]}); it is traced in every process"
                )
                return program.lower(*args)
            self._write(path, entry)
        elif path in self._apart_unread:
            self._apart_unread.discard(path)
        else:
            self.hits.append(name)
            LOADED[name] += 1
        exported, out_tree = entry
        return FlatLowered(jax.jit(exported.call).lower(*leaves), out_tree)

    def export_apart(
        self, jobs: list[ApartJob], processes: int, timeout_s: float = APART_TIMEOUT_S
    ) -> dict[str, float]:
        """Traces and writes at once, in up to `processes` spawned worker processes, the entries of `jobs`
        the folder lacks, so that `lower` then finds them. Tracing holds the GIL, so threads would trace
        one program at a time; processes trace one each. Returns each traced program's seconds in its
        worker (start-up aside), by name. A job whose worker fails, or gives no result within `timeout_s`
        of the start (a crashed worker gives none), is left to `lower`, with a warning; the workers are
        killed on the way out."""
        todo = [(job, self.path(job.name, job.args, job.config, job.constants)) for job in jobs]
        todo = [(job, path) for job, path in todo if not path.exists()]  # an unreadable entry: lower traces it again
        if not todo or processes < 1:
            return {}
        import multiprocessing

        settings = {
            name: getattr(jax.config, name)
            for name in (*_JAX_SETTINGS, "jax_platforms")
            if getattr(jax.config, name, None) is not None
        }
        seconds = {}
        deadline = time.monotonic() + timeout_s
        context = multiprocessing.get_context("spawn")  # jax's threads make a fork unsafe
        with context.Pool(
            min(processes, len(todo)), _init_worker, (settings,)
        ) as pool:  # leaving it terminates the workers
            results, paths = {}, {job.name: path for job, path in todo}
            for job, path in todo:
                leaves, in_tree = jax.tree.flatten(job.args)
                results[job.name] = pool.apply_async(
                    _export_in_worker, (job.build, in_tree, _abstract(leaves), str(path))
                )
            for name, result in results.items():
                try:
                    seconds[name] = result.get(max(0.0, deadline - time.monotonic()))
                    self.traced_apart.add(name)
                    self._apart_unread.add(paths[name])
                except multiprocessing.TimeoutError:
                    warnings.warn(
                        f"ate_jax.exported: {name} not traced apart (no result in {timeout_s:.0f} s); traced here"
                    )
                except Exception as e:  # noqa: BLE001 - lower traces it here instead
                    warnings.warn(
                        f"ate_jax.exported: {name} not traced apart ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); traced here"
                    )
        return seconds

    @staticmethod
    def _export(program: Callable, in_tree, leaves) -> tuple:
        out_trees = []

        def flat(*xs):
            out_leaves, out_tree = jax.tree.flatten(program(*jax.tree.unflatten(in_tree, xs)))
            out_trees.append(out_tree)
            return out_leaves

        exported = jax.export.export(jax.jit(flat))(*_abstract(leaves))
        return exported, out_trees[0]

    @staticmethod
    def _read(path: Path) -> tuple | None:
        try:
            with open(path, "rb") as f:
                stored = _TreeUnpickler(f).load()
            return jax.export.deserialize(bytearray(stored["module"])), stored["out_tree"]
        except Exception:  # absent, truncated, refused or from another jax: trace again, and _write replaces it
            return None

    @staticmethod
    def _write(path: Path, entry: tuple) -> None:
        exported, out_tree = entry
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("wb", dir=path.parent, delete=False, suffix=".tmp") as f:
            pickle.dump({"module": bytes(exported.serialize()), "out_tree": out_tree}, f)
        os.replace(f.name, path)  # atomic: a crash leaves no half-written entry
