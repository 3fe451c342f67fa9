"""experiments.train: bad input fails in one line before tracing; a tiny run writes the whole run folder."""

import csv
import json

import jax
import numpy as np
import pytest

from ate_jax import checkpoint
from ate_jax import config as cfg
from ate_jax import train as train_mod
from envs.registry import build_env
from experiments import train as cli
from tests.counting import iteration_programs

TINY = [
    "--set",
    "batch_size=800",
    "--set",
    "n_epochs=4",
    "--set",
    "log_every=2",
    "--set",
    "opt_epochs=1",
    "--set",
    "eval_episodes=2",
]

BAD_INPUTS = [
    (["--env", "nope"], "unknown env 'nope': expected one of pointmass, navigation, mt5, push, drawer-open"),
    (["--algo", "sac"], "unknown algo 'sac': expected one of te-ppo, ate-ppo"),
    (["--set", "no_such_field=1"], "unknown config field 'no_such_field'"),
    (["--set", "pr_lr=-1"], "pr_lr=-1.0: must be > 0.0"),
    (["--set", "pr_lr=fast"], "pr_lr='fast': expected a finite number"),
    (["--set", "latent_length=0"], "latent_length=0: must be > 0"),
    (["--set", "latent_length=2.5"], "latent_length='2.5': expected an integer"),
    (["--set", "batch_size=850"], "batch_size=850: must be a multiple of the episode length 100"),
    (["--set", "batch_size=500"], "batch_size=500: gives 5 episodes, not a multiple of the 4 tasks"),
    (["--set", "batch_size=-400"], "batch_size=-400: must be > 0"),
    (["--set", "learn_encoder_std=maybe"], "learn_encoder_std='maybe': expected true or false"),
    (["--set", "baseline=gp"], "baseline='gp': expected one of linear, mlp"),
    (["--set", "discount=1.5"], "discount=1.5: must be <= 1.0"),
    (["--set", "pol_hidden_sizes=32,0"], "pol_hidden_sizes=(32, 0): expected comma-separated positive integers"),
    (["--set", "pr_lr"], "--set 'pr_lr': expected FIELD=VALUE"),
    (["--set", "env=navigation"], "--set env: use --env instead"),
    (["--total-steps", "10"], "--total-steps 10: must be at least one iteration's 4000 env steps"),
    (["--seed", "-1"], "--seed -1: must be >= 0"),
    (["--set", "embedding_init_std=0.5"], "embedding_init_std=0.5: must lie in [embedding_min_std, embedding_max_std]"),
    (["--env-option", "n_variations=50"], "env 'pointmass' has no option 'n_variations': expected one of"),
    (["--env-option", "goal_radius"], "env option 'goal_radius': expected KEY=VALUE"),
    (["--env", "push", "--env-option", "n_variations=many"], "env option n_variations='many': expected int"),
    (["--env", "mt5", "--env-option", "n_variations=51"], "n_variations=51: expected 1..50"),
    (["--env", "push-wall", "--env-option", "variation_seed=-3"], "variation_seed=-3: must be >= 0"),
]


