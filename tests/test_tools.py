"""The scripts in scripts/ name only flags and presets our entry points accept, and pass on their own options as
their headers say: checked on the CPU, before any device time is spent on them (nothing compiles). Each
`python3 -m experiments.X ...` line is read statically (`commands`) and checked with that entry point's own parser;
each script is also run with a stand-in python3 that records its arguments, so what bash really passes is checked
too, and matched against the static reading. The tests of tools/*.py follow."""

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"
# the variables the command lines use that a script does not set to a literal value itself (those, e.g. seeds=3 or
# envs=..., are read from the script): --out's folder (common.sh), JOBS's default, bench_mt5_compile.sh's loop and flags,
# transfer_all.sh's --from folder and its function's task ($1)
VALUES = {
    "out": "/tmp/out",
    "jobs": "11",
    "n": "1",
    "cache": "/tmp/out/cache",
    "processes": "",
    "trace": "",
    "source_dir": "/tmp/sweep",
    "1": "push-wall",
}


def literals(text: str) -> dict[str, str]:
    """The script's own assignments of literal values, `name=value` alone on a line (the first of each name)."""
    found: dict[str, str] = {}
    for name, value in re.findall(r"^(\w+)=([^\s$()\"'`;]*)$", text, flags=re.M):
        found.setdefault(name, value)
    return found


def commands(script: Path, **values: str) -> list[tuple[str, list[str]]]:
    """(module, argv) of each `python3 -m experiments.X ...` line of `script`, shell variables filled in: by `values`,
    else the script's own literal assignments, else VALUES. An array `${a[@]+"${a[@]}"}` is empty unless given (as
    shell words), `${x:+word}` is `word` where x is non-empty, `${x:-word}` is x or else `word`; any other variable
    must be known (a KeyError names it). Redirections and pipes end the command."""
    text = script.read_text().replace("\\\n", " ")
    known = {**VALUES, **literals(text), **values}

    def value(name: str) -> str:
        if name not in known:
            raise KeyError(f"{script.name}: ${name} has no value: add it to VALUES")
        return known[name]

    def expand(s: str) -> str:
        s = re.sub(r"\$\{(\w+)\[@\]\+\"\$\{\1\[@\]\}\"\}", lambda m: known.get(m.group(1), ""), s)
        s = re.sub(r"\$\{(\w+):\+([^}]*)\}", lambda m: expand(m.group(2)) if value(m.group(1)) else "", s)
        s = re.sub(r"\$\{(\w+):-([^}]*)\}", lambda m: known.get(m.group(1)) or expand(m.group(2)), s)
        assert "${" not in re.sub(r"\$\{\w+\}", "", s), f"{script.name}: an expansion commands() does not read: {s}"
        return re.sub(r"\$\{(\w+)\}|\$(\w+)", lambda m: value(m.group(1) or m.group(2)), s)

    found = []
    for line in text.splitlines():
        match = re.search(r"python3 -m (experiments\.\w+)(.*)", line)
        if not match or line.lstrip().startswith("#"):
            continue
        rest = re.split(r"\s\d*>|\s\|\s", match.group(2))[0]  # `2>&1 | tee LOG`, `> LOG 2>&1`
        found.append((match.group(1), shlex.split(expand(rest))))
    return found


