"""Pieces every task shares: metaworld's own variation vectors, mocap bounds."""

from __future__ import annotations

import pickle
import threading

import numpy as np

# metaworld draws its tasks from numpy's global random state: two threads building tables at once (the
# parallel compile of ate_jax.programs traces the scenes in threads) would draw from one stream
_METAWORLD_TASKS = threading.Lock()


def metaworld_rand_vecs(env_name: str, n: int, seed: int) -> np.ndarray:
    """[n, k] the `rand_vec`s of metaworld's MT1 train tasks for `env_name` (e.g. "push-v3").

    These are metaworld's own generated tasks (its `Task.data` is a pickle it
    wrote itself), so the MJX env and the native bridge use the same variations.
    """
    import metaworld

    from envs.metaworld import compat

    with _METAWORLD_TASKS:
        compat.apply()
        tasks = metaworld.MT1(env_name, seed=seed).train_tasks
    if not 1 <= n <= len(tasks):
        raise ValueError(f"{env_name}: n_variations={n}, expected 1..{len(tasks)}")
    return np.stack([pickle.loads(t.data)["rand_vec"] for t in tasks[:n]])


class MetaworldTask:
    """Mixin for task dataclasses with `metaworld_name`, `hand_low` and `hand_high`.

    metaworld's SawyerXYZEnv uses the hand bounds as mocap bounds when a task
    gives none (all tasks here), and draws variations from its MT1 tasks.
    """

    # qvel entries a task's reset_model zeroes after the hand reset (metaworld's _set_obj_xyz)
    reset_zero_qvel: tuple = ()

    @property
    def mocap_low(self):
        return self.hand_low

    @property
    def mocap_high(self):
        return self.hand_high

    def variations(self, n: int, seed: int) -> np.ndarray:
        return metaworld_rand_vecs(self.metaworld_name, n, seed)


class HandSpaceGoals(MetaworldTask):
    """A task whose goal space is its hand space (metaworld: goal_low = self.hand_low): the drawers, faucet-open,
    the windows."""

    @property
    def goal_low(self):
        return self.hand_low

    @property
    def goal_high(self):
        return self.hand_high
