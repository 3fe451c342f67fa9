"""Pieces several tasks share: metaworld's own variation vectors."""
from __future__ import annotations

import pickle

import numpy as np


def metaworld_rand_vecs(env_name: str, n: int, seed: int) -> np.ndarray:
    """[n, k] the `rand_vec`s of metaworld's MT1 train tasks for `env_name` (e.g. "push-v3").

    These are metaworld's own generated tasks (its `Task.data` is a pickle it
    wrote itself), so the MJX env and the native bridge use the same variations.
    """
    import metaworld

    from envs.metaworld import compat

    compat.apply()
    tasks = metaworld.MT1(env_name, seed=seed).train_tasks
    if not 1 <= n <= len(tasks):
        raise ValueError(f"{env_name}: n_variations={n}, expected 1..{len(tasks)}")
    return np.stack([pickle.loads(t.data)["rand_vec"] for t in tasks[:n]])
