"""MJX's dense Cholesky factor and solves, unrolled in jnp: the `cholesky` env option.

A dense MJX model (ours: nv 10-16) factors a small SPD matrix through `jax.scipy.linalg.cho_factor` /
`cho_solve`: the mass matrix once per `mjx.step` (`smooth.factor_m`) and the Hessian in each Newton
iteration (`solver._update_gradient`). On the CPU those are LAPACK custom calls, and jaxlib 0.10's
batched LAPACK kernels split their batch over XLA's intra-op thread pool and wait for it from a thread
of that same pool (`ParallelBatchMap`): when every pool thread waits so, none is left to do the work,
and the program never returns. On a 2-core machine two factorisations running at once are enough (a
jitted scan of push-wall steps hangs: gdb shows both pool threads in `lapack_spotrf_ffi` ->
`ParallelBatchMap` -> `BlockingCounter::Wait`; 200 push-wall envs run, 500 hang; a public report says
jaxlib 0.11 runs those kernels inline, not checked here). `unrolled` writes the factor and the two
triangular solves entry by entry in jnp: no custom call, no blocking wait, and under vmap each entry is
one elementwise op over the batch. `lapack` leaves MJX as it is.

On a GPU, cuSOLVER's factor is a custom call that XLA cannot record into a command buffer, so a while loop
holding it (MJX's Newton solver, and the frame-skip loop around it) stays outside one even where XLA's flags
capture loops (`--xla_gpu_enable_command_buffer=...,WHILE`): the host then launches each iteration's kernels
and reads its predicate back. Unrolled, the whole env step is captured, and it steps faster than with cuSOLVER;
without captured loops it is slower (docs/benchmarks.md, H200: "The unrolled Cholesky and command buffers").
So `auto` (the default) picks `unrolled` where the step is traced for the CPU or where `XLA_FLAGS` capture while
loops, and `lapack` elsewhere; `experiments.bench` measures both on any backend
(`--envs push,push@cholesky=unrolled`).

MJX has no switch for this: `factor_and_solves` swaps the `jax` name seen by MJX's
`smooth` and `solver` modules for a view whose `scipy.linalg.cho_factor` / `cho_solve` are these,
for the duration of a trace (`envs.metaworld.mjx_swap`).
"""

from __future__ import annotations

import contextlib
import os

import jax
import jax.numpy as jnp

from envs.metaworld.mjx_swap import swapped_jax
from envs.xla_flags import command_buffers_capture_loops

CHOLESKY_KINDS = ("auto", "lapack", "unrolled")  # the env option's choices
_MJX_MODULES = ("smooth", "solver")  # the MJX modules that call cho_factor / cho_solve in a dense step


def check_cholesky(kind: str) -> None:
    if kind not in CHOLESKY_KINDS:
        raise ValueError(f"cholesky={kind!r}: expected one of {', '.join(CHOLESKY_KINDS)}")


def resolved(kind: str) -> str:
    """`auto` -> `unrolled` when jax traces for the CPU or XLA_FLAGS capture while loops in command buffers,
    else `lapack`; the others as they are."""
    check_cholesky(kind)
    if kind != "auto":
        return kind
    if jax.default_backend() == "cpu" or command_buffers_capture_loops(os.environ.get("XLA_FLAGS", "")):
        return "unrolled"
    return "lapack"


def _entries(a: jax.Array) -> list[list[jax.Array]]:
    """The n x n entries of a (..., n, n), each of shape (...)."""
    n = a.shape[-1]
    return [[a[..., i, j] for j in range(n)] for i in range(n)]


def _cholesky_entries(a: jax.Array) -> list[list[jax.Array | None]]:
    """Lower Cholesky factor of SPD a (..., n, n) entry by entry (None above the diagonal); NaN where a is not SPD.

    Entry by entry, so that under vmap every operation is one elementwise op over the whole batch: with the
    solve, 1.2-2.4x faster than LAPACK for 10 x 10 and 15 x 15 at 64-1024 matrices on the 2-core CPU
    (`python tools/diet_checks.py cholesky 15 64,256,1024`), at about 2 s more compile per call site."""
    a_ = _entries(a)
    n = len(a_)
    factor: list[list[jax.Array | None]] = [[None] * n for _ in range(n)]
    for j in range(n):
        diagonal = a_[j][j]
        for k in range(j):
            diagonal = diagonal - factor[j][k] * factor[j][k]
        factor[j][j] = jnp.sqrt(diagonal)
        inverse = 1.0 / factor[j][j]
        for i in range(j + 1, n):
            entry = a_[i][j]
            for k in range(j):
                entry = entry - factor[i][k] * factor[j][k]
            factor[i][j] = entry * inverse
    return factor


def cholesky_lower(a: jax.Array) -> jax.Array:
    """L with a = L L^T for SPD a (..., n, n), zero above the diagonal."""
    factor = _cholesky_entries(a)
    zero = jnp.zeros_like(a[..., 0, 0])
    return jnp.stack([jnp.stack([zero if e is None else e for e in row], axis=-1) for row in factor], axis=-2)


def _solve_factored(factor: jax.Array, rhs: jax.Array) -> jax.Array:
    """x with L L^T x = rhs, L (..., n, n) lower triangular, rhs (..., n, m): forward then back substitution."""
    l_ = _entries(factor)
    n = len(l_)
    y: list[jax.Array] = []
    for i in range(n):
        r = rhs[..., i, :]
        for k in range(i):
            r = r - l_[i][k][..., None] * y[k]
        y.append(r / l_[i][i][..., None])
    x: list[jax.Array | None] = [None] * n
    for i in reversed(range(n)):
        r = y[i]
        for k in range(i + 1, n):
            r = r - l_[k][i][..., None] * x[k]
        x[i] = r / l_[i][i][..., None]
    return jnp.stack(x, axis=-2)


def cho_factor(a: jax.Array, lower: bool = False, overwrite_a: bool = False, check_finite: bool = True):
    """`jax.scipy.linalg.cho_factor`'s contract (the factor's other triangle is zero)."""
    del overwrite_a, check_finite
    factor = cholesky_lower(a)
    return (factor if lower else jnp.swapaxes(factor, -1, -2)), lower


def cho_solve(c_and_lower, b: jax.Array, overwrite_b: bool = False, check_finite: bool = True) -> jax.Array:
    """`jax.scipy.linalg.cho_solve`'s contract: x with a x = b, a = L L^T, for b (n,) or (n, m)."""
    del overwrite_b, check_finite
    c, lower = c_and_lower
    factor = c if lower else jnp.swapaxes(c, -1, -2)
    vector = b.ndim == c.ndim - 1
    x = _solve_factored(factor, b[..., None] if vector else b)
    return x[..., 0] if vector else x


@contextlib.contextmanager
def factor_and_solves(kind: str):
    """While tracing inside: MJX's dense Cholesky factor / solves as `kind` says (see the module doc)."""
    if resolved(kind) == "lapack":
        yield
        return
    with swapped_jax(_MJX_MODULES, scipy_linalg={"cho_factor": cho_factor, "cho_solve": cho_solve}):
        yield
