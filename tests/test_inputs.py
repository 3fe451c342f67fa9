"""Malformed input to every entry point: one `error:` line naming the thing, exit code 2, nothing traced.

The fields / values / names of experiments.train are in test_cli.BAD_INPUTS; this table adds the run
folders, checkpoints, sweep, analysis and benchmark inputs (files made broken on purpose)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from experiments import analyze, bench, sweep
from experiments import train as train_cli
from tests.counting import iteration_programs

TINY = [
    "--set",
    "batch_size=1200",
    "--set",
    "n_epochs=2",
    "--set",
    "log_every=1",
    "--set",
    "opt_epochs=1",
    "--set",
    "eval_episodes=1",
]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("inputs") / "run"
    assert train_cli.main(["--seed", "1", "--out", str(out), *TINY]) == 0
    return out


def copy_run(run_dir: Path, tmp: Path, edit=None) -> Path:
    out = tmp / "copy"
    shutil.copytree(run_dir, out)
    if edit:
        edit(out)
    return out


def edit_config(top: bool = False, **changes):
    """Changes config.json's config fields (or, with top, its own keys: seed, sweep_group)."""

    def edit(out: Path):
        saved = json.loads((out / "config.json").read_text())
        (saved if top else saved["config"]).update(changes)
        (out / "config.json").write_text(json.dumps(saved))

    return edit


def edit_meta(**changes):
    def edit(out: Path):
        for step in (out / "checkpoints").iterdir():
            if step.name.isdigit():
                meta_file = step / "meta" / "metadata"
                meta = json.loads(meta_file.read_text())
                meta.update(changes)
                meta_file.write_text(json.dumps(meta))

    return edit


def remove_steps(out: Path):
    for step in (out / "checkpoints").iterdir():
        shutil.rmtree(step)


def write(name: str, text: str):
    return lambda out: (out / name).write_text(text)


