"""The native metaworld bridge: task-id mapping, reset parity with MJX, host policy, experiments.evaluate.

Run folders here hold the initial (untrained) params, written by the runner's
own writers: the bridge is the same for any params, and training would add two
MJX compiles (training scan, post-training evaluation). The module compiles
MJX push once: the vmapped reset of its two variations (shared by the parity
test and the CLI through native._batched_reset).
"""

import json

import gymnasium as gym
import jax
import numpy as np
import pytest

from ate_jax import checkpoint
from ate_jax import config as cfg
from ate_jax.runner import checkpoint_meta, seed_keys, write_run_config
from ate_jax.train import make_trainer
from envs.metaworld import catalog, native
from envs.registry import build_env
from experiments import evaluate as cli
from experiments.native_eval import PolicyAgent, evaluate_native, make_host_policy

pytestmark = pytest.mark.mjx  # needs Meta-World / MuJoCo MJX scenes, compile-heavy on CPU: `make test-fast` skips it

PUSH_VARIATIONS = 2


def write_untrained_run(out, config: cfg.Config, seed: int = 0):
    """A run folder as experiments.train writes it (config.json, checkpoints/0) holding the initial state."""
    trainer = make_trainer(config, build_env(config))
    state = jax.jit(trainer.init)(seed_keys(seed)[0])
    meta = checkpoint_meta(trainer, seed)
    out.mkdir(parents=True)
    write_run_config(out, trainer, meta)
    checkpoint.save(
        out / "checkpoints", 0, state, meta, [{"iteration": 0, "env_steps": 0}]
    )  # orbax saves no empty arrays
    return trainer, state.params


@pytest.fixture(scope="module")
def push_run(tmp_path_factory):
    config = cfg.preset("push/te-ppo").replace(
        batch_size=500 * PUSH_VARIATIONS, env_options=f"n_variations={PUSH_VARIATIONS}"
    )
    out = tmp_path_factory.mktemp("bridge") / "push"
    trainer, params = write_untrained_run(out, config)
    return out, trainer, params


@pytest.fixture(scope="module")
def push_mjx_obs(push_run):
    """[2, 39] MJX reset obs of task ids 0, 1 (the module's one MJX compile)."""
    _, trainer, _ = push_run
    return native.mjx_reset_obs(trainer.base_env, native.tasks_of(trainer.base_env))


@pytest.fixture(scope="module")
def pointmass_run(tmp_path_factory):
    config = cfg.preset("pointmass/te-ppo").replace(eval_episodes=2)
    out = tmp_path_factory.mktemp("bridge") / "pointmass"
    trainer, params = write_untrained_run(out, config)
    return out, trainer, params


class RecordingAgent:
    """Wraps an Agent and keeps every batch of observations it is asked to act on."""

    def __init__(self, agent):
        self.agent, self.seen = agent, []

    def reset(self, env_mask):
        self.agent.reset(env_mask)

    def eval_action(self, observations):
        self.seen.append(np.array(observations))
        return self.agent.eval_action(observations)


class ExpertAgent:
    """metaworld's scripted expert as a metaworld.evaluation Agent."""

    def __init__(self, policy):
        self.policy = policy

    def reset(self, env_mask):
        pass

    def eval_action(self, observations):
        return np.stack([self.policy.get_action(o) for o in observations])