def run_script(tmp_path: Path, name: str, *args: str, **env: str) -> tuple[int, str, list[list[str]]]:
    """Run scripts/`name` with a stand-in python3 first on PATH: (exit code, output, each python3 call's argv)."""
    bin_dir, calls = tmp_path / "bin", tmp_path / "calls.jsonl"
    bin_dir.mkdir(exist_ok=True)
    shim = bin_dir / "python3"
    shim.write_text(
        f"#!{sys.executable}\nimport json, os, sys\nwith open(os.environ['CALLS'], 'a') as f:\n    f.write(json.dumps(sys.argv[1:]) + '\\n')\n"
        "with open(os.environ['CALLS'] + '.xla', 'a') as f:\n    f.write(json.dumps(os.environ.get('XLA_FLAGS')) + '\\n')\n"
    )
    shim.chmod(0o755)
    calls.unlink(missing_ok=True)
    Path(f"{calls}.xla").unlink(missing_ok=True)
    base = {k: v for k, v in os.environ.items() if k not in ("WHEELS", "WHEELS_TARGET", "JOBS")}
    done = subprocess.run(
        ["bash", str(SCRIPTS / name), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env={**base, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}", "CALLS": str(calls), **env},
    )
    recorded = [json.loads(line) for line in calls.read_text().splitlines()] if calls.exists() else []
    return done.returncode, done.stdout + done.stderr, recorded


def xla_flags_seen(tmp_path: Path) -> list[str | None]:
    """XLA_FLAGS as each python3 call of the last `run_script` saw it."""
    return [json.loads(line) for line in (tmp_path / "calls.jsonl.xla").read_text().splitlines()]


def last(argv: list[str], flag: str) -> str:
    """The value of `flag`'s last occurrence in `argv`: the one argparse keeps."""
    return argv[len(argv) - 1 - argv[::-1].index(flag) + 1]


def last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_every_script_passes_bash_n_and_documents_what_it_takes():
    scripts = {s.name: s for s in sorted(SCRIPTS.glob("*.sh"))}
    assert {
        "setup.sh",
        "common.sh",
        "mt5_sweep.sh",
        "bench.sh",
        "bench_mt5_iteration.sh",
        "bench_mt5_compile.sh",
    } <= set(scripts), sorted(scripts)
    shared = (SCRIPTS / "common.sh").read_text() + (SCRIPTS / "setup.sh").read_text()
    for name, script in scripts.items():
        text = script.read_text()
        assert subprocess.run(["bash", "-n", str(script)]).returncode == 0, name
        for sourced in re.findall(r"^\s*source .*?(\w+\.sh)", text, flags=re.M):  # common.sh, setup.sh
            assert (SCRIPTS / sourced).is_file(), (name, sourced)
        if not text.startswith("#!"):  # sourced by the others (common.sh)
            continue
        assert os.access(script, os.X_OK), f"{name}: not executable"
        done = subprocess.run(["bash", str(script), "--help"], cwd=ROOT, capture_output=True, text=True, timeout=30)
        assert done.returncode == 0 and f"usage: scripts/{name}" in done.stdout, (name, done.stdout, done.stderr)
        usage = re.search(r"usage: scripts/\S+ (.*)", text).group(1)
        code = "\n".join(line for line in (text + shared).splitlines() if not line.lstrip().startswith("#"))
        for flag in re.findall(r"\[(--[\w-]+)", usage):  # each option of the usage line is handled
            assert re.search(rf"{flag}\b", code), f"{name}: {flag} in its usage line, not in its code"
        if name != "setup.sh":  # the runners: NAME (the default --out runs/NAME) set before common.sh is sourced
            assert re.search(r"^NAME=[\w-]+\nsource \"\$\(dirname \"\$0\"\)/common\.sh\"$", text, flags=re.M), name
            assert commands(script), f"{name}: no experiments command found"


def test_every_experiments_call_parses(capsys):
    """Each script's `python3 -m experiments.X` lines, as read by commands(), pass that entry point's own parser
    (experiments.bench: its --check, which also checks the envs and presets; the others: parse_args). A resume
    line needs a sweep folder: test_the_mt5_training_call_is_accepted checks those."""
    import importlib

    checked = 0
    for script in sorted(SCRIPTS.glob("*.sh")):
        for module, argv in commands(script):
            if "--resume" in argv:
                continue
            entry = importlib.import_module(module)
            try:
                if module == "experiments.bench":
                    assert entry.main(argv + ["--check"]) == 0, (script.name, argv)
                else:
                    entry.parse_args(argv)
            except SystemExit as e:
                raise AssertionError(
                    f"{script.name}: {module} refuses {shlex.join(argv)}: {capsys.readouterr().err}"
                ) from e
            checked += 1
    assert checked >= 4


def test_setup_without_wheels_puts_the_repository_on_the_path(tmp_path):
    code, out, calls = run_script(tmp_path, "setup.sh")
    assert code == 0 and calls == [] and f"export PYTHONPATH={ROOT}" in out, out
    code, out, calls = run_script(tmp_path, "setup.sh", "--wheels", str(tmp_path))  # a folder without wheels
    assert code == 1 and "no .whl files" in out and calls == []
    (tmp_path / "x-1-py3-none-any.whl").write_text("")
    code, out, calls = run_script(tmp_path, "setup.sh", "--wheels", str(tmp_path))  # into the active environment
    assert code == 0 and calls[0][:4] == ["-m", "pip", "install", "-q"] and "--no-deps" in calls[0], calls
    (tmp_path / "site").mkdir()
    code, out, calls = run_script(tmp_path, "setup.sh", "--wheels", str(tmp_path), "--target", str(tmp_path / "site"))
    assert (
        code == 0
        and calls[0][:4] == ["-m", "pip", "install", "-q"]
        and "--no-index" in calls[0]
        and calls[0][-1].endswith(".whl")
    )
    assert f"export PYTHONPATH={tmp_path / 'site'}:{ROOT}" in out, out


def test_the_bench_call_is_accepted(capsys, tmp_path):
    from experiments import bench

    ((module, argv),) = commands(SCRIPTS / "bench.sh")
    assert module == "experiments.bench" and "--profile" in argv and argv[argv.index("--jobs") + 1] == "11"
    assert bench.main(argv + ["--check"]) == 0
    plan = last_json(capsys.readouterr().out)
    assert plan["peer"] and plan["train"] == [
        "pointmass/te-ppo",
        "pointmass/ate-ppo",
        "navigation/te-ppo",
        "navigation/ate-ppo",
    ]
    assert len(plan["envs"]) == 11 and all(e.endswith(":8192") for e in plan["envs"])
    # what bash passes is what commands() read; flags after the options replace the defaults
    out = str(tmp_path / "out")
    code, log, calls = run_script(tmp_path, "bench.sh", "--out", out, JOBS="11")
    assert code == 0 and calls == [["-m", module, *commands(SCRIPTS / "bench.sh", out=out)[0][1]]], log
    code, log, calls = run_script(
        tmp_path, "bench.sh", "--out", out, "--no-profile", "--batch-sizes", "64,256", "--steps", "10", "--jobs", "1"
    )
    (call,) = calls
    assert code == 0 and "--profile" not in call and call[-2:] == ["--out", f"{out}/bench.md"], call
    assert (
        last(call, "--jobs") == "1" and last(call, "--steps") == "10" and last(call, "--batch-sizes") == "64,256"
    )  # argparse: the last wins
    assert bench.main(call[2:] + ["--check"]) == 0
    assert last_json(capsys.readouterr().out)["envs"][:2] == ["push:64", "push:256"]


def test_the_bench_header_examples_are_accepted(capsys):
    """bench.sh's header gives the CPU batches and an A/B of env options (what tools/gpu_envs_ab.sh and
    gpu_compile_flags.sh ran) as flags after its defaults: both are accepted, and the A/B plans just its two envs."""
    from experiments import bench

    text = (SCRIPTS / "bench.sh").read_text()
    cpu = re.search(r"On a CPU pick small batches, e\.g\. (--[^(]*?) \(", text).group(1)
    ab = re.search(r"an A/B of env options is (--.*?)\.\n", text).group(1)
    ((_, argv),) = commands(SCRIPTS / "bench.sh", flags=cpu)
    assert bench.main(argv + ["--check"]) == 0 and last_json(capsys.readouterr().out)["envs"][:2] == [
        "push:64",
        "push:256",
    ]
    ((_, argv),) = commands(SCRIPTS / "bench.sh", flags=ab)
    assert bench.main(argv + ["--check"]) == 0
    assert last_json(capsys.readouterr().out)["envs"] == [
        "push:1024",
        "push:8192",
        "push@cholesky=lapack:1024",
        "push@cholesky=lapack:8192",
    ]


def test_the_mt5_training_call_is_accepted(tmp_path):
    from ate_jax import sweep as sweep_lib
    from experiments import sweep

    (resume, resume_argv), (module, argv) = commands(SCRIPTS / "mt5_sweep.sh", minutes="5")
    assert resume == module == "experiments.sweep" and resume_argv[0] == "--resume"
    assert resume_argv[-2:] == ["--max-minutes", "5"] and argv[argv.index("--max-minutes") + 1] == "5"
    argv[argv.index("--out") + 1] = str(tmp_path / "out")
    args = sweep.parse_args(argv)
    assert args.fuse_algos and args.max_minutes == 5.0 and args.env_options == []
    _, groups, trainers, _ = sweep.build_plan(args)
    assert [g.algo for g in groups] == ["te-ppo", "ate-ppo"]
    for group in groups:
        assert group.config.rollouts_per_iteration > 1 and len(group.members) == 3
        assert group.config.n_epochs * group.config.env_steps_per_iteration == 25000 * 1000  # the paper's env steps
    (batch,) = sweep_lib.fuse_groups(groups, trainers)  # one program for both algorithms
    assert len(batch[0]) == 2 and batch[2].use_adversary
    # --env-option physics_batches=scene (the script's options array) reaches every group's env
    (_, _), (_, scene_argv) = commands(SCRIPTS / "mt5_sweep.sh", options="--env-option physics_batches=scene")
    _, scene_groups, _, _ = sweep.build_plan(sweep.parse_args(scene_argv))
    assert {g.config.env_options for g in scene_groups} == {"physics_batches=scene"}
    # the later calls' resume line: the sweep's own settings come back from sweep.json, --fuse-algos from the line
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "sweep.json").write_text(json.dumps({"argv": [a for a in argv if a != "--fuse-algos"]}))
    resume_argv[resume_argv.index("--resume") + 1] = str(tmp_path / "out")
    resumed = sweep.parse_args(resume_argv)
    assert (resumed.env, resumed.protocol, resumed.algos, resumed.seeds, resumed.max_minutes, resumed.fuse_algos) == (
        "mt5",
        "gpu",
        "te-ppo,ate-ppo",
        3,
        5.0,
        True,
    )


