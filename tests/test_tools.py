"""The device-call scripts in tools/ name only flags and presets our entry points accept: checked on
the CPU, before any device time is spent on them (nothing compiles)."""
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VALUES = {"envs": "push,pointmass", "OUT": "/tmp/out", "a": "ate-ppo", "seeds": "3", "minutes": "5", "hard": "340", "left": "300", "n": "1", "limit": "330", "i": "0",
          "cache": "/tmp/cc0", "processes": "--trace-processes 0"}


def commands(script: Path) -> list[tuple[str, list[str]]]:
    """(module, argv) of each `python3 -m experiments.X ...` line of `script`, shell variables filled in."""
    text = script.read_text().replace("\\\n", " ")
    found = []
    for line in text.splitlines():
        match = re.search(r"python3 -m (experiments\.\w+)(.*)", line)
        if not match:
            continue
        rest = re.sub(r"\$\{(\w+):?-([^}]*)\}", lambda m: m.group(2), match.group(2))  # ${2:-all} -> all, ${P---profile} -> --profile
        rest = re.sub(r"\$\{(\w+):\+[^}]*\}", "", rest)  # ${ENV_OPTIONS:+--env-option ...}: unset by default
        rest = re.sub(r"\$(\w+)", lambda m: VALUES[m.group(1)], rest)
        argv = shlex.split(rest.split(">")[0])
        found.append((match.group(1), argv))
    return found


def test_the_scripts_parse_and_call_the_entry_points():
    scripts = sorted((ROOT / "tools").glob("*.sh"))
    assert scripts
    for script in scripts:
        assert subprocess.run(["bash", "-n", str(script)]).returncode == 0, script
        if script.read_text().startswith("#!"):  # a device script, not one it sources
            called = re.findall(r"bash (tools/\w+\.sh)", script.read_text())  # or one that chains other device scripts
            assert commands(script) or called, f"{script.name}: no experiments command found"
            assert all((ROOT / c).is_file() for c in called), (script.name, called)


def test_the_bench_call_is_accepted(capsys):
    from experiments import bench

    (module, argv), = commands(ROOT / "tools" / "gpu_bench.sh")
    assert module == "experiments.bench"
    assert bench.main(argv + ["--check"]) == 0
    assert '"peer": true' in capsys.readouterr().out


def test_the_mt5_training_call_is_accepted(tmp_path):
    from ate_jax import sweep as sweep_lib
    from experiments import sweep

    (resume, resume_argv), (module, argv) = commands(ROOT / "tools" / "gpu_mt5.sh")
    assert resume == module == "experiments.sweep" and resume_argv[0] == "--resume"
    argv[argv.index("--out") + 1] = str(tmp_path / "out")
    args = sweep.parse_args(argv)
    assert args.fuse_algos
    _, groups, trainers, _ = sweep.build_plan(args)
    assert [g.algo for g in groups] == ["te-ppo", "ate-ppo"]
    for group in groups:
        assert group.config.rollouts_per_iteration > 1 and len(group.members) == 3
        assert group.config.n_epochs * group.config.env_steps_per_iteration == 25000 * 1000  # the paper's env steps
    (batch,) = sweep_lib.fuse_groups(groups, trainers)  # one program for both algorithms
    assert len(batch[0]) == 2 and batch[2].use_adversary
    # ENV_OPTIONS=solver_loop=scan (tools/gpu_mt5_start.sh, when the scan wins its A/B) reaches every group's env
    _, scan_groups, _, _ = sweep.build_plan(sweep.parse_args(argv + ["--env-option", "solver_loop=scan"]))
    assert {g.config.env_options for g in scan_groups} == {"solver_loop=scan"}
    # the later calls' resume line: the sweep's own settings come back from sweep.json, --fuse-algos from the line
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "sweep.json").write_text(json.dumps({"argv": [a for a in argv if a != "--fuse-algos"]}))
    resume_argv[resume_argv.index("--resume") + 1] = str(tmp_path / "out")
    resumed = sweep.parse_args(resume_argv)
    assert (resumed.env, resumed.protocol, resumed.algos, resumed.seeds, resumed.max_minutes, resumed.fuse_algos) == ("mt5", "gpu", "te-ppo,ate-ppo", 3, 5.0, True)


