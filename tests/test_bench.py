"""experiments.bench: the envs and train suites on tiny settings, bad input, and the Brax peer (CPU; MT5 never compiled)."""

import json
import math

import pytest

from ate_jax import config as cfg
from experiments import bench, brax_peer

# a PointMass batch of one episode per task, one epoch of one minibatch per update
TINY = ["batch_size=400", "opt_epochs=1", "pr_batch_size=4", "ad_batch_size=4", "inf_batch_size=4"]


def _sets(items=TINY):
    return [a for s in items for a in ("--set", s)]


def _positive(x) -> bool:
    return isinstance(x, float) and math.isfinite(x) and x > 0


def test_all_suites_write_one_table_and_json(tmp_path):
    out = tmp_path / "B.md"
    argv = [
        "--suite",
        "all",
        "--envs",
        "pointmass",
        "--batch-sizes",
        "8",
        "--steps",
        "5",
        "--native-steps",
        "0",
        "--train-envs",
        "pointmass",
        "--train-algos",
        "te-ppo",
        "--seeds",
        "1",
        "--train-iterations",
        "2",
        "--train-repeats",
        "2",
        "--no-peer",
        *_sets(),
        "--out",
        str(out),
    ]
    assert bench.main(argv) == 0
    data = json.loads(out.with_suffix(".json").read_text())
    assert data["command"] == "python -m experiments.bench " + " ".join(argv)
    assert {"backend", "device", "cpu_cores", "jax"} <= set(data["machine"])
    (row,) = data["train"]
    assert (row["preset"], row["algo"], row["members"], row["batch_size"], row["iterations"]) == (
        "pointmass/te-ppo",
        "te-ppo",
        1,
        400,
        2,
    )
    for key in ("steps_per_s", "compile_s", "wall_s", "wall_s_per_iteration"):
        assert _positive(row[key]), (key, row[key])
    assert row["steps_per_s"] == pytest.approx(1 * 400 * 2 / row["wall_s"])
    assert len(row["wall_s_all"]) == 2 and row["wall_s"] == pytest.approx(
        sum(row["wall_s_all"]) / 2
    )  # the median of two
    assert row["all_finite"]
    (env_row,) = data["envs"]
    assert env_row["env"] == "pointmass" and _positive(env_row["steps_per_s"])
    text = out.read_text()
    assert "## Env throughput (suite envs)" in text and "## Training throughput (suite train)" in text
    assert text.count("Machine: ") == 2 and text.count(f"Command: `{data['command']}`") == 2
    assert "| pointmass/te-ppo | te-ppo | 1 | 400 | 2 |" in text
    assert "brax" not in text  # --no-peer


def test_envs_suite_keeps_its_table_and_json(tmp_path):
    out = tmp_path / "E.md"
    assert (
        bench.main(
            ["--envs", "pointmass", "--batch-sizes", "8", "--steps", "5", "--native-steps", "0", "--out", str(out)]
        )
        == 0
    )
    data = json.loads(out.with_suffix(".json").read_text())
    assert set(data) == {"machine", "command", "envs", "native"}
    lines = out.read_text().splitlines()
    assert lines[2].startswith("Machine: ") and lines[3].startswith(
        "Command: `python -m experiments.bench --envs pointmass"
    )
    assert (
        lines[5]
        == "| env | envs | env-steps/s | compile s | native 1 core | native all cores | x 1 core | x all cores |"
    )
    assert lines[7].startswith("| pointmass | 8 | ")