def test_the_mt5_sweep_script_starts_then_resumes(tmp_path):
    from experiments import sweep

    out = str(tmp_path / "runs" / "mt5")
    (_, resume_argv), (_, start_argv) = commands(SCRIPTS / "mt5_sweep.sh", out=out)
    code, log, calls = run_script(tmp_path, "mt5_sweep.sh", "--out", out)
    assert code == 0 and "starting a sweep" in log and calls == [["-m", "experiments.sweep", *start_argv]], log
    assert "--max-minutes" not in start_argv and "--max-minutes" not in resume_argv  # no time limit by default
    code, log, calls = run_script(
        tmp_path,
        "mt5_sweep.sh",
        "--out",
        out,
        "--seeds",
        "2",
        "--first-seed",
        "3",
        "--minutes",
        "7",
        "--env-option",
        "physics_batches=scene",
        "--env-option",
        "cholesky=unrolled",
        "--",
        "--set",
        "log_every=1",
    )
    (call,) = calls
    args = sweep.parse_args(call[2:])
    assert code == 0 and (args.seeds, args.first_seed, args.max_minutes, args.env_options, args.out) == (
        2,
        3,
        7.0,
        ["physics_batches=scene", "cholesky=unrolled"],
        out,
    )
    assert args.sets == ["log_every=2", "log_every=1"]  # the extra flags come last
    Path(out).mkdir(parents=True)
    (Path(out) / "sweep.json").write_text(json.dumps({"argv": call[2:]}))
    code, log, calls = run_script(tmp_path, "mt5_sweep.sh", "--out", out, "--minutes", "3")
    assert (
        code == 0
        and "resuming" in log
        and calls == [["-m", "experiments.sweep", "--resume", out, "--fuse-algos", "--max-minutes", "3"]]
    ), log
    resumed = sweep.parse_args(calls[0][2:])
    assert (resumed.seeds, resumed.first_seed, resumed.max_minutes, resumed.env_options, resumed.fuse_algos) == (
        2,
        3,
        3.0,
        ["physics_batches=scene", "cholesky=unrolled"],
        True,
    )
    code, log, calls = run_script(tmp_path, "mt5_sweep.sh", "--out", out, "--bogus")
    assert code == 2 and "unknown argument --bogus" in log and calls == []


