"""XLA flags our environments need, set before jax starts its backend."""

import glob
import os

MJX_CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"
# LLVM's loop vectorizer, as bundled with jaxlib 0.10.2, was found deep in a recursion of VPlan's isSingleScalar
# (gdb) while compiling a batched MJX program; a 50-env push step did not compile in 15 min on 2 CPU cores; with this
# flag it compiles in 66 s and steps 2.1x faster than at LLVM -O0 (docs/benchmarks.md: "The CPU compile flags: LLVM's
# loop vectorizer"). XLA hands xla_backend_extra_options to LLVM's command line.
NO_LOOP_VECTORIZER_FLAG = "--xla_backend_extra_options=-vectorize-loops=false"


def _gpu_present() -> bool:
    return os.path.exists("/dev/nvidiactl") or bool(glob.glob("/dev/nvidia[0-9]*"))


def _flag_name(flag: str) -> str:
    return flag.split("=", 1)[0]


def command_buffers_capture_loops(flags: str) -> bool:
    """Whether XLA_FLAGS=flags record while loops into GPU command buffers (the last
    `--xla_gpu_enable_command_buffer` wins; its list may name WHILE or add it as +WHILE)."""
    commands: list[str] = []
    for flag in flags.split():
        if _flag_name(flag) == "--xla_gpu_enable_command_buffer":
            commands = [c.strip().lstrip("+").upper() for c in flag.partition("=")[2].split(",")]
    return "WHILE" in commands


def cpu_flags_to_add(flags: str) -> list[str]:
    """The flags of set_mjx_cpu_flags that XLA_FLAGS=flags does not already choose a value for."""
    chosen = {_flag_name(flag) for flag in flags.split()}
    return [flag for flag in (MJX_CPU_FLAG, NO_LOOP_VECTORIZER_FLAG) if _flag_name(flag) not in chosen]


def set_mjx_cpu_flags() -> None:
    """MJX on CPU with jax >= 0.7.2 runs ~200x slower unless XLA's CPU fusion
    emitters are off (docs/metaworld.md; the MuJoCo issue google-deepmind/mujoco#2957), and
    its batched programs do not finish compiling unless LLVM's loop vectorizer is
    off (NO_LOOP_VECTORIZER_FLAG). XLA reads XLA_FLAGS when the backend starts,
    so call this before the first jax computation. Set only where jax will run on
    the CPU (JAX_PLATFORMS=cpu, or no NVIDIA device): the CUDA build of jaxlib
    0.11.2 rejects the first flag as unknown and aborts. A value the user already
    set in XLA_FLAGS is kept. Recheck on jax upgrades."""
    platforms = os.environ.get("JAX_PLATFORMS", "")
    if platforms != "cpu" and (platforms or _gpu_present()):
        return
    flags = os.environ.get("XLA_FLAGS", "")
    os.environ["XLA_FLAGS"] = " ".join([flags, *cpu_flags_to_add(flags)]).strip()
