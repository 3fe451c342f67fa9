"""Which Meta-World tasks exist here and how the registry builds them."""
from __future__ import annotations

import importlib

# name -> (module, class) of the task description in envs/metaworld/tasks/
TASKS: dict[str, tuple[str, str]] = {
    "push": ("envs.metaworld.tasks.push", "Push"),
    "drawer-open": ("envs.metaworld.tasks.drawer", "DrawerOpen"),
    "drawer-close": ("envs.metaworld.tasks.drawer", "DrawerClose"),
    "window-open": ("envs.metaworld.tasks.window", "WindowOpen"),
    "window-close": ("envs.metaworld.tasks.window", "WindowClose"),
}
MT5 = ("push", "window-open", "window-close", "drawer-open", "drawer-close")
OPTIONS = ("n_variations", "variation_seed")


def task(name: str):
    module, cls = TASKS[name]
    return getattr(importlib.import_module(module), cls)()


def make_task(name: str, n_variations: int = 1, variation_seed: int = 0):
    """One task; its task ids are its goal variations (metaworld's MT1 tasks), `n_variations` of them."""
    from envs.metaworld.sawyer import SawyerEnv

    return SawyerEnv(task(name), n_variations=n_variations, variation_seed=variation_seed)


def make_mt5(n_variations: int = 1, variation_seed: int = 0):
    """MT5: five tasks, each episode on one of its task's first `n_variations` variations (the paper: 1)."""
    from envs.metaworld.multitask import MultiSceneTasks

    return MultiSceneTasks(tuple(make_task(name, n_variations, variation_seed) for name in MT5))
