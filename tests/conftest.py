"""Test setup: CPU only, strict rank promotion, repo root importable."""

import os
import shutil
import sys
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

# One persistent compilation cache for the whole run: the xdist workers and every subprocess a test starts inherit
# it, so a program that several tests compile (the same scene, the same tiny training step) compiles once. By default
# it is made empty at the run's start and removed by the process that made it; ATE_JAX_TEST_CACHE=DIR keeps it in DIR
# between runs instead (`make test-fast` does: the inner loop compiles again only the programs a change touched).
# A loaded executable is the one XLA compiled for the same program, flags and jax version, so results are unchanged.
# Set here, before jax is imported: jax reads the variables at import.
if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    kept = os.environ.get("ATE_JAX_TEST_CACHE")
    if kept:
        os.makedirs(kept, exist_ok=True)
        os.environ["JAX_COMPILATION_CACHE_DIR"] = os.path.abspath(kept)
    else:
        os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="ate-jax-suite-cache-")
        os.environ["ATE_JAX_SUITE_CACHE_OWNER"] = str(os.getpid())
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")  # tests' programs are small
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
    # as ate_jax.cli.enable_compile_cache sets it: one cache key per program, before and after a CLI call
    os.environ.setdefault("JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES", "none")
    os.environ.setdefault("JAX_INCLUDE_FULL_TRACEBACKS_IN_LOCATIONS", "false")

from envs.xla_flags import set_mjx_cpu_flags  # noqa: E402

set_mjx_cpu_flags()
# Tests are compile-bound (tiny batches, few steps; an MJX scene takes about a minute to compile on CPU): cheaper
# LLVM optimisation, no hoisting of loop invariants out of while loops (an HLO pass that walks MJX's nested
# loops again and again, for programs that run a few steps here), and LLVM's code generation in one piece rather
# than split for threads (the workers keep every core busy already: the split only adds work) make the suite's
# compiles cheaper (docs/benchmarks.md, 2-core CPU: "The tests' compile flags"). Subprocesses inherit them, so
# results compared across processes come from the same compiler settings.
FAST_COMPILE_FLAGS = (
    "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
    " --xla_disable_hlo_passes=while-loop-invariant-code-motion --xla_cpu_parallel_codegen_split_count=1"
)
if "--xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + FAST_COMPILE_FLAGS).strip()

import jax  # noqa: E402
import pytest  # noqa: E402

# The slowest files handed out first, longest first (their test time in a full run on 2 CPU cores): `make test`'s
# workers take whole files (--dist loadfile), so a long file started late would leave one worker running alone at
# the end. The Makefile passes --no-loadscope-reorder: xdist would otherwise hand out the files with the most tests
# first, whatever this order says.
SLOWEST_FILES = (
    "test_resume.py",
    "test_metaworld_multitask.py",
    "test_exported.py",
    "test_train.py",
    "test_sweep.py",
    "test_metaworld_drawer.py",
    "test_metaworld_window.py",
    "test_gpu_presets.py",
    "test_distributed.py",
    "test_sharding.py",
    "test_programs.py",
    "test_mjx_swaps.py",
    "test_metaworld_push_wall.py",
    "test_bridge.py",
    "test_metaworld_coffee_button.py",
    "test_metaworld_faucet.py",
    "test_metaworld_push.py",
    "test_metaworld_push_back.py",
    "test_transfer.py",
    "test_bench.py",
    "test_tools.py",
    "test_ablation_wiring.py",
    "test_cli.py",
    "test_metaworld_rewards.py",
)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(SLOWEST_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(SLOWEST_FILES)))  # stable: the rest keep their order


@pytest.fixture
def cli_cache_folder(monkeypatch):
    """The CLI's own cache folder, in this process and the ones it starts: without the suite's
    JAX_COMPILATION_CACHE_DIR, which would win over it; the folder jax was given is restored afterwards."""
    folder = jax.config.jax_compilation_cache_dir
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    yield
    jax.config.update("jax_compilation_cache_dir", folder)


def pytest_unconfigure(config):
    if os.environ.get("ATE_JAX_SUITE_CACHE_OWNER") == str(os.getpid()):
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)


jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture(autouse=True)
def _strict_rank_promotion():
    """Every test runs with implicit rank promotion as an error."""
    jax.config.update("jax_numpy_rank_promotion", "raise")
    yield