def test_the_committed_mt5_checkpoints_resume_as_the_script_resumes_them(tmp_path):
    """results/gpu/mt5-gpu-runs.tgz (what the last device call brought back) unpacks into a sweep folder whose
    command plans both algorithms and whose every member has a checkpoint at the same iteration."""
    import tarfile

    from ate_jax import checkpoint

    with tarfile.open(ROOT / "results" / "gpu" / "mt5-gpu-runs.tgz") as tar:
        tar.extractall(tmp_path, filter="data")
    out = tmp_path / "runs" / "mt5-gpu"
    argv = json.loads((out / "sweep.json").read_text())["argv"]
    assert argv[argv.index("--algos") + 1] == "te-ppo,ate-ppo" and argv[argv.index("--out") + 1] == "runs/mt5-gpu"
    steps = {checkpoint.latest_step(d / "checkpoints") for d in out.glob("*-ppo/s*")}
    assert len(list(out.glob("*-ppo/s*"))) == 6 and len(steps) == 1 and None not in steps


def test_the_mt5_bench_call_is_accepted(capsys):
    from experiments import bench

    (module, argv), = commands(ROOT / "tools" / "gpu_mt5_bench.sh")
    assert module == "experiments.bench" and "--compile-cache" in argv and argv[argv.index("--train-repeats") + 1] == "0"
    assert argv[argv.index("--trace-processes") + 1] == "0"  # r0, the A/B's side traced in one process
    assert bench.main(argv + ["--check"]) == 0
    plan = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert plan["train"] == ["mt5/ate-ppo/gpu"] and not plan["peer"]


def test_the_compile_flags_call_is_accepted(capsys):
    from experiments import bench

    (module, argv), = commands(ROOT / "tools" / "gpu_compile_flags.sh")
    assert module == "experiments.bench"
    assert bench.main(argv + ["--check"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["envs"] == ["drawer-close:8192"]


def test_the_mt5_batching_call_is_accepted(capsys):
    from experiments import bench

    (module, argv), = commands(ROOT / "tools" / "gpu_mt5_batches.sh")
    assert module == "experiments.bench" and "mt5@physics_batches=scene" in argv[argv.index("--envs") + 1]
    assert bench.main(argv + ["--check"]) == 0
    assert "mt5@physics_batches=task:6000" in capsys.readouterr().out


def test_the_mt5_iteration_call_is_accepted(capsys):
    from experiments import bench

    (module, argv), = commands(ROOT / "tools" / "gpu_mt5_iteration.sh")
    assert module == "experiments.bench" and argv[argv.index("--seeds") + 1] == "6"
    assert bench.main(argv + ["--check"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["train"] == ["mt5/ate-ppo/gpu"]


def test_trace_parts_lowers_each_part(capsys, monkeypatch):
    import json
    import runpy

    monkeypatch.setattr("sys.argv", ["trace_parts.py", "pointmass", "--members", "2"])
    runpy.run_path("tools/trace_parts.py", run_name="__main__")
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["env"] == "pointmass" and row["members"] == 2 and len(row["lower_s"]) == 1
    assert row["total_s"] == pytest.approx(sum(row["lower_s"].values())) and row["total_s"] > 0


def test_apart_check_finds_the_worker_traced_results_equal(tmp_path):
    """tools/apart_check.py on PointMass, one worker: both sides run, the worker side's part is traced apart,
    the results are compared leaf by leaf, and the worker's memory is sampled."""
    out = tmp_path / "apart.json"
    done = subprocess.run([sys.executable, "tools/apart_check.py", "pointmass", "--processes", "1", "--out", str(out)], cwd=ROOT,
                          env={**os.environ, "JAX_PLATFORMS": "cpu"}, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(out.read_text())
    here, apart = report["sides"]["0"], report["sides"]["1"]
    assert here["traced_apart"] == {} and here["child_processes"] == 0
    assert len(apart["traced_apart"]) == 1 and apart["child_processes"] >= 1 and apart["max_rss_gb_largest_child"] > 0
    assert report["leaves"] > 10 and report["bit_equal"] and report["max_abs_difference"] == 0.0


def test_the_env_ab_call_is_accepted(capsys):
    from experiments import bench

    (module, argv), = commands(ROOT / "tools" / "gpu_envs_ab.sh")
    assert module == "experiments.bench"
    assert bench.main(argv + ["--check"]) == 0
    planned = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["envs"]
    assert "drawer-close@max_contacts=0:8192" in planned and "push@solver_loop=scan:1024" in planned
    assert "push@cholesky=unrolled:8192" in planned
