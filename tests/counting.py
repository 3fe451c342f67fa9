"""Counting the training programs a process makes, traced or loaded."""

from ate_jax import exported
from ate_jax.train import TRACE_COUNT


def iteration_programs() -> int:
    """Programs holding a training iteration that this process traced, or lowered from an entry of exported
    traces that an earlier process wrote (a CLI's `ate_jax.exported.ProgramExports`: the fused program, or a
    split one's update): the same count whether the suite's compilation cache is empty or kept from a run before."""
    loaded = sum(n for name, n in exported.LOADED.items() if name.startswith(("fused-", "update")))
    return TRACE_COUNT["iteration"] + loaded