@pytest.mark.parametrize("argv, message", BAD_INPUTS)
def test_bad_input_is_one_line_before_tracing(argv, message, tmp_path, capsys):
    traces = iteration_programs()
    assert cli.main(argv + ["--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and message in err, err
    assert "\n" not in err
    assert iteration_programs() == traces
    assert not (tmp_path / "run").exists()


def test_existing_out_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert cli.main(["--out", str(out)]) == 2
    assert "exists and is not empty (pass --overwrite" in capsys.readouterr().err
    assert (out / "keep.txt").exists()


def test_help_documents_every_field(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.parse_args(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for flag in ("--env", "--algo", "--seed", "--total-steps", "--out", "--set", "--overwrite", "--reference-mode"):
        assert flag in text
    for name in cfg.FIELDS:
        if name not in ("env", "algo"):
            assert name in text, name


def test_env_options_reach_the_env():
    args = cli.parse_args(["--env", "navigation", "--env-option", "variant=reference", "--set", "env_variant=paper"])
    config = cli.build_config(args)
    assert config.env_options == "variant=reference"
    assert build_env(config).variant == "reference"  # an explicit env option wins over env_variant
    config = cli.build_config(
        cli.parse_args(["--env", "push-wall", "--env-option", "n_variations=3", "--env-option", "variation_seed=2"])
    )
    assert config.env_options == "n_variations=3,variation_seed=2"
    env = build_env(config)  # builds the task description only (no MJX until reset)
    assert (env.n_variations, env.variation_seed) == (3, 2)


def test_meta_world_tasks_train_with_the_mt5_table():
    mt5 = cfg.preset("mt5/te-ppo")
    for name in ("push", "push-wall", "faucet-open"):
        config = cfg.preset(f"{name}/te-ppo")
        assert config.env == name and config.replace(env="mt5") == mt5
    assert build_env(cfg.preset("push-wall/te-ppo")).n_variations == 50  # transfer tasks: 50 goals
    assert build_env(cfg.preset("push/te-ppo")).n_variations == 1


def test_every_preset_is_valid():
    n_tasks = {"pointmass": 4, "navigation": 3, "mt5": 5}
    for name in cfg.preset_names():
        env = name.split("/")[0]
        derived = cfg.validate(cfg.resolve(cfg.preset(name)), n_tasks[env], 500 if env == "mt5" else 100)
        assert derived.episodes_per_task == 10


def test_tiny_run_writes_the_run_folder(tmp_path, capsys):
    out = tmp_path / "run"
    one_deterministic = ["--set", "eval_deterministic_episodes=1"]
    assert (
        cli.main(
            ["--env", "pointmass", "--algo", "ate-ppo", "--seed", "1", "--out", str(out)] + TINY + one_deterministic
        )
        == 0
    )
    for name in ("config.json", "metrics.csv", "learning_curve.png", "summary.json"):
        assert (out / name).is_file(), name
    assert any((out / "tb").iterdir())
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
    assert [int(r["env_steps"]) for r in rows] == [800, 1600, 2400, 3200]
    for column in (
        "train_return/up",
        "train_success/left",
        "protagonist/loss",
        "adversary/loss",
        "kl",
        "policy_entropy",
        "wall_s",
    ):
        assert column in rows[0], column
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env"] == "pointmass" and summary["algo"] == "ate-ppo" and summary["seed"] == 1
    assert summary["env_steps"] == 3200 and summary["wall_s"] > 0
    for mode, episodes in (("deterministic", 1), ("stochastic", 2)):
        assert set(summary["eval"][mode]["per_task"]) == {"up", "right", "down", "left"}
        assert summary["eval"][mode]["episodes"] == episodes
    assert summary["eval_return_mean"] == summary["eval"]["deterministic"]["return_mean"]
    saved = json.loads((out / "config.json").read_text())
    assert saved["config"]["batch_size"] == 800 and saved["config"]["latent_length"] == 4

    # the checkpoint holds the whole train state and restores to the same values
    config = cfg.from_dict(saved["config"])
    trainer = train_mod.make_trainer(config, build_env(config))
    like = trainer.init(jax.random.PRNGKey(0))
    state, meta = checkpoint.restore(out / "checkpoints", like, {"env": "pointmass", "algo": "ate-ppo"})
    assert int(state.iteration) == 4 and int(state.env_steps) == 3200
    assert meta["seed"] == 1
    assert any(not np.array_equal(a, b) for a, b in zip(jax.tree.leaves(state.params), jax.tree.leaves(like.params)))
    with pytest.raises(checkpoint.CheckpointError, match="env='pointmass', expected 'navigation'"):
        checkpoint.restore(out / "checkpoints", like, {"env": "navigation"})


@pytest.mark.processes
def test_the_compile_cache_still_hits_once_moved(tmp_path, cli_cache_folder):
    """A cache copied to another folder (or carried to another machine) loads what it holds: no absolute path
    of the folder may enter the programs' cache keys; `cache_record` tells the miss from the hit."""
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    probe = (
        "import sys, jax, jax.numpy as jnp\n"
        "from pathlib import Path\n"
        "from jax._src import monitoring\n"
        "from ate_jax.cli import enable_compile_cache\n"
        "from ate_jax.programs import cache_record\n"
        "jax.config.update('jax_persistent_cache_min_compile_time_secs', 0)\n"
        "events = []\n"
        "monitoring.register_event_listener(lambda event, **_: events.append(event))\n"
        "enable_compile_cache(Path(sys.argv[1]))\n"
        "def inner(x): return jnp.sin(x) @ x.T\n"
        "def outer(x): return inner(x)\n"
        "lowered = jax.jit(outer).lower(jnp.ones((8, 8)))\n"
        "_, record = cache_record(lowered.compile)\n"
        "print(events.count('/jax/compilation_cache/cache_hits'), events.count('/jax/compilation_cache/cache_misses'),\n"
        "      record['cache'], record['cache_key_s'] >= 0, record.get('cache_read_s', -1) >= 0,\n"
        "      lowered.as_text(debug_info=True).count('callsite('))\n"
    )
    # the CLI sets both; a location without the traceback to it names no call site
    cli_settings = ("JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES", "JAX_INCLUDE_FULL_TRACEBACKS_IN_LOCATIONS")
    environ = {k: v for k, v in os.environ.items() if k not in cli_settings}

    def hits_and_misses(root: Path) -> tuple[int, ...]:
        done = subprocess.run(
            [sys.executable, "-c", probe, str(root)],
            cwd=Path(__file__).resolve().parents[1],
            env=environ,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 0, done.stderr[-2000:]
        hits, misses, cache, *timed = done.stdout.split()
        return int(hits), int(misses), cache, *timed

    first = hits_and_misses(tmp_path / "here")  # ate_jax.programs.cache_record sees its compile miss, then hit
    assert first[0] == 0 and first[1] > 0 and first[2:] == ("miss", "True", "False", "0")
    shutil.copytree(tmp_path / "here", tmp_path / "there")
    assert hits_and_misses(tmp_path / "there") == (first[1], 0, "hit", "True", "True", "0")
