"""Several hosts: the jax.distributed flags (checked before anything compiles), and two local CPU
processes (gloo collectives) training a sweep / a single run whose parameters equal one process's."""

import argparse
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from ate_jax import distributed

ROOT = Path(__file__).resolve().parents[1]


def _args(coordinator=None, num_processes=None, process_id=None):
    return argparse.Namespace(coordinator=coordinator, num_processes=num_processes, process_id=process_id)


@pytest.mark.parametrize(
    "given, message",
    [
        (
            dict(coordinator="localhost:1234"),
            "--coordinator also needs --num-processes, --process-id (give all three or none)",
        ),
        (dict(num_processes=2, process_id=0), "--num-processes, --process-id also needs --coordinator"),
        (dict(coordinator="localhost", num_processes=2, process_id=0), "--coordinator 'localhost': expected HOST:PORT"),
        (dict(coordinator="localhost:99999", num_processes=2, process_id=0), "port must be an integer in 1..65535"),
        (dict(coordinator="localhost:http", num_processes=2, process_id=0), "port must be an integer in 1..65535"),
        (
            dict(coordinator="localhost:1234", num_processes=2, process_id=2),
            "--process-id 2: must be in 0..1 (--num-processes 2)",
        ),
        (dict(coordinator="localhost:1234", num_processes=0, process_id=0), "--num-processes 0: must be >= 1"),
    ],
)
def test_bad_flags_are_one_line_errors(given, message):
    settings, error = distributed.distributed_settings(_args(**given), environ={})
    assert settings is None and message in error


def test_settings_from_flags_and_environment():
    assert distributed.distributed_settings(_args(), environ={}) == (None, None)  # one process: nothing to start
    flags = distributed.distributed_settings(_args("10.0.0.1:1234", 4, 3), environ={})
    assert flags == ({"coordinator_address": "10.0.0.1:1234", "num_processes": 4, "process_id": 3}, None)
    env = {"JAX_COORDINATOR_ADDRESS": "host:1234", "JAX_NUM_PROCESSES": "2", "JAX_PROCESS_ID": "1"}
    assert distributed.distributed_settings(_args(), environ=env) == (
        {"coordinator_address": "host:1234", "num_processes": 2, "process_id": 1},
        None,
    )
    assert distributed.distributed_settings(_args(), environ={"JAX_COORDINATOR_ADDRESS": "host:1234"}) == (
        {},
        None,
    )  # jax's cluster detection
    assert "must be in 0..1" in distributed.distributed_settings(_args(), environ={**env, "JAX_PROCESS_ID": "5"})[1]
    assert (
        distributed.distributed_settings(_args("a:1", 2, 0), environ=env)[0]["coordinator_address"] == "a:1"
    )  # flags win


@pytest.mark.parametrize("module", ["experiments.train", "experiments.sweep"])
def test_entry_points_refuse_partial_flags(module, capsys):
    parse_args = __import__(module, fromlist=["parse_args"]).parse_args
    with pytest.raises(SystemExit) as e:
        parse_args(["--coordinator", "localhost:1234", "--process-id", "0"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "also needs --num-processes" in err, err
    assert distributed.initialize_from_args(parse_args([])) is False  # no flags, no env: one process, nothing started


WORKER = r"""
import json, sys
import jax, numpy as np
from experiments import sweep, train
from ate_jax.sweep import place_members
out, port, pid = sys.argv[1], sys.argv[2], sys.argv[3]
common = ["--no-compile-cache", "--set", "batch_size=800", "--set", "n_epochs=2", "--set", "log_every=1", "--set", "opt_epochs=1", "--set", "eval_episodes=1"]
if pid != "-":  # one of two processes
    common += ["--coordinator", f"localhost:{port}", "--num-processes", "2", "--process-id", pid]
else:
    common += ["--no-shard"]
# both entry points in one process: each process start and jax.distributed's set-up is paid once
assert sweep.main(["--env", "pointmass", "--algos", "ate-ppo", "--seeds", "2", "--no-analysis", *common, "--out", out + "/sweep"]) == 0
assert train.main(["--env", "pointmass", "--algo", "ate-ppo", "--seed", "1", *common, "--out", out + "/train"]) == 0
spread = place_members(np.zeros((2, 3)), 2)
print(json.dumps({"processes": jax.process_count(), "devices": jax.device_count(), "spread_over_hosts": not getattr(spread, "is_fully_addressable", True)}))
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def two_processes_and_one(tmp_path_factory) -> tuple[Path, list[dict]]:
    """Two processes of one jax.distributed job and a one-process reference, all three at once (the reference needs
    no coordinator), each training the sweep and then the single run; their run folders and what each printed."""
    root = tmp_path_factory.mktemp("distributed")
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}
    port = str(_free_port())
    runs = [("multi", "0"), ("multi", "1"), ("single", "-")]
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", WORKER, str(root / name), port, pid],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for name, pid in runs
    ]
    results = []
    try:
        for p in procs:
            stdout, stderr = p.communicate(timeout=600)
            assert p.returncode == 0, stderr[-3000:]
            results.append(json.loads(stdout.strip().splitlines()[-1]))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    return root, results


def _gap(pairs) -> float:
    """Largest absolute difference of the trained parameters of run folders (a, b)."""
    import jax
    import numpy as np

    from experiments.analyze import load_run

    gap = 0.0
    for a, b in pairs:
        x, y = jax.tree.leaves(load_run(Path(a))[1]), jax.tree.leaves(load_run(Path(b))[1])
        gap = max([gap] + [float(np.abs(np.asarray(u) - np.asarray(v)).max()) for u, v in zip(x, y)])
    return gap


@pytest.mark.processes
def test_two_process_sweep_matches_one_process(two_processes_and_one):
    """Members spread over two processes (one CPU device each; gloo collectives); process 0 writes."""
    root, (p0, p1, single) = two_processes_and_one
    assert p0 == p1 == {"processes": 2, "devices": 2, "spread_over_hosts": True}, (p0, p1)
    assert single == {"processes": 1, "devices": 1, "spread_over_hosts": False}
    assert (root / "multi" / "sweep" / "table.md").is_file()
    gap = _gap(
        [(root / "multi" / "sweep" / "ate-ppo" / s, root / "single" / "sweep" / "ate-ppo" / s) for s in ("s0", "s1")]
    )
    print(f"sweep, 2 processes vs 1: max |parameter difference| {gap:.3g}")
    assert gap < 1e-5, gap


@pytest.mark.processes
def test_two_process_single_run_matches_one_process(two_processes_and_one):
    """A single run's episodes spread over two processes' devices (params replicated, gradients all-reduced)."""
    root, _ = two_processes_and_one
    assert sorted(os.listdir(root / "multi" / "train")) == [
        "checkpoints",
        "config.json",
        "learning_curve.png",
        "metrics.csv",
        "summary.json",
        "tb",
    ]
    gap = _gap([(root / "multi" / "train", root / "single" / "train")])
    print(f"single run, 2 processes vs 1: max |parameter difference| {gap:.3g}")
    assert gap < 1e-5, gap