# (entry point, argv given (run folder, tmp), expected text of the one error line)
CASES = [
    # --- run folders and checkpoints (experiments.train --resume)
    (train_cli, lambda r, t: ["--resume", str(t / "missing")], "--resume {t}/missing: not a folder"),
    (train_cli, lambda r, t: ["--resume", str(t)], "no config.json (not a run folder)"),
    (train_cli, lambda r, t: ["--resume", str(r), "--seed", "2"], "--resume takes the run's own settings: drop --seed"),
    (
        train_cli,
        lambda r, t: ["--resume", str(r), "--set", "pr_lr=1"],
        "--resume takes the run's own settings: drop --overrides",
    ),
    (
        train_cli,
        lambda r, t: ["--resume", str(copy_run(r, t, write("config.json", "{not json")))],
        "config.json unreadable (JSONDecodeError)",
    ),
    (
        train_cli,
        lambda r, t: ["--resume", str(copy_run(r, t, edit_config(top=True, seed=-4)))],
        "config.json seed=-4, expected an integer >= 0",
    ),
    (train_cli, lambda r, t: ["--resume", str(copy_run(r, t, edit_config(pr_lr=-1.0)))], "pr_lr=-1.0: must be > 0.0"),
    (
        train_cli,
        lambda r, t: ["--resume", str(copy_run(r, t, edit_config(no_such=1)))],
        "unknown config field(s) ['no_such']",
    ),
    (
        train_cli,
        lambda r, t: ["--resume", str(copy_run(r, t, edit_config(env="navigation")))],
        "env='pointmass', expected 'navigation'",
    ),
    (
        train_cli,
        lambda r, t: ["--resume", str(copy_run(r, t, edit_config(algo="te-ppo")))],
        "algo='ate-ppo', expected 'te-ppo'",
    ),
    (
        train_cli,
        lambda r, t: ["--resume", str(copy_run(r, t, edit_config(inf_lr=0.5)))],
        "written with another config (differs in inf_lr)",
    ),
    (
        train_cli,
        lambda r, t: ["--resume", str(copy_run(r, t, edit_meta(schema_version=1)))],
        "schema version 1, expected 3 (written by another version",
    ),
    (
        train_cli,
        lambda r, t: ["--resume", str(copy_run(r, t, write("checkpoints/2/meta/metadata", "{tru")))],
        "metadata unreadable",
    ),
    (train_cli, lambda r, t: ["--resume", str(copy_run(r, t, remove_steps))], "holds no checkpoint"),
    (
        train_cli,
        lambda r, t: ["--resume", str(copy_run(r, t, lambda o: shutil.rmtree(o / "checkpoints")))],
        "does not exist",
    ),
    (
        train_cli,
        lambda r, t: ["--resume", str(copy_run(r, t, edit_config(top=True, sweep_group="ate-ppo")))],
        "a sweep member; resume its sweep",
    ),
    (train_cli, lambda r, t: ["--max-minutes", "0"], "argument --max-minutes: 0: must be > 0"),
    (train_cli, lambda r, t: ["--max-minutes", "soon"], "argument --max-minutes: 'soon': expected a number"),
    (train_cli, lambda r, t: ["--max-minutes", "nan"], "argument --max-minutes: nan: must be > 0"),
    (train_cli, lambda r, t: ["--total-steps", "many"], "argument --total-steps: invalid int value: 'many'"),
    (train_cli, lambda r, t: ["--checkpoint-every", "0"], "--checkpoint-every 0: must be > 0"),
    (train_cli, lambda r, t: ["--out", str(copy_run(r, t) / "config.json")], "exists and is not a folder"),
    (train_cli, lambda r, t: ["--bogus-flag"], "unrecognized arguments: --bogus-flag"),
    # --- sweep
    (sweep, lambda r, t: ["--seeds", "0"], "--seeds 0: must be >= 1"),
    (sweep, lambda r, t: ["--algos", "dqn"], "dqn"),
    (sweep, lambda r, t: ["--env", "mt10"], "unknown env 'mt10'"),
    (sweep, lambda r, t: ["--protocol", "fair"], "argument --protocol: invalid choice: 'fair'"),
    (sweep, lambda r, t: ["--set", "pr_lr=1e-3,fast"], "pr_lr='fast': expected a finite number"),
    (sweep, lambda r, t: ["--set", "latent_length=2,0"], "latent_length=0: must be > 0"),
    (sweep, lambda r, t: ["--resume", str(t)], "no sweep.json (not a sweep folder)"),
    (sweep, lambda r, t: ["--resume", str(copy_run(r, t, write("sweep.json", "[]")))], "sweep.json unreadable"),
    (sweep, lambda r, t: ["--resume", str(t), "--seeds", "2"], "--resume takes the sweep's own settings: drop --seeds"),
    (sweep, lambda r, t: ["--max-minutes", "-1"], "argument --max-minutes: -1: must be > 0"),
    # --- analysis
    (analyze, lambda r, t: ["--run", str(t / "missing")], "not a folder"),
    (analyze, lambda r, t: ["--run", str(t)], "no config.json (not a run folder)"),
    (analyze, lambda r, t: ["--run", str(r), "--rollouts", "0"], "--rollouts 0: must be >= 1"),
    (analyze, lambda r, t: ["--run", str(r), "--alphas", "3,1,5"], "expected LO,HI,N with LO < HI"),
    (
        analyze,
        lambda r, t: ["--run", str(copy_run(r, t, edit_meta(env="navigation")))],
        "env='navigation', expected 'pointmass'",
    ),
    (analyze, lambda r, t: [], "the following arguments are required: --run"),
    # --- benchmarks
    (bench, lambda r, t: ["--envs", "nope"], "unknown env 'nope'"),
    (bench, lambda r, t: ["--envs", "pointmass", "--batch-sizes", "0"], "--batch-sizes must be >= 1, got 0"),
    (bench, lambda r, t: ["--envs", "pointmass", "--jobs", "0"], "--jobs must be >= 1, got 0"),
]


def call(entry, argv) -> int:
    try:
        return entry.main(argv)
    except SystemExit as e:  # argparse errors
        return e.code


@pytest.mark.parametrize(
    "entry, make_argv, message", CASES, ids=[f"{e.__name__.split('.')[-1]}-{i}" for i, (e, _, _) in enumerate(CASES)]
)
def test_malformed_input_gives_one_line_and_exit_2(entry, make_argv, message, run_dir, tmp_path, capsys):
    argv = make_argv(run_dir, tmp_path)
    capsys.readouterr()
    traces = iteration_programs()
    assert call(entry, argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err, err
    assert message.format(t=tmp_path) in err, err
    assert "Traceback" not in err
    assert iteration_programs() == traces  # refused before anything was traced


def test_debug_shows_the_traceback(run_dir, tmp_path, capsys):
    assert train_cli.main(["--resume", str(tmp_path / "missing"), "--debug"]) == 2
    assert "Traceback" in capsys.readouterr().err


def test_no_user_file_is_unpickled():
    """Run folders, checkpoints and configs are read as JSON, CSV, orbax arrays and .npz without
    pickles (only envs.metaworld unpickles metaworld's own packaged task data). The one exception,
    the exported traces' tree structures in the compile cache, is read by an unpickler that resolves
    pytree node classes alone (tests/test_exported.py feeds it a payload)."""
    root = Path(__file__).resolve().parents[1]
    for path in [p for d in ("ate_jax", "experiments") for p in (root / d).rglob("*.py")]:
        text = path.read_text()
        if path.name == "exported.py":
            assert "pickle.load(" not in text and "pickle.loads(" not in text and "_TreeUnpickler(f).load()" in text
            continue
        assert "import pickle" not in text and "allow_pickle=True" not in text and "cloudpickle" not in text, path
