"""The CPU XLA flags: both are set for the test process, and a value the user chose is never overridden."""

import os

from envs import xla_flags


def test_the_test_process_runs_with_both_cpu_flags():
    flags = os.environ["XLA_FLAGS"].split()
    assert xla_flags.MJX_CPU_FLAG in flags
    assert xla_flags.NO_LOOP_VECTORIZER_FLAG in flags


def test_flags_the_user_set_are_kept():
    assert xla_flags.cpu_flags_to_add("") == [xla_flags.MJX_CPU_FLAG, xla_flags.NO_LOOP_VECTORIZER_FLAG]
    assert xla_flags.cpu_flags_to_add("--xla_cpu_use_fusion_emitters=true") == [xla_flags.NO_LOOP_VECTORIZER_FLAG]
    assert xla_flags.cpu_flags_to_add("--xla_backend_extra_options=-vectorize-slp=false --xla_dump_to=/tmp/x") == [
        xla_flags.MJX_CPU_FLAG
    ]


def test_nothing_is_set_for_a_gpu_platform(monkeypatch):
    monkeypatch.setenv("JAX_PLATFORMS", "cuda")
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    xla_flags.set_mjx_cpu_flags()
    assert os.environ["XLA_FLAGS"] == "--xla_dump_to=/tmp/x"
