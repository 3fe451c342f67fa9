"""Nothing lost: SIGKILL / SIGINT / --max-minutes then --resume end bitwise equal to an uninterrupted
run (CPU); a non-finite reward stops training with the quantity named and the last good checkpoint kept."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ate_jax import checkpoint
from ate_jax import config as cfg
from ate_jax.runner import run_training
from ate_jax.train import make_trainer
from envs.point_mass import PointMass
from experiments.analyze import load_run

ROOT = Path(__file__).resolve().parents[1]
# one-iteration chunks, each with its checkpoint: kills land between and inside saves. Each process the tests start
# pays its start-up and every chunk its save, so no more chunks than six kills at distinct steps need.
N_EPOCHS = 30
TINY = [
    "--set",
    "batch_size=800",
    "--set",
    f"n_epochs={N_EPOCHS}",
    "--set",
    "log_every=1",
    "--set",
    "opt_epochs=1",
    "--set",
    "eval_episodes=1",
    "--checkpoint-every",
    "1",
]


def train_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "experiments.train", *args]


def child_env() -> dict:
    # the suite's compilation cache (tests/conftest.py) comes with os.environ: each run here compiles the
    # same tiny training step, so only the first pays for it
    return {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}


def run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=ROOT, env=child_env(), capture_output=True, text=True, timeout=600, **kw)


def latest_checkpoint(run_dir: Path) -> int:
    folder = run_dir / "checkpoints"
    steps = [int(p.name) for p in folder.iterdir() if p.name.isdigit()] if folder.is_dir() else []
    return max(steps, default=0)


def final_params(run_dir: Path):
    return jax.tree.leaves(load_run(run_dir)[1])


def bitwise_equal(a, b) -> bool:
    return len(a) == len(b) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b))


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reference") / "run"
    done = run(train_cmd(*TINY, "--seed", "3", "--out", str(out)))
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture
def compiled_here():
    """This process compiles afresh: the suite's cache would hand it the executable a subprocess compiled."""
    enabled = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    yield
    jax.config.update("jax_enable_compilation_cache", enabled)


@pytest.mark.processes
def test_same_seed_in_two_processes_is_bitwise_identical(uninterrupted, tmp_path, compiled_here):
    from experiments import train as cli

    out = tmp_path / "again"  # this process (the reference ran in a subprocess), compiled afresh
    assert cli.main([*TINY, "--seed", "3", "--out", str(out)]) == 0
    assert bitwise_equal(final_params(out), final_params(uninterrupted))
    assert (out / "metrics.csv").read_text().count("\n") == (uninterrupted / "metrics.csv").read_text().count("\n")


@pytest.mark.processes
def test_sigkill_at_random_points_then_resume_is_bitwise_identical(uninterrupted, tmp_path):
    out = tmp_path / "killed"
    rng = random.Random(0)
    kill_points = []  # (checkpoint step at the kill, delay s) per kill
    fresh = train_cmd(*TINY, "--seed", "3", "--out", str(out), "--overwrite")
    cmd = fresh
    for i in range(6):
        before = latest_checkpoint(out) if out.exists() else 0
        proc = subprocess.Popen(
            cmd, cwd=ROOT, env=child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
        )
        if i == 0:  # during start-up or compilation, before any checkpoint
            delay = rng.uniform(1.0, 3.0)
        else:  # past a fresh checkpoint, somewhere in the next chunks or saves
            while latest_checkpoint(out) <= before and proc.poll() is None:
                time.sleep(0.01)
            delay = rng.uniform(0.0, 0.12)
        time.sleep(delay)
        assert proc.poll() is None, "the run ended before its kill point"
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        kill_points.append((latest_checkpoint(out), round(delay, 3)))
        # killed before its first checkpoint: the run starts over; else it resumes, at the same cadence
        cmd = train_cmd("--resume", str(out), "--checkpoint-every", "1") if latest_checkpoint(out) else fresh
    print("kill points (checkpoint step, delay s):", kill_points)
    assert len({step for step, _ in kill_points}) >= 5, kill_points
    done = run(cmd)
    assert done.returncode == 0, done.stderr
    assert bitwise_equal(final_params(out), final_params(uninterrupted))
    rows = (out / "metrics.csv").read_text().splitlines()
    reference = (uninterrupted / "metrics.csv").read_text().splitlines()
    assert len(rows) == N_EPOCHS + 1  # header + one row per iteration: none lost, none repeated
    strip_wall = lambda lines: [",".join(line.split(",")[:-1]) for line in lines]  # wall_s, the last column, differs
    assert rows[0] == reference[0] and strip_wall(rows[1:]) == strip_wall(reference[1:])
    walls = [float(line.split(",")[-1]) for line in rows[1:]]
    assert walls == sorted(walls)  # wall_s adds the killed processes' training time: it never restarts from 0