def run_cli(argv, capsys) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of experiments.evaluate, argparse exits included."""
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as e:
        code = e.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


# ---------------------------------------------------------------- task ids -> native tasks (no compile)


def test_native_tasks_follow_the_trained_task_ids():
    push = native.native_tasks("push", "n_variations=3,variation_seed=1")
    assert [(t.task_id, t.variation, t.variation_seed, t.name) for t in push] == [
        (i, i, 1, f"push/{i}") for i in range(3)
    ]
    assert {t.metaworld_name for t in push} == {"push-v3"}
    assert len(native.native_tasks("push-wall")) == catalog.DEFAULT_VARIATIONS["push-wall"]

    mt5 = native.native_tasks("mt5", "n_variations=2")
    assert [t.task_id for t in mt5] == [k for k in range(5) for _ in range(2)]
    assert [t.name for t in mt5[::2]] == list(catalog.MT5)
    assert [t.variation for t in native.episode_tasks(mt5, 3, 5)] == [0, 1, 0, 1, 0]
    assert {t.name for t in native.episode_tasks(mt5, 3, 5)} == {"drawer-open"}


@pytest.mark.parametrize("env", ["pointmass", "navigation"])
def test_non_metaworld_envs_have_no_native_backend(env):
    with pytest.raises(ValueError, match="no native metaworld backend"):
        native.native_tasks(env)


def test_reset_check_names_the_worst_task():
    tasks = native.native_tasks("push", "n_variations=2")
    a = np.zeros((2, 39))
    assert native.check_reset_obs(a, a + 5e-4, tasks) == pytest.approx(5e-4)
    b = a.copy()
    b[1, 7] = 0.01
    with pytest.raises(native.ResetMismatch, match=r"push/1 .*variation 1.*obs index 7\)") as e:
        native.check_reset_obs(a, b, tasks)
    assert "\n" not in str(e.value)
    b[1, 7] = np.nan
    with pytest.raises(native.ResetMismatch):
        native.check_reset_obs(a, b, tasks)


def test_table_gap_is_mjx_minus_native():
    def result(success):
        return {
            "success_mean": success,
            "return_mean": 1.0,
            "per_task": {"push/0": {"success": success, "return_mean": 1.0, "return_std": 0.5}},
        }

    text = cli.table({"native": result(0.25), "mjx": result(1.0)}, ["push/0"])
    rows = text.splitlines()
    assert len(rows) == 4 and rows[2].startswith("| push/0 | 0.25 | 1.0 ± 0.5 | 1.00 | 1.0 ± 0.5 | +0.75 |")
    assert rows[3].endswith("| +0.75 |")


# ---------------------------------------------------------------- native vs MJX (one push compile)


def test_policy_sees_the_mjx_reset_obs_natively(push_run, push_mjx_obs):
    """The obs the host policy gets after a native reset equal MJX's for the same task id, to RESET_OBS_TOL
    (1e-3 abs; parity.py measures < 1e-4), also when one env is switched between variations."""
    _, trainer, params = push_run
    tasks = native.tasks_of(trainer.base_env)
    assert (
        abs(push_mjx_obs[0] - push_mjx_obs[1]).max() > 10 * native.RESET_OBS_TOL
    )  # the variations differ: the check can fail
    envs = native.NativeEnvs()
    policy = make_host_policy(trainer.networks, params)
    for task in reversed(tasks):  # variation 1 first, then the same env set back to 0
        agent = RecordingAgent(PolicyAgent(policy, [task.task_id], jax.random.PRNGKey(0)))
        native.run_episode(envs(task), agent, max_steps=2)
        assert agent.seen[0].shape == (1, 39)
        np.testing.assert_allclose(agent.seen[0][0], push_mjx_obs[task.task_id], atol=native.RESET_OBS_TOL, rtol=0)
    err = native.check_reset_obs(native.native_reset_obs(tasks), push_mjx_obs, tasks)
    assert err <= native.RESET_OBS_TOL
    with pytest.raises(native.ResetMismatch, match=r"push/\d .*differs from the MJX env"):
        native.check_reset_obs(native.native_reset_obs(tasks), push_mjx_obs[::-1], tasks)


def test_expert_succeeds_natively_as_metaworld_counts_it():
    """The scripted push expert, as an Agent, succeeds on variation 0; run_episode's success agrees with
    metaworld.evaluation.evaluation's (which ends the episode at the first success)."""
    from metaworld.evaluation import evaluation
    from metaworld.policies import SawyerPushV3Policy
    from metaworld.wrappers import AutoTerminateOnSuccessWrapper

    task = native.native_tasks("push")[0]
    episode = native.run_episode(task.make_env(), ExpertAgent(SawyerPushV3Policy()))
    assert episode.success and episode.first_success is not None and episode.first_success < episode.length == 500
    assert episode.ret > 0

    def wrapped():
        return gym.wrappers.RecordEpisodeStatistics(AutoTerminateOnSuccessWrapper(task.make_env()))

    envs = gym.vector.SyncVectorEnv([wrapped], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    mean_success, _, per_task, returns = evaluation(ExpertAgent(SawyerPushV3Policy()), envs, num_episodes=1)
    assert per_task == {"push-v3": 1.0} and mean_success == 1.0
    assert (
        returns["push-v3"][0] < episode.ret
    )  # metaworld's return stops at the success step, ours runs the whole episode


def test_native_results_do_not_depend_on_workers(push_run):
    """Stochastic episodes are keyed by (task id, episode): 1 worker in process == 2 spawned workers."""
    _, trainer, params = push_run
    tasks = native.tasks_of(trainer.base_env)
    key = jax.random.PRNGKey(3)
    one, two = (
        evaluate_native(trainer.networks, params, tasks, PUSH_VARIATIONS, 1, w, stochastic=True, key=key)
        for w in (1, 2)
    )
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(two)):
        np.testing.assert_array_equal(a, b)
    det = evaluate_native(trainer.networks, params, tasks, PUSH_VARIATIONS, 1, 1, stochastic=False, key=key)
    assert not np.array_equal(det.return_mean, one.return_mean)


