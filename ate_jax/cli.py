"""What every entry point shares: one-line errors (exit 2) before anything is traced."""

from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path
from typing import Callable, NoReturn

from ate_jax.stopping import EXIT_USAGE


class UsageError(ValueError):
    """Bad command-line input; reported as one line, exit code 2."""


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one `error: ...` line (no usage block), exit code 2."""

    def error(self, message: str) -> NoReturn:
        print(f"error: {self.prog}: {message} (see --help)", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def programs_setting(text: str) -> str:
    """An argparse `type`: a `--programs` value (`ate_jax.config.check_programs`)."""
    from ate_jax.config import check_programs

    try:
        return check_programs(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def number(kind: type, minimum=0, strict: bool = True) -> Callable[[str], object]:
    """An argparse `type`: a finite int / float > minimum (>= with strict=False)."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r}: expected {'an integer' if kind is int else 'a number'}"
            ) from None
        if not (value == value and abs(value) != float("inf")) or (value <= minimum if strict else value < minimum):
            raise argparse.ArgumentTypeError(f"{text}: must be {'>' if strict else '>='} {minimum}")
        return value

    return parse


def report(error: BaseException, debug: bool) -> int:
    """Prints a caught input error as one line (with the traceback under --debug); returns exit code 2."""
    if debug:
        traceback.print_exc()
    print(f"error: {error}", file=sys.stderr)
    return EXIT_USAGE


COMPILE_CACHE_NAME = ".jax-cache"


def enable_compile_cache(results_root: Path) -> Path | None:
    """jax's persistent compilation cache in `results_root`/.jax-cache (the run folder's parent), so a
    rerun, a resume or another seed of the same shapes skips XLA compilation. An explicit
    JAX_COMPILATION_CACHE_DIR wins. Returns the folder used (None if left to the environment).

    XLA's own caches beside it stay off (unless JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES says otherwise): jax writes
    the autotune cache's absolute path into every program's cache key, so a cache moved to another folder or
    machine would miss on every program. A hit needs no autotuning anyway; only a miss loses it.

    Each op's location keeps its own source line, not the Python traceback that led to it (unless
    JAX_INCLUDE_FULL_TRACEBACKS_IN_LOCATIONS says otherwise): loading a GPU executable, a cache hit's whole cost,
    formats every instruction's metadata into XLA's trace annotations, and MJX's nested loops with full
    tracebacks make that most of the load."""
    import os

    import jax

    if not os.environ.get("JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES"):
        jax.config.update("jax_persistent_cache_enable_xla_caches", "none")
    if not os.environ.get("JAX_INCLUDE_FULL_TRACEBACKS_IN_LOCATIONS"):
        jax.config.update("jax_include_full_tracebacks_in_locations", False)
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return None
    folder = Path(results_root) / COMPILE_CACHE_NAME
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    return folder


def enable_program_caches(results_root: Path):
    """`enable_compile_cache`, and the exported programs (`ate_jax.exported`) in its folder's `exported/`,
    so a rerun or a resume skips tracing too (`ate_jax.programs.ChunkRunner`: the split programs, and the fused
    one on one device). Returns the ProgramExports, or None where jax can't serialize them
    (no `flatbuffers`). Only for trainers whose env is `envs.registry.build_env(config)`."""
    import jax

    from ate_jax import exported

    enable_compile_cache(results_root)
    folder = jax.config.jax_compilation_cache_dir
    return exported.ProgramExports(Path(folder) / "exported") if folder and exported.available() else None
