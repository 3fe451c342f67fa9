"""Which Meta-World tasks exist here and how the registry builds them."""

from __future__ import annotations

import dataclasses
import importlib

from envs.metaworld.cholesky import CHOLESKY_KINDS, check_cholesky

# name -> (module, class) of the task description in envs/metaworld/tasks/
TASKS: dict[str, tuple[str, str]] = {
    "push": ("envs.metaworld.tasks.push", "Push"),
    "drawer-open": ("envs.metaworld.tasks.drawer", "DrawerOpen"),
    "drawer-close": ("envs.metaworld.tasks.drawer", "DrawerClose"),
    "window-open": ("envs.metaworld.tasks.window", "WindowOpen"),
    "window-close": ("envs.metaworld.tasks.window", "WindowClose"),
    "push-wall": ("envs.metaworld.tasks.push_wall", "PushWall"),
    "push-back": ("envs.metaworld.tasks.push_back", "PushBack"),
    "coffee-button": ("envs.metaworld.tasks.coffee_button", "CoffeeButton"),
    "faucet-open": ("envs.metaworld.tasks.faucet", "FaucetOpen"),
}
MT5 = ("push", "window-open", "window-close", "drawer-open", "drawer-close")
TRANSFER = ("push-wall", "coffee-button", "push-back", "faucet-open")
# goal variations per task by default: the paper trains MT5 on one per task and
# transfers to 50 (metaworld's MT1 train tasks)
DEFAULT_VARIATIONS = {**{name: 1 for name in MT5}, **{name: 50 for name in TRANSFER}}
# cholesky: envs.metaworld.cholesky; max_contacts: overrides the plan's contact-slot cap (scene.py step 8; 0: none)
OPTIONS = {
    "n_variations": int,
    "variation_seed": int,
    "cholesky": CHOLESKY_KINDS,
    "max_contacts": int,
}
# mt5 also takes physics_batches, which consecutive tasks share one physics batch (envs.metaworld.multitask):
# plan (default: tasks of one collision plan, the windows), scene (tasks of one XML under the union of their
# plans: the drawers too), task (none)
PHYSICS_BATCHES = ("plan", "scene", "task")
MT5_OPTIONS = {**OPTIONS, "physics_batches": PHYSICS_BATCHES}  # a tuple: one of these names
MAX_VARIATIONS = 50  # metaworld's MT1 train tasks per env


def check_options(n_variations: int, variation_seed: int) -> None:
    if not 1 <= n_variations <= MAX_VARIATIONS:
        raise ValueError(f"n_variations={n_variations}: expected 1..{MAX_VARIATIONS} (metaworld's MT1 train tasks)")
    if variation_seed < 0:
        raise ValueError(f"variation_seed={variation_seed}: must be >= 0")


def task(name: str):
    module, cls = TASKS[name]
    return getattr(importlib.import_module(module), cls)()


def with_max_contacts(description, max_contacts: int | None):
    """The task description with its plan's contact-slot cap replaced (None: keep the plan's; 0: no cap)."""
    if max_contacts is None:
        return description
    if max_contacts < 0:
        raise ValueError(f"max_contacts={max_contacts}: expected >= 1 contact slots per condim group, or 0 for no cap")
    return dataclasses.replace(
        description, plan=dataclasses.replace(description.plan, max_contacts=max_contacts or None)
    )


def make_task(
    name: str,
    n_variations: int | None = None,
    variation_seed: int = 0,
    max_contacts: int | None = None,
    cholesky: str = "auto",
):
    """One task; its task ids are its goal variations (metaworld's MT1 tasks), `n_variations` of them
    (default: DEFAULT_VARIATIONS)."""
    from envs.metaworld.sawyer import SawyerEnv

    n = DEFAULT_VARIATIONS[name] if n_variations is None else n_variations
    check_options(n, variation_seed)
    check_cholesky(cholesky)
    description = with_max_contacts(task(name), max_contacts)
    return SawyerEnv(description, n_variations=n, variation_seed=variation_seed, cholesky=cholesky)


def make_mt5(
    n_variations: int = 1,
    variation_seed: int = 0,
    physics_batches: str = "plan",
    max_contacts: int | None = None,
    cholesky: str = "auto",
):
    """MT5: five tasks, each episode on one of its task's first `n_variations` variations (the paper: 1)."""
    from envs.metaworld.multitask import MultiSceneTasks

    check_options(n_variations, variation_seed)
    tasks = tuple(make_task(name, n_variations, variation_seed, max_contacts, cholesky) for name in MT5)
    return MultiSceneTasks(tasks, physics_batches=physics_batches)