def test_the_committed_mt5_checkpoints_resume_as_the_script_resumes_them(tmp_path):
    """runs-archive/mt5-paper.tgz (the MT5 paper sweep as the GPU left it) unpacks into a sweep folder, the
    default --out of scripts/mt5_sweep.sh, whose command plans both algorithms and whose every member has a
    checkpoint at the same iteration."""
    import tarfile

    from ate_jax import checkpoint

    with tarfile.open(ROOT / "runs-archive" / "mt5-paper.tgz") as tar:
        tar.extractall(tmp_path, filter="data")
    out = tmp_path / "runs" / "mt5-gpu"
    assert literals((SCRIPTS / "mt5_sweep.sh").read_text())["NAME"] == out.name  # the script's runs/NAME
    argv = json.loads((out / "sweep.json").read_text())["argv"]
    assert argv[argv.index("--algos") + 1] == "te-ppo,ate-ppo" and argv[argv.index("--out") + 1] == "runs/mt5-gpu"
    steps = {checkpoint.latest_step(d / "checkpoints") for d in out.glob("*-ppo/s*")}
    assert len(list(out.glob("*-ppo/s*"))) == 6 and steps == {50}  # trained to the end


TUNED_DEPARTURES = {"policy_latent": "reparameterized", "protagonist_old_policy": "rollout"}


