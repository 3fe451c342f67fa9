"""XLA flags our environments need, set before jax starts its backend."""
import os

MJX_CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"


def set_mjx_cpu_flags() -> None:
    """MJX on CPU with jax >= 0.7.2 runs ~200x slower unless XLA's CPU fusion
    emitters are off (../shared/MJX-NOTES.md; google-deepmind/mujoco#2957).
    Only the CPU backend reads it; XLA reads XLA_FLAGS when the backend starts,
    so call this before the first jax computation. Recheck on jax upgrades."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "--xla_cpu_use_fusion_emitters" not in flags:
        os.environ["XLA_FLAGS"] = (flags + " " + MJX_CPU_FLAG).strip()
