"""Environment names -> constructors. `make(name, **overrides)`.

Meta-World tasks are built lazily (mujoco and metaworld are imported only
when one is made).
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Callable

from envs.base import Env
from envs.metaworld import catalog
from envs.navigation import Navigation
from envs.point_mass import PointMass


def _fields(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


# name -> (constructor, the override names it accepts)
_REGISTRY: dict[str, tuple[Callable[..., Env], tuple[str, ...]]] = {
    "pointmass": (PointMass, _fields(PointMass)),
    "navigation": (Navigation, _fields(Navigation)),
    "mt5": (catalog.make_mt5, catalog.OPTIONS),
    **{name: (functools.partial(catalog.make_task, name), catalog.OPTIONS) for name in catalog.TASKS},
}

ENV_NAMES: tuple[str, ...] = tuple(_REGISTRY)


def register(name: str, constructor: Callable[..., Env], options: tuple[str, ...]) -> None:
    """Adds an env family."""
    _REGISTRY[name] = (constructor, options)


def env_names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def check_env_name(name: str) -> None:
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}: expected one of {', '.join(env_names())}")


def env_fields(name: str) -> tuple[str, ...]:
    """The override names `make(name, ...)` accepts."""
    check_env_name(name)
    return _REGISTRY[name][1]


def make(name: str, **overrides) -> Env:
    """The single (unbatched) env or task set; batch it with `envs.wrappers.compose`."""
    check_env_name(name)
    unknown = set(overrides) - set(env_fields(name))
    if unknown:
        raise ValueError(f"env {name!r} has no option(s) {sorted(unknown)}: expected {env_fields(name)}")
    return _REGISTRY[name][0](**overrides)