def unpacked_mt5_sweep(name: str, departures: dict, tmp_path):
    """runs-archive/<name>.tgz unpacked in tmp_path; every member's config is the MT5 GPU preset's with the sweep's
    `departures`, but for the sweep script's log_every. Returns the sweep folder."""
    import tarfile

    from ate_jax import config as cfg

    with tarfile.open(ROOT / "runs-archive" / f"{name}.tgz") as tar:
        tar.extractall(tmp_path, filter="data")
    out = tmp_path / "runs" / name
    for run in out.glob("*-ppo/s*"):
        saved = cfg.from_dict(json.loads((run / "config.json").read_text())["config"])
        want = cfg.preset(f"mt5/{run.parent.name}/gpu").replace(**departures)
        assert saved.replace(log_every=cfg.Config().log_every) == want
    return out


@pytest.mark.parametrize(
    "name, departures",
    [
        ("mt5-k50", {}),
        ("mt5-k50-grouped", {}),
        ("mt5-k50-s3", {}),
        ("mt5-tuned", TUNED_DEPARTURES),
        ("mt5-tuned-s0", TUNED_DEPARTURES),
    ],
)
def test_the_committed_mt5_k50_comparison_is_what_the_archived_sweep_gives(name, departures, tmp_path, capsys):
    """runs-archive/<name>.tgz is a sweep of the current MT5 GPU preset (every member's config is the preset's
    with the sweep's `departures`, but for the sweep script's log_every), and `experiments.compare --sweep` of it
    gives results/<name>'s comparison.json and comparison.md."""
    from experiments import compare

    out = unpacked_mt5_sweep(name, departures, tmp_path)
    assert compare.main(["--sweep", str(out), "--paper-success", "te-ppo=0.20,ate-ppo=0.41"]) == 0
    capsys.readouterr()
    committed = ROOT / "results" / name
    assert json.loads((out / "comparison.json").read_text()) == json.loads((committed / "comparison.json").read_text())
    assert (out / "comparison.md").read_text() == (committed / "comparison.md").read_text()


