"""The one place metaworld 3.x is made to run on mujoco >= 3.17.

metaworld 3.1.1 pins mujoco 3.3.0, and 3.0.0's `SawyerMocapBase.reset_mocap_welds`
writes an 11-value row into `model.eq_data`, whose rows have `mjNEQDATA` values
(12 since mujoco 3.17: anchor 3, relative pose 3 + 4, torque scale 1, and one
new trailing field). Native envs then crash at construction. `apply()` replaces
that method by one that writes the same 11 values into the first 11 columns
and leaves the rest at the model's value. The MJX ports (mujoco-mjx 3.17 needs
mujoco >= 3.17) and native metaworld then share one environment.
"""

from __future__ import annotations

import mujoco
import numpy as np

_WELD_DATA = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 5.0])
_applied = False


def reset_mocap_welds(self) -> None:
    """metaworld's method, with rows of any length >= 11."""
    if self.model.nmocap > 0 and self.model.eq_data is not None:
        for i in range(self.model.eq_data.shape[0]):
            if self.model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
                self.model.eq_data[i, : _WELD_DATA.size] = _WELD_DATA


def apply() -> None:
    """Patches metaworld once (idempotent); call before building native envs."""
    global _applied
    if _applied:
        return
    from metaworld import sawyer_xyz_env

    sawyer_xyz_env.SawyerMocapBase.reset_mocap_welds = reset_mocap_welds
    _applied = True
