"""Test setup: CPU only, strict rank promotion, repo root importable."""
import os
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from envs.xla_flags import set_mjx_cpu_flags  # noqa: E402

set_mjx_cpu_flags()

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture(autouse=True)
def _strict_rank_promotion():
    """Every test runs with implicit rank promotion as an error."""
    jax.config.update("jax_numpy_rank_promotion", "raise")
    yield