def test_the_committed_transfer_table_is_what_the_archived_runs_give(tmp_path):
    """results/transfer/table.json is `experiments.compare --transfer` of runs-archive/transfer-mt5-s0.tgz: every
    task from both sources, 5 seeds each, every figure as the archive's run folders give it."""
    import tarfile

    from experiments import compare

    with tarfile.open(ROOT / "runs-archive" / "transfer-mt5-s0.tgz") as tar:
        tar.extractall(tmp_path, filter="data")
    result, _ = compare.transfer(tmp_path / "runs" / "transfer")
    committed = json.loads((ROOT / "results" / "transfer" / "table.json").read_text())
    assert set(result["cells"]) == {f"{t}-from-{a}" for t in compare.TRANSFER_TASKS for a in compare.ALGOS}
    assert all(len(c["seeds"]) == 5 for c in result["cells"].values())
    assert json.loads(json.dumps(result)) == committed


def test_the_mt5_compile_bench_calls_are_accepted(capsys, tmp_path):
    from experiments import bench

    script = SCRIPTS / "bench_mt5_compile.sh"
    assert 'processes="--trace-processes 0"' in script.read_text()  # r0's setting, as the r0 call below
    ((module, r0),) = commands(script, n="0", cache="/tmp/out/cache-r0", processes="--trace-processes 0")
    ((_, r1),) = commands(script)
    assert module == "experiments.bench" and "--compile-cache" in r0 and r0[r0.index("--train-repeats") + 1] == "0"
    assert r0[r0.index("--trace-processes") + 1] == "0" and "--trace-processes" not in r1  # r0: traced in one process
    assert r0[r0.index("--compile-cache") + 1] != r1[r1.index("--compile-cache") + 1]
    for argv in (r0, r1):
        assert bench.main(argv + ["--check"]) == 0
        plan = last_json(capsys.readouterr().out)
        assert plan["train"] == ["mt5/ate-ppo/gpu"] and not plan["peer"]
    # bash's three calls: r0 with its own cache, r1 and r2 sharing one; --algo and --seeds reach each
    out = str(tmp_path / "out")
    code, log, calls = run_script(tmp_path, "bench_mt5_compile.sh", "--out", out)
    assert code == 0 and len(calls) == 3 and [c[1] for c in calls] == [module] * 3, log
    assert (
        calls[0][2:] == commands(script, out=out, n="0", cache=f"{out}/cache-r0", processes="--trace-processes 0")[0][1]
    )
    assert calls[1][2:] == commands(script, out=out, cache=f"{out}/cache")[0][1]
    r2 = commands(script, out=out, n="2", cache=f"{out}/cache", trace=f"--trace {out}/trace-r2")[0][1]
    assert (
        calls[2][2:]
        == r2
        == [a.replace("-r1.md", "-r2.md") for a in calls[1][2:]][:-2]
        + [
            "--trace",
            f"{out}/trace-r2",
            "--out",
            f"{out}/bench-mt5-r2.md",
        ]
    )  # r2: r1's call under the profiler
    assert "--trace" not in calls[0] + calls[1]
    code, log, calls = run_script(
        tmp_path, "bench_mt5_compile.sh", "--out", str(tmp_path / "other"), "--algo", "te-ppo", "--seeds", "2"
    )
    assert code == 0 and all(
        c[c.index("--train-presets") + 1] == "mt5/te-ppo/gpu" and c[c.index("--seeds") + 1] == "2" for c in calls
    ), calls
    code, log, calls = run_script(tmp_path, "bench_mt5_compile.sh", "--out", str(tmp_path / "two"), "--runs", "1 2")
    assert code == 0 and [c[c.index("--out") + 1].rsplit("-", 1)[1] for c in calls] == ["r1.md", "r2.md"], log
    code, log, calls = run_script(
        tmp_path, "bench_mt5_compile.sh", "--out", str(tmp_path / "split"), "--programs", "split"
    )
    assert code == 0 and len(calls) == 3 and all(last(c, "--programs") == "split" for c in calls), log
    for runs, error in (("2", "run 2 loads the cache that run 1 writes"), ("1 4", "each run is 0, 1 or 2")):
        code, log, calls = run_script(tmp_path, "bench_mt5_compile.sh", "--out", str(tmp_path / "bad"), "--runs", runs)
        assert code == 2 and error in log and len(log.strip().splitlines()) == 1 and calls == [], log
    Path(out, "cache").mkdir(parents=True)  # a cache there: r0 and r1 would not start cold
    code, log, calls = run_script(tmp_path, "bench_mt5_compile.sh", "--out", out)
    assert code == 2 and "already holds a cache" in log and calls == []
    # --carried CACHE: only r3, from a copy of CACHE, under the profiler
    Path(out, "cache", ".jax-cache", "entry").parent.mkdir(parents=True)
    Path(out, "cache", ".jax-cache", "entry").write_text("x")
    code, log, calls = run_script(tmp_path, "bench_mt5_compile.sh", "--out", out, "--carried", f"{out}/cache")
    assert code == 0 and len(calls) == 1, log
    assert (
        calls[0][2:]
        == commands(script, out=out, n="3", cache=f"{out}/cache-carried", trace=f"--trace {out}/trace-r3")[0][1]
    )
    assert Path(out, "cache-carried", ".jax-cache", "entry").read_text() == "x"
    code, log, calls = run_script(tmp_path, "bench_mt5_compile.sh", "--out", out, "--carried", str(tmp_path / "bin"))
    assert code == 2 and "no .jax-cache in it" in log and len(log.strip().splitlines()) == 1 and calls == []