def test_cli_native_writes_eval_json(push_run, push_mjx_obs, capsys):
    run, trainer, _ = push_run
    code, printed, err = run_cli(["--run", run, "--backend", "native", "--episodes", 2, "--workers", 1], capsys)
    assert code == 0, err
    out = json.loads((run / "eval-native.json").read_text())
    names = list(trainer.base_env.tasks.names)
    assert (
        out["backend"] == "native"
        and out["mode"] == "deterministic"
        and out["episodes"] == 2
        and out["checkpoint_step"] == 0
    )
    assert 0 <= out["reset_obs_max_err"] <= native.RESET_OBS_TOL
    assert list(out["per_task"]) == names
    for task in out["per_task"].values():
        assert 0.0 <= task["success"] <= 1.0 and task["episode_length"] == 500
        assert task["return_mean"] > 0 and task["return_std"] == pytest.approx(
            0.0, abs=1e-9
        )  # deterministic: both episodes alike
    assert out["success_mean"] == pytest.approx(np.mean([t["success"] for t in out["per_task"].values()]))
    rows = printed.splitlines()
    assert rows[0].startswith("| task | native success | native return |") and [
        r.split(" | ")[0] for r in rows[2:]
    ] == [f"| {n}" for n in names + ["mean"]]
    assert not (run / "eval-mjx.json").exists()


# ---------------------------------------------------------------- MJX backend (pointmass: no MuJoCo) and bad input


def test_cli_mjx_repeats_the_post_training_evaluation(pointmass_run, capsys):
    from ate_jax.runner import evaluate_policy

    run, trainer, params = pointmass_run
    code, _, err = run_cli(["--run", run, "--backend", "mjx", "--episodes", trainer.config.eval_episodes], capsys)
    assert code == 0, err
    out = json.loads((run / "eval-mjx.json").read_text())
    expected = evaluate_policy(trainer, params, seed_keys(0)[1])["deterministic"]
    assert out["per_task"].keys() == expected["per_task"].keys()
    for name, task in expected["per_task"].items():
        assert out["per_task"][name] == pytest.approx(task, rel=1e-5, abs=1e-6)


def test_bad_input_is_one_line_exit_2(push_run, pointmass_run, tmp_path, capsys):
    push, pointmass = push_run[0], pointmass_run[0]
    no_checkpoint = tmp_path / "no-checkpoint"
    no_checkpoint.mkdir()
    (no_checkpoint / "config.json").write_text((push / "config.json").read_text())
    cases = {
        "no native metaworld backend": ["--run", pointmass, "--backend", "native"],
        "no checkpoint": ["--run", no_checkpoint],
        "not a folder": ["--run", tmp_path / "missing"],
        "invalid choice": ["--run", push, "--backend", "gpu"],
        "--episodes": ["--run", push, "--episodes", 0],
        "--workers": ["--run", push, "--workers", 0],
    }
    for words, argv in cases.items():
        code, _, err = run_cli(argv, capsys)
        assert code == 2, (argv, err)
        assert err.startswith("error: ") and err.count("\n") == 1 and words in err, err
    code, _, err = run_cli(["--run", pointmass, "--backend", "both"], capsys)
    assert code == 2 and "no native metaworld backend" in err
