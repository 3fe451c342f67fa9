"""Test setup: CPU only, strict rank promotion, repo root importable."""

import os
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from envs.xla_flags import set_mjx_cpu_flags  # noqa: E402

set_mjx_cpu_flags()
# Tests are compile-bound (tiny batches, few steps; an MJX scene takes about a minute to compile on
# CPU): cheaper LLVM optimisation cut tests/test_metaworld_push.py from 100 s to 65 s. Subprocesses
# inherit it, so results compared across processes come from the same compiler settings.
FAST_COMPILE_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
if "--xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + FAST_COMPILE_FLAGS).strip()

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture(autouse=True)
def _strict_rank_promotion():
    """Every test runs with implicit rank promotion as an error."""
    jax.config.update("jax_numpy_rank_promotion", "raise")
    yield
