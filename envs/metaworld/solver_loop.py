"""MJX's constraint solver with its outer loop of fixed length: the `solver_loop` env option.

`mjx.step` runs the Newton solver's iterations in a `lax.while_loop` that stops once every env has
converged or `opt.iterations` is reached. On a GPU, XLA reads a data-dependent loop's condition back
to the host each iteration (jax issue 2491; unless command buffers capture the loop): the host waits
for the device to drain its queue, reads one flag and then launches the next iteration's kernels. With few envs, where an MJX step is bound by launches, those
round trips serialise the step. `solver_loop="scan"` traces that loop as MJX's own line search is
traced, a `lax.scan` of `opt.iterations` steps that turn into no-ops after convergence
(`mujoco.mjx._src.solver._while_loop_scan`; mujoco PR 3264 proposes the same switch for autodiff):
a trip count known at compile time, no host round trip. The numbers are the while loop's
(tests/test_solver_loop.py). The price: under vmap a no-op is a select, so every env pays for
`opt.iterations` iterations even when all have converged sooner. `experiments.bench` measures both
(`--envs push,push@solver_loop=scan`).

MJX has no switch for this, so `scan` swaps the `jax` name seen by MJX's solver module for a view
whose `lax.while_loop` is the scan, for the duration of a trace (`fixed_iterations`, through
`envs.metaworld.mjx_swap`).
"""

from __future__ import annotations

import contextlib

from envs.metaworld.mjx_swap import swapped_jax

SOLVER_LOOPS = ("while", "scan")  # the env option's choices; while: MJX as it is


def check_solver_loop(kind: str) -> None:
    if kind not in SOLVER_LOOPS:
        raise ValueError(f"solver_loop={kind!r}: expected one of {', '.join(SOLVER_LOOPS)}")


@contextlib.contextmanager
def fixed_iterations(kind: str, iterations: int):
    """While tracing inside: MJX's solver loop as `kind` says (`while`: unchanged; `scan`: a scan of
    `iterations`, the model's `opt.iterations`)."""
    check_solver_loop(kind)
    if kind == "while" or iterations <= 1:  # MJX runs a single iteration without any loop
        yield
        return
    from mujoco.mjx._src import solver

    def scan_while(cond_fun, body_fun, init_val):
        return solver._while_loop_scan(cond_fun, body_fun, init_val, iterations)

    with swapped_jax(("solver",), lax={"while_loop": scan_while}):
        yield
