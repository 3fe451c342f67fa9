"""Native metaworld envs for the same tasks and variations as the MJX ports (the host bridge grows here)."""
from __future__ import annotations


def make_native_env(metaworld_name: str, variation: int = 0, seed: int = 0):
    """metaworld's own env for `metaworld_name` (e.g. "push-v3") set to MT1 task `variation`.

    The same MT1 tasks (seed `seed`) give the MJX ports their variation table,
    so variation i starts from the same state in both. Not reset yet.
    """
    import metaworld

    from envs.metaworld import compat

    compat.apply()
    mt1 = metaworld.MT1(metaworld_name, seed=seed)
    env = mt1.train_classes[metaworld_name]()
    env.set_task(mt1.train_tasks[variation])
    return env
