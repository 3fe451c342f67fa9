"""XLA flags our environments need, set before jax starts its backend."""
import glob
import os

MJX_CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"


def _gpu_present() -> bool:
    return os.path.exists("/dev/nvidiactl") or bool(glob.glob("/dev/nvidia[0-9]*"))


def set_mjx_cpu_flags() -> None:
    """MJX on CPU with jax >= 0.7.2 runs ~200x slower unless XLA's CPU fusion
    emitters are off (../shared/MJX-NOTES.md; google-deepmind/mujoco#2957).
    XLA reads XLA_FLAGS when the backend starts, so call this before the first
    jax computation. Set only where jax will run on the CPU (JAX_PLATFORMS=cpu,
    or no NVIDIA device): the CUDA build of jaxlib 0.11.2 rejects the flag as
    unknown and aborts. Recheck on jax upgrades."""
    platforms = os.environ.get("JAX_PLATFORMS", "")
    if platforms != "cpu" and (platforms or _gpu_present()):
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if "--xla_cpu_use_fusion_emitters" not in flags:
        os.environ["XLA_FLAGS"] = (flags + " " + MJX_CPU_FLAG).strip()
