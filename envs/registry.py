"""Environment names -> constructors. `make(name, **overrides)`."""
from __future__ import annotations

import dataclasses
from typing import Callable

from envs.base import Env
from envs.navigation import Navigation
from envs.point_mass import PointMass

_REGISTRY: dict[str, Callable[..., Env]] = {
    "pointmass": PointMass,
    "navigation": Navigation,
}

ENV_NAMES: tuple[str, ...] = tuple(_REGISTRY)


def register(name: str, constructor: Callable[..., Env]) -> None:
    """Adds an env family (the Meta-World port registers itself this way)."""
    _REGISTRY[name] = constructor


def env_names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def check_env_name(name: str) -> None:
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}: expected one of {', '.join(env_names())}")


def env_fields(name: str) -> tuple[str, ...]:
    """The override names `make(name, ...)` accepts."""
    check_env_name(name)
    return tuple(f.name for f in dataclasses.fields(_REGISTRY[name]))


def make(name: str, **overrides) -> Env:
    """The single (unbatched) env; batch it with `envs.wrappers.compose`."""
    check_env_name(name)
    unknown = set(overrides) - set(env_fields(name))
    if unknown:
        raise ValueError(f"env {name!r} has no option(s) {sorted(unknown)}: expected {env_fields(name)}")
    return _REGISTRY[name](**overrides)