def test_the_mt5_iteration_call_is_accepted(capsys, tmp_path):
    from experiments import bench

    ((module, argv),) = commands(SCRIPTS / "bench_mt5_iteration.sh")
    assert module == "experiments.bench" and argv[argv.index("--seeds") + 1] == "6"
    assert argv[argv.index("--train-iterations") + 1] == "1" and argv[argv.index("--train-repeats") + 1] == "1"
    assert bench.main(argv + ["--check"]) == 0
    assert last_json(capsys.readouterr().out)["train"] == ["mt5/ate-ppo/gpu"]
    out = str(tmp_path / "out")
    code, log, calls = run_script(tmp_path, "bench_mt5_iteration.sh", "--out", out)
    assert code == 0 and calls == [["-m", module, *commands(SCRIPTS / "bench_mt5_iteration.sh", out=out)[0][1]]], log
    code, log, calls = run_script(
        tmp_path, "bench_mt5_iteration.sh", "--out", out, "--seeds", "4", "--programs", "fused"
    )
    (call,) = calls
    assert code == 0 and call[call.index("--seeds") + 1] == "4" and call[call.index("--programs") + 1] == "fused", call


def test_the_mt5_scripts_add_command_buffers_and_grouped_programs_on_a_gpu_only(tmp_path):
    """mt5_gpu_flags (common.sh): XLA's command buffers for loops and MT5's grouped programs where nvidia-smi is
    found; on a CPU XLA_FLAGS left as they are and the programs the entry point's default. A choice of command
    buffers already in XLA_FLAGS is kept, and a caller's --programs wins. The grouping fits MT5's parts."""
    from ate_jax.programs import part_groups
    from experiments import sweep

    out = str(tmp_path / "out")
    code, log, calls = run_script(tmp_path, "bench_mt5_iteration.sh", "--out", out, XLA_FLAGS="--xla_dump_to=/tmp/d")
    assert code == 0 and xla_flags_seen(tmp_path) == ["--xla_dump_to=/tmp/d"] and "--programs" not in calls[0], log
    gpu = tmp_path / "bin" / "nvidia-smi"
    gpu.write_text("#!/bin/sh\necho 'GPU 0: stand-in'\n")
    gpu.chmod(0o755)
    grouped = "split:push+window-open+window-close,drawer-open+drawer-close"
    for script in ("bench_mt5_iteration.sh", "mt5_sweep.sh", "bench_mt5_compile.sh"):
        code, log, calls = run_script(
            tmp_path, script, "--out", str(tmp_path / script), XLA_FLAGS="--xla_dump_to=/tmp/d"
        )
        seen = xla_flags_seen(tmp_path)
        assert (
            code == 0
            and seen
            and all(
                flags.startswith("--xla_dump_to=/tmp/d --xla_gpu_enable_command_buffer=")
                and ",WHILE,CONDITIONAL " in flags
                for flags in seen
            )
        ), (script, seen, log)
        assert calls and all(last(call, "--programs") == grouped for call in calls), (script, calls)
    new_sweep = str(tmp_path / "sweep")
    _, _, calls = run_script(tmp_path, "mt5_sweep.sh", "--out", new_sweep)
    args = sweep.parse_args(calls[0][2:])
    _, _, trainers, _ = sweep.build_plan(args)
    assert part_groups(trainers[0].env.parts, args.programs) == [(0, 1), (2, 3)], calls
    code, log, calls = run_script(tmp_path, "mt5_sweep.sh", "--out", new_sweep, "--", "--programs", "split")
    assert code == 0 and last(calls[0], "--programs") == "split", calls
    own = "--xla_gpu_enable_command_buffer=FUSION"
    code, log, _ = run_script(tmp_path, "mt5_sweep.sh", "--out", str(tmp_path / "own"), XLA_FLAGS=own)
    assert code == 0 and xla_flags_seen(tmp_path) == [own], log


