"""Trace-time swaps of a few `jax` functions as MJX's own modules see them.

MJX calls `jax.lax.while_loop` and `jax.scipy.linalg.cho_factor` through the `jax` name of each of its
modules and offers no switch for either. `swapped_jax` puts a view of `jax` in those modules' place
for the duration of a trace: every attribute the module's `jax` had, but the named `lax` and
`scipy.linalg` functions replaced. Views nest (each wraps whatever the module held), so swaps
compose. Traces running meanwhile in other threads would see
the swap too; ate-jax lowers its programs one at a time (`ate_jax.programs.compile_in_order`).
"""

from __future__ import annotations

import contextlib
import importlib
import threading
import types
from typing import Callable

_swap_lock = threading.RLock()


def _view(base, name: str, attrs: dict[str, object]):
    """A module-like object: `attrs` first, then whatever `base` has."""

    class View(types.ModuleType):
        def __getattr__(self, attr):
            return getattr(base, attr)

    view = View(name)
    for attr, value in attrs.items():
        setattr(view, attr, value)
    return view


def jax_view(base, lax: dict[str, Callable] | None = None, scipy_linalg: dict[str, Callable] | None = None):
    """`base` (the jax module or a view of it) with the given `jax.lax` / `jax.scipy.linalg` functions replaced."""
    children = {}
    if lax:
        children["lax"] = _view(base.lax, "jax.lax", lax)
    if scipy_linalg:
        linalg = _view(base.scipy.linalg, "jax.scipy.linalg", scipy_linalg)
        children["scipy"] = _view(base.scipy, "jax.scipy", {"linalg": linalg})
    return _view(base, "jax", children)


@contextlib.contextmanager
def swapped_jax(
    mjx_modules: tuple[str, ...],
    lax: dict[str, Callable] | None = None,
    scipy_linalg: dict[str, Callable] | None = None,
):
    """Inside: each of `mjx_modules` (names under mujoco.mjx._src) sees `jax_view` of its `jax`."""
    modules = [importlib.import_module(f"mujoco.mjx._src.{name}") for name in mjx_modules]
    with _swap_lock:
        originals = [module.jax for module in modules]
        for module, original in zip(modules, originals):
            module.jax = jax_view(original, lax, scipy_linalg)
        try:
            yield
        finally:
            for module, original in zip(modules, originals):
                module.jax = original