@pytest.mark.processes
def test_sigint_checkpoints_and_resumes_and_max_minutes_stops(uninterrupted, tmp_path):
    out = tmp_path / "interrupted"
    proc = subprocess.Popen(
        train_cmd(*TINY, "--seed", "3", "--out", str(out)),
        cwd=ROOT,
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    while latest_checkpoint(out) < 2 and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert f"resume with: python -m experiments.train --resume {out}" in err
    stopped_at = latest_checkpoint(out)
    assert 2 <= stopped_at < N_EPOCHS
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["stopped"] == "SIGINT" and summary["iterations"] == stopped_at

    limited = run(train_cmd("--resume", str(out), "--max-minutes", "0.0001"))  # one chunk, then the limit
    assert limited.returncode == 3, limited.stderr
    assert latest_checkpoint(out) == stopped_at + 1
    done = run(train_cmd("--resume", str(out)))
    assert done.returncode == 0, done.stderr
    assert bitwise_equal(final_params(out), final_params(uninterrupted))


@pytest.mark.processes
def test_second_sigint_exits_at_once_keeping_a_complete_checkpoint(tmp_path):
    out = tmp_path / "twice"
    proc = subprocess.Popen(
        train_cmd(*TINY, "--out", str(out)),
        cwd=ROOT,
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    while latest_checkpoint(out) < 1 and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "again: exiting now" in err
    step = latest_checkpoint(out)
    assert 1 <= step < N_EPOCHS
    resumed = run(train_cmd("--resume", str(out), "--max-minutes", "0.0001"))
    assert resumed.returncode == 3, resumed.stderr  # the kept checkpoint restores and trains on


@dataclass(frozen=True)
class NanRewardPointMass:
    """Test-only env: PointMass whose reward is NaN at step 3 of an episode with probability `p`
    (drawn at reset), so a fixed seed poisons a later iteration, not the first."""

    inner: PointMass
    p: float

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def reset(self, key, task_id):
        k_env, k_poison = jax.random.split(key)
        state = self.inner.reset(k_env, task_id)
        return state.replace(sim=(state.sim, jax.random.uniform(k_poison) < self.p))

    def step(self, state, action):
        sim, poisoned = state.sim
        nxt = self.inner.step(state.replace(sim=sim), action)
        reward = jnp.where(poisoned & (nxt.steps == 3), jnp.nan, nxt.reward)
        return nxt.replace(sim=(nxt.sim, poisoned), reward=reward)


def test_nan_reward_stops_training_naming_it_and_keeps_the_last_good_checkpoint(tmp_path, capsys):
    config = cfg.preset("pointmass/ate-ppo").replace(
        batch_size=800, n_epochs=12, log_every=2, opt_epochs=1, eval_episodes=1
    )
    trainer = make_trainer(config, NanRewardPointMass(PointMass(), 0.01))
    out = tmp_path / "nan"
    out.mkdir()
    summary = run_training(trainer, seed=0, out=out, checkpoint_every=2)
    assert summary["status"] == "failed"
    stopped = summary["stopped"]
    bad = int(stopped.split("iteration ")[1].split(":")[0])
    assert 2 < bad < 12, stopped  # the seed poisons a later iteration (precondition of this test)
    assert stopped.split(": ")[1].startswith("reward from the env, "), stopped  # the cause first
    assert "protagonist loss" in stopped and "policy parameters" in stopped, stopped
    assert summary["iterations"] == bad  # metrics up to the bad iteration, none after
    step = checkpoint.latest_step(out / "checkpoints")
    assert step == bad - 1 - (bad - 1) % 2  # the chunk boundary before the bad chunk
    state, _ = checkpoint.restore(
        out / "checkpoints", jax.eval_shape(trainer.init, jax.random.PRNGKey(0)), {"env": "pointmass"}
    )
    assert all(bool(np.all(np.isfinite(x))) for x in jax.tree.leaves(state.params))
    assert int(state.iteration) == step


def _truncate_state(step_dir: Path) -> None:
    files = sorted(
        (p for p in (step_dir / "state").rglob("*") if p.is_file() and p.stat().st_size > 64),
        key=lambda p: -p.stat().st_size,
    )
    files[0].write_bytes(files[0].read_bytes()[: files[0].stat().st_size // 2])


def test_an_unreadable_checkpoint_falls_back_to_the_one_before_and_loses_nothing(uninterrupted, tmp_path, capsys):
    import shutil

    from experiments import train as cli

    out = tmp_path / "corrupt"
    shutil.copytree(uninterrupted, out)
    last = latest_checkpoint(out)
    _truncate_state(out / "checkpoints" / str(last))
    assert cli.main(["--resume", str(out)]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning: checkpoint ")]
    assert len(warnings) == 1 and "unreadable" in warnings[0] and f"resuming from checkpoint {last - 1}" in warnings[0]
    assert (out / "checkpoints" / f"{last}.unreadable").is_dir() and latest_checkpoint(out) == last
    assert bitwise_equal(final_params(out), final_params(uninterrupted))  # the last iteration trained again


def test_no_readable_checkpoint_is_refused_in_one_line(uninterrupted, tmp_path, capsys):
    import shutil

    from experiments import train as cli

    out = tmp_path / "corrupt"
    shutil.copytree(uninterrupted, out)
    for step in checkpoint.all_steps(out / "checkpoints"):
        _truncate_state(out / "checkpoints" / str(step))
    assert cli.main(["--resume", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: checkpoint ") and "unreadable" in err[-1], err
    assert all(line.startswith(("warning: checkpoint ", "error: checkpoint ")) for line in err), err


def test_sweep_resumes_per_member_to_the_uninterrupted_result(tmp_path, capsys):
    from experiments import sweep as sweep_cli

    args = [
        "--env",
        "pointmass",
        "--algos",
        "ate-ppo",
        "--seeds",
        "2",
        "--no-analysis",
        "--checkpoint-every",
        "1",
        "--set",
        "batch_size=800",
        "--set",
        "n_epochs=4",
        "--set",
        "log_every=1",
        "--set",
        "opt_epochs=1",
        "--set",
        "eval_episodes=1",
    ]
    assert sweep_cli.main(args + ["--out", str(tmp_path / "whole")]) == 0
    assert (
        sweep_cli.main(args + ["--out", str(tmp_path / "cut"), "--max-minutes", "0.0001"]) == 3
    )  # one chunk, then the limit
    assert "resume with: python -m experiments.sweep --resume" in capsys.readouterr().err
    codes = []
    while not codes or codes[-1] == 3:
        codes.append(sweep_cli.main(["--resume", str(tmp_path / "cut"), "--max-minutes", "0.0001"]))
    assert codes == [3, 3, 0]  # iterations 2, 3, then 4 and the tables
    for seed in ("s0", "s1"):
        assert bitwise_equal(
            final_params(tmp_path / "whole" / "ate-ppo" / seed), final_params(tmp_path / "cut" / "ate-ppo" / seed)
        )
    assert (
        json.loads((tmp_path / "cut" / "table.json").read_text()).keys()
        == json.loads((tmp_path / "whole" / "table.json").read_text()).keys()
    )


def test_until_now_tabulates_a_cut_sweep_where_its_checkpoints_stand(tmp_path, capsys):
    from experiments import sweep as sweep_cli

    out = tmp_path / "cut"
    args = [
        "--env",
        "pointmass",
        "--algos",
        "te-ppo",
        "--seeds",
        "2",
        "--no-analysis",
        "--checkpoint-every",
        "1",
        "--set",
        "batch_size=800",
        "--set",
        "n_epochs=4",
        "--set",
        "log_every=1",
        "--set",
        "opt_epochs=1",
        "--set",
        "eval_episodes=1",
    ]
    with pytest.raises(SystemExit) as usage:  # only with --resume
        sweep_cli.main(["--until-now"] + args + ["--out", str(out)])
    assert usage.value.code == 2
    assert "--until-now goes with --resume" in capsys.readouterr().err
    assert sweep_cli.main(args + ["--out", str(out), "--max-minutes", "0.0001"]) == 3  # one iteration, then the limit
    saved = final_params(out / "te-ppo" / "s0")
    assert sweep_cli.main(["--resume", str(out), "--until-now"]) == 0
    table = json.loads((out / "table.json").read_text())
    cell = table["cells"]["te-ppo"]
    assert (cell["iterations"], cell["planned_iterations"]) == (1, 4)
    assert cell["eval"]["deterministic"]["return"]["n"] == 2
    assert "| 1 of 4 |" in (out / "table.md").read_text()
    assert bitwise_equal(final_params(out / "te-ppo" / "s0"), saved)  # trained no further
    summary = json.loads((out / "te-ppo" / "s0" / "summary.json").read_text())
    assert summary["iterations"] == 1 and summary["status"] == "done"
