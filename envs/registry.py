"""Environment names -> constructors. `make(name, **overrides)`, `build_env(config)`.

Meta-World tasks are built lazily (mujoco and metaworld are imported only
when one is made). `paper_table(name)` says which of the paper's
hyperparameter tables (preset family, `ate_jax.config.preset`) an env trains with.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable

from envs.base import Env
from envs.metaworld import catalog
from envs.navigation import Navigation
from envs.point_mass import PointMass


def _fields(cls) -> dict[str, type]:
    """A dataclass env's options: its fields, typed by their defaults."""
    return {f.name: type(f.default) for f in dataclasses.fields(cls)}


# name -> (constructor, the options it accepts and their types)
_REGISTRY: dict[str, tuple[Callable[..., Env], dict[str, type]]] = {
    "pointmass": (PointMass, _fields(PointMass)),
    "navigation": (Navigation, _fields(Navigation)),
    "mt5": (catalog.make_mt5, catalog.MT5_OPTIONS),
    **{name: (functools.partial(catalog.make_task, name), catalog.OPTIONS) for name in catalog.TASKS},
}

# name -> the paper table its presets take: its own, or MT5's for every single Meta-World task (the
# paper fine-tunes its transfer tasks with the MT5 settings)
_PAPER_TABLES: dict[str, str] = {
    "pointmass": "pointmass",
    "navigation": "navigation",
    "mt5": "mt5",
    **{name: "mt5" for name in catalog.TASKS},
}

ENV_NAMES: tuple[str, ...] = tuple(_REGISTRY)


def register(
    name: str, constructor: Callable[..., Env], options: dict[str, type], paper_table: str | None = None
) -> None:
    """Adds an env family; `paper_table`: the paper table its presets take (None: no preset)."""
    _REGISTRY[name] = (constructor, options)
    if paper_table is None:
        _PAPER_TABLES.pop(name, None)
    else:
        _PAPER_TABLES[name] = paper_table


def env_names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def check_env_name(name: str) -> None:
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}: expected one of {', '.join(env_names())}")


def paper_table(name: str) -> str | None:
    """The paper table (preset family: `pointmass`, `navigation`, `mt5`) env `name` trains with; None
    for a name with no preset, registered or not."""
    return _PAPER_TABLES.get(name)


def env_fields(name: str) -> tuple[str, ...]:
    """The override names `make(name, ...)` accepts."""
    check_env_name(name)
    return tuple(_REGISTRY[name][1])


def parse_options(name: str, text: str) -> dict:
    """`"n_variations=50,variation_seed=1"` -> typed keyword arguments for `make(name, ...)`.

    Raises ValueError naming the option, the value and what is allowed.
    """
    check_env_name(name)
    types = _REGISTRY[name][1]
    options = {}
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        key, sep, value = (t.strip() for t in item.partition("="))
        if not sep:
            raise ValueError(f"env option {item!r}: expected KEY=VALUE")
        if key not in types:
            raise ValueError(f"env {name!r} has no option {key!r}: expected one of {', '.join(types)}")
        kind = types[key]
        if isinstance(kind, tuple):  # a choice among names
            if value not in kind:
                raise ValueError(f"env option {key}={value!r}: expected one of {', '.join(kind)}")
            options[key] = value
            continue
        try:
            if kind is bool:
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ValueError
                options[key] = value.lower() in ("true", "1")
            else:
                options[key] = kind(value)
        except ValueError:
            raise ValueError(f"env option {key}={value!r}: expected {kind.__name__}") from None
    return options


def make(name: str, **overrides) -> Env:
    """The single (unbatched) env or task set; batch it with `envs.wrappers.compose`."""
    check_env_name(name)
    unknown = set(overrides) - set(env_fields(name))
    if unknown:
        raise ValueError(f"env {name!r} has no option(s) {sorted(unknown)}: expected {env_fields(name)}")
    return _REGISTRY[name][0](**overrides)


def build_env(config) -> Env:
    """The env named by an `ate_jax.config.Config` with its `env_options`, in the config's variant where
    the env has variants. The config is read by its fields (env, env_options, env_variant,
    reference_mode), so this package imports nothing of ate_jax: reference_mode implies the reference
    variant, as `ate_jax.config.resolve` has it (tests/test_layers.py checks that the two agree)."""
    options = parse_options(config.env, config.env_options)
    if "variant" in env_fields(config.env):
        options.setdefault("variant", "reference" if config.reference_mode else config.env_variant)
    return make(config.env, **options)