@pytest.mark.processes
def test_an_xla_variant_runs_in_its_own_process_with_its_flags(tmp_path):
    out = tmp_path / "V.md"
    argv = ["--envs", "pointmass,pointmass#dump:16", "--xla-variant", f"dump=--xla_dump_to={tmp_path / 'hlo'}"]
    assert bench.main(argv + ["--batch-sizes", "8", "--steps", "5", "--native-steps", "0", "--out", str(out)]) == 0
    rows = json.loads(out.with_suffix(".json").read_text())["envs"]
    assert [r.get("variant") for r in rows] == [None, "dump"] and all(r["steps_per_s"] > 0 for r in rows)
    assert [r["n_envs"] for r in rows] == [8, 16]  # `:16` runs that item at 16 envs, not --batch-sizes
    assert any((tmp_path / "hlo").iterdir())  # the variant's process compiled under its flags
    assert "| pointmass [dump] | 16 | " in out.read_text()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--suite", "envs", "--envs", "pointmass#cb"], "--envs pointmass#cb: no --xla-variant named 'cb'"),
        (["--suite", "envs", "--xla-variant", "cb"], "--xla-variant 'cb': expected LABEL=--xla_flag=value"),
        (["--suite", "envs", "--envs", "pointmass:0"], "--envs pointmass:0: expected a positive number of envs"),
        (["--train-presets", "pointmass/nope"], "unknown preset 'pointmass/nope'"),
        (["--train-presets", "mt5/te-ppo/bogus"], "unknown preset 'mt5/te-ppo/bogus'"),
        (["--train-iterations", "0"], "--train-iterations must be >= 1, got 0"),
        (["--seeds", "-1"], "--seeds must be >= 1, got -1"),
        (["--train-repeats", "-1"], "--train-repeats must be >= 0, got -1"),
        (["--trace-processes", "-2"], "--trace-processes must be >= 0, got -2"),
        (["--train-envs", "nowhere"], "unknown env 'nowhere'"),
        (["--train-algos", "sac"], "unknown algo 'sac'"),
        (["--set", "batch_size=450"], "batch_size=450: must be a multiple of the episode length 100"),
        (["--set", "pr_lr=1e-3,1e-4"], "--set pr_lr: the bench takes one value per field"),
        (["--set", "no_such_field=1"], "unknown config field 'no_such_field'"),
        (["--suite", "speed"], "invalid choice: 'speed'"),
        (["--programs", "splits"], "programs='splits': expected one of auto, fused, split, or split:TASK+TASK"),
        (["--programs", "split:up+nope"], "no task 'nope' (the parts in order: up+right+down+left)"),
    ],
)
def test_bad_input_fails_with_one_line_before_compiling(tmp_path, capsys, argv, message):
    out = tmp_path / "B.md"
    base = ["--suite", "train", "--train-envs", "pointmass", "--out", str(out)]
    with pytest.raises(SystemExit) as e:
        bench.main(base + argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and message in err, err
    assert not out.exists()


def test_peer_row_says_brax_not_installed(monkeypatch):
    monkeypatch.setattr(brax_peer, "available", lambda: False)
    row = bench.peer_row(cfg.preset("pointmass/ate-ppo"), 3)
    assert row["error"].startswith("brax not installed") and row["iterations"] == 3
    lines = bench.train_section(bench.machine(), "cmd", [row])
    assert any(line.startswith("| brax-ppo/pointmass | brax ppo | 1 | - | 3 | brax not installed") for line in lines)


def test_peer_settings_match_our_batch():
    s = brax_peer.peer_settings(cfg.preset("pointmass/ate-ppo"))
    assert s["num_envs"] == 40 and s["unroll_length"] == s["episode_length"] == 100
    assert s["batch_size"] * s["num_minibatches"] * s["unroll_length"] == 4000
    assert s["policy_hidden_layer_sizes"] == (32, 16) and s["num_updates_per_batch"] == 10


def test_brax_peer_trains_and_reports_steps_per_second():
    pytest.importorskip("brax.training.agents.ppo.train")
    config = cfg.preset("pointmass/ate-ppo").replace(batch_size=400, opt_epochs=1)
    row = brax_peer.ppo_throughput(config, iterations=1)
    assert row["batch_size"] == 400 and row["iterations"] == 1 and row["settings"]["num_envs"] == 4
    assert _positive(row["steps_per_s"]) and _positive(row["wall_s"])
    assert row["steps_per_s"] == pytest.approx(400 / row["wall_s"])


@pytest.mark.processes
def test_compile_cache_flag_fills_the_cache_folder(tmp_path, cli_cache_folder):
    """--compile-cache DIR: the train suite's programs land in DIR/.jax-cache (a fresh process, as from the shell:
    jax decides on its cache at the first compile)."""
    import subprocess
    import sys
    from pathlib import Path

    argv = [
        "--suite",
        "train",
        "--train-envs",
        "pointmass",
        "--train-algos",
        "te-ppo",
        "--seeds",
        "1",
        "--train-iterations",
        "1",
        "--train-repeats",
        "0",
        "--no-peer",
        *_sets(),
        "--compile-cache",
        str(tmp_path),
        "--out",
        str(tmp_path / "B.md"),
    ]
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, "-m", "experiments.bench", *argv], cwd=root, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert any((tmp_path / ".jax-cache").iterdir())
    (row,) = json.loads((tmp_path / "B.json").read_text())["train"]
    assert (
        _positive(row["compile_s"]) and row["repeats"] == 0 and "wall_s" not in row
    )  # --train-repeats 0: compile only
    assert "| pointmass/te-ppo | te-ppo | 1 | 400 | - (compile only) |" in (tmp_path / "B.md").read_text()