def test_trace_parts_lowers_each_part(capsys, monkeypatch):
    import json
    import runpy

    monkeypatch.setattr("sys.argv", ["trace_parts.py", "pointmass", "--members", "2"])
    runpy.run_path("tools/trace_parts.py", run_name="__main__")
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["env"] == "pointmass" and row["members"] == 2 and len(row["lower_s"]) == 1
    assert row["total_s"] == pytest.approx(sum(row["lower_s"].values())) and row["total_s"] > 0


@pytest.mark.processes
def test_apart_check_finds_the_worker_traced_results_equal(tmp_path):
    """tools/apart_check.py on PointMass, one worker: both sides run, the worker side's part is traced apart,
    the results are compared leaf by leaf, and the worker's memory is sampled."""
    out = tmp_path / "apart.json"
    done = subprocess.run(
        [sys.executable, "tools/apart_check.py", "pointmass", "--processes", "1", "--out", str(out)],
        cwd=ROOT,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(out.read_text())
    here, apart = report["sides"]["0"], report["sides"]["1"]
    assert here["traced_apart"] == {} and here["child_processes"] == 0
    assert len(apart["traced_apart"]) == 1 and apart["child_processes"] >= 1 and apart["max_rss_gb_largest_child"] > 0
    assert report["leaves"] > 10 and report["bit_equal"] and report["max_abs_difference"] == 0.0


def test_slim_wheels_drops_mjx_test_models_and_their_record_lines(tmp_path):
    """tools/slim_wheels.py on a stand-in mujoco_mjx wheel: the test models and their RECORD lines go, every other
    member and its bytes stay, and a second pass changes nothing."""
    import runpy
    import struct
    import zipfile

    tool = runpy.run_path("tools/slim_wheels.py")
    small_png = b"\x89PNG\r\n\x1a\n" + b"\x00\x00\x00\rIHDR" + struct.pack(">II", 8, 4) + b"rest"
    members = {
        "mujoco/mjx/__init__.py": b"x = 1\n",
        "mujoco/mjx/test_data/humanoid.xml": b"<mujoco/>",
        "mujoco/mjx/test_data/assets/body.stl": b"\x00" * 1000,
        "mujoco/mjx/texture.png": small_png,
    }
    record = "".join(f"{name},sha256=0,1\n" for name in members)
    wheel = tmp_path / "mujoco_mjx-9.9-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
        z.writestr("mujoco_mjx-9.9.dist-info/RECORD", record)
    tool["slim"](wheel)
    tool["slim"](wheel)
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        kept_record = z.read("mujoco_mjx-9.9.dist-info/RECORD").decode()
        assert z.read("mujoco/mjx/texture.png") == small_png and z.read("mujoco/mjx/__init__.py") == b"x = 1\n"
    assert names == {"mujoco/mjx/__init__.py", "mujoco/mjx/texture.png", "mujoco_mjx-9.9.dist-info/RECORD"}
    assert "test_data" not in kept_record and kept_record.count("\n") == 2
    assert tool["png_size"](small_png) == (8, 4)