def test_trace_flag_keeps_the_train_suites_compile_trace_and_its_host_events(tmp_path):
    """--trace DIR in the train suite: the compile runs under jax's profiler, its trace lands in DIR/<preset>/, and
    the row and the Markdown name XLA's host events of that compile."""
    out, trace = tmp_path / "B.md", tmp_path / "trace"
    argv = ["--suite", "train", "--train-envs", "pointmass", "--train-algos", "te-ppo", "--seeds", "1"]
    argv += ["--train-iterations", "1", "--train-repeats", "0", "--no-peer", *_sets(), "--trace", str(trace)]
    assert bench.main([*argv, "--out", str(out)]) == 0
    (row,) = json.loads(out.with_suffix(".json").read_text())["train"]
    events = row["compile_trace"]["xla_events"]
    assert events and all(e["ms"] > 0 and e["count"] >= 1 and not e["name"].startswith("$") for e in events)
    assert row["compile_trace"]["jax_calls"][0]["name"].startswith(("$", "PjitFunction("))
    assert list((trace / "pointmass-te-ppo").glob("plugins/profile/*/*perfetto_trace.json.gz"))
    assert "pointmass/te-ppo, the compile's host events by name" in out.read_text()
    assert events[0]["name"] in out.read_text()


def test_split_rows_say_where_compile_and_iteration_go():
    row = {
        "preset": "mt5/ate-ppo",
        "algo": "ate-ppo",
        "members": 2,
        "batch_size": 2500,
        "iterations": 1,
        "compile_s": 120.0,
        "programs": "split",
        "repeats": 1,
        "wall_s_per_iteration": 25.0,
        "steps_per_s": 200.0,
        "compile_s_per_program": {
            "push": {"trace_s": 7.5, "compile_s": 60.25},
            "update": {"trace_s": 2.0, "compile_s": 30.0},
        },
        "program_s_per_iteration": {"push": 4.79, "update": 0.1},
    }
    text = "\n".join(bench.train_section({"backend": "cpu", "device": "cpu", "cpu_cores": 2, "jax": "0"}, "cmd", [row]))
    assert "| mt5/ate-ppo | ate-ppo | 2 | 2,500 | 1 | 120.0 (split) | 25 | 200 | 100 |" in text
    assert (
        "mt5/ate-ppo, trace (one program after another) + compile (in parallel threads) seconds by program: push 7.5 + 60.2, update 2 + 30."
        in text
    )
    assert "seconds per iteration by program (the timed calls, each program waited for): push 4.79, update 0.1." in text
    loaded = "\n".join(
        bench.train_section(
            {"backend": "cpu", "device": "cpu", "cpu_cores": 2, "jax": "0"},
            "cmd",
            [{**row, "programs_loaded": ["collect-0-push", "update"]}],
        )
    )
    assert "| 120.0 (split, 2 loaded) |" in loaded
    hit = {"trace_s": 0.5, "compile_s": 11.4, "cache": "hit", "cache_key_s": 0.12, "cache_read_s": 11.25}
    cached = "\n".join(
        bench.train_section(
            {"backend": "cpu", "device": "cpu", "cpu_cores": 2, "jax": "0"},
            "cmd",
            [{**row, "compile_s_per_program": {"push": hit}}],
        )
    )
    assert "by program: push 0.5 + 11.4 (cache hit: 0.1 s to the lookup, 11.2 s to load)." in cached
    apart = {**row, "programs_traced_apart": {"collect-0-push-members": 40.5}, "trace_apart_s": 47.25}
    apart = "\n".join(
        bench.train_section({"backend": "cpu", "device": "cpu", "cpu_cores": 2, "jax": "0"}, "cmd", [apart])
    )
    assert "| 120.0 (split, 1 traced apart) |" in apart
    assert (
        "mt5/ate-ppo, traced in worker processes at once, 47.2 s in all, seconds in each worker: collect-0-push-members 40.5."
        in apart
    )


def test_a_failed_workers_row_names_its_exception_not_jaxs_note_after_it():
    stderr = (
        'Traceback (most recent call last):\n  File "x.py", line 1, in <module>\n'
        "TypeError: compute_on() missing 2 required keyword-only arguments\n"
        "--------------------\n"
        "For simplicity, JAX has removed its internal frames from the traceback of the following exception.\n"
    )
    assert bench._error_line(stderr) == "TypeError: compute_on() missing 2 required keyword-only arguments"
    assert bench._error_line("warning: x\nsegfault somewhere\n") == "segfault somewhere"
    assert bench._error_line("") is None


def test_machine_names_what_a_compile_cache_key_holds_and_the_host_cpu():
    """The machine record carries the platform's version string (hashed into every program's cache key) and the
    host CPU that compiles: what tells two machines of one device kind apart when a carried cache misses."""
    import jax

    info = bench.machine()
    assert info["platform_version"] == jax.devices()[0].client.platform_version and info["platform_version"]
    assert isinstance(info["cpu"], str) and info["cpu"] == bench.host_cpu()
