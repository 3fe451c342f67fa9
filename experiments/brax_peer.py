"""A peer for the train benchmark: Brax's PPO trainer on our PointMass env.

    from experiments import brax_peer
    if brax_peer.available():
        row = brax_peer.ppo_throughput(config, iterations=10)

Brax is optional (`pip install .[bench]`): nothing here imports it at module
import time, and `available()` says whether it can be imported.

The env is our multi-task PointMass (`envs.point_mass.PointMass`) behind the
`brax.envs.base.Env` interface: each reset draws a task uniformly and appends
its one-hot id to the observation (Brax's PPO has no task encoder), `done` is
the env's termination, and Brax's own wrappers add the time limit
(`episode_length` = PointMass's 100 steps) and the automatic reset. With
`single_task=True` only task 0 is used and the observation stays PointMass's.

The batch is matched to our preset: `num_envs` = our episodes per iteration
(batch_size / episode length), `unroll_length` = the episode length and one
minibatch of `num_envs` unrolls, so one Brax training step collects
num_envs x episode_length = our batch_size env steps, then runs
`num_updates_per_batch` = our opt_epochs passes over it. Policy: the preset's
`pol_hidden_sizes` (32, 16) with its activation; Brax's PPO also needs a value
network, given the preset's `vf_hidden_sizes` (ours fits a linear baseline).

Timing: `num_evals=EPOCHS + 1` with evaluation off makes Brax run EPOCHS (3)
training epochs of `iterations` training steps each and call `progress_fn`
after each. The first two warm up: compilation (once, see EPOCHS), env reset
and init; the last is timed between the last two calls (`steps_per_s`), and Brax's own
`training/sps` of that epoch is kept beside it. compile_s = the warm-up
epochs' time minus as many timed epochs.

Compatibility: brax 0.14.2 calls `jax.device_put_replicated`, which jax 0.10
removed, and relies on implicit rank promotion (which this project's tests make
an error); `_jax_compat` lends an equivalent function to `jax` and allows rank
promotion for the duration of the training call only.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ate_jax import config as cfg
from envs.point_mass import PointMass

BRAX_VERSION = "0.14.2"  # the one tested (pyproject's `bench` extra)
# Training epochs Brax runs; the last is timed. Under jax 0.10's pmap (jit-based), brax 0.14.2's
# pmapped epoch compiles again when its inputs' shardings change: with use_pmap_on_reset=False
# the second call recompiles (the env state came from a jit, later from the pmap). With
# use_pmap_on_reset=True it compiles once; two warm-up epochs keep the timed one clean either way.
EPOCHS = 3


def available() -> bool:
    """Whether brax's PPO trainer and env base can be imported (without importing them)."""
    try:
        return importlib.util.find_spec("brax") is not None
    except (ImportError, ValueError):
        return False


def brax_version() -> str | None:
    if not available():
        return None
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("brax")
    except PackageNotFoundError:
        return None


def _device_put_replicated(x, devices):
    """What jax.device_put_replicated did (removed in jax 0.10): x stacked once per device, one slice each."""
    sharding = jax.sharding.NamedSharding(
        jax.sharding.Mesh(np.asarray(devices), ("i",)), jax.sharding.PartitionSpec("i")
    )
    return jax.tree.map(lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices)), sharding), x)


@contextlib.contextmanager
def _jax_compat():
    """brax 0.14.2 calls jax.device_put_replicated, which jax 0.10 removed: lend it back while brax trains;
    and allow implicit rank promotion there (brax uses it; this project's tests make it an error)."""
    try:
        jax.device_put_replicated  # noqa: B018
        missing = False
    except AttributeError:
        missing = True
    if missing:
        jax.device_put_replicated = _device_put_replicated
    try:
        with jax.numpy_rank_promotion("allow"):  # brax relies on implicit rank promotion (our tests raise on it)
            yield
    finally:
        if missing:
            del jax.device_put_replicated


def make_brax_env(env: PointMass | None = None, single_task: bool = False):
    """Our PointMass as a `brax.envs.base.Env` (imports brax)."""
    from brax.envs.base import Env as BraxEnv
    from brax.envs.base import State

    base = env if env is not None else PointMass()
    n_tasks = base.tasks.n_tasks

    class PointMassBrax(BraxEnv):
        """Multi-task PointMass with the task id one-hot in the observation."""

        def __init__(self):
            self.base = base
            self.single_task = single_task

        def _obs(self, s) -> jax.Array:
            if self.single_task:
                return s.obs
            return jnp.concatenate([s.obs, jax.nn.one_hot(s.task_id, n_tasks, dtype=s.obs.dtype)])

        def reset(self, rng: jax.Array) -> State:
            task = jnp.zeros((), jnp.int32) if self.single_task else jax.random.randint(rng, (), 0, n_tasks)
            s = self.base.reset(rng, task)
            return State(
                pipeline_state=s,
                obs=self._obs(s),
                reward=s.reward,
                done=s.terminated.astype(jnp.float32),
                metrics={"success": s.success.astype(jnp.float32)},
            )

        def step(self, state: State, action: jax.Array) -> State:
            s = self.base.step(state.pipeline_state, action)
            return state.replace(
                pipeline_state=s,
                obs=self._obs(s),
                reward=s.reward,
                done=s.terminated.astype(jnp.float32),
                metrics={"success": s.success.astype(jnp.float32)},
            )

        @property
        def observation_size(self) -> int:
            return base.obs_size + (0 if single_task else n_tasks)

        @property
        def action_size(self) -> int:
            return base.action_size

        @property
        def backend(self) -> str:
            return "jax"

    return PointMassBrax()


def peer_settings(config: cfg.Config, episode_length: int = PointMass.max_episode_steps) -> dict[str, Any]:
    """Brax PPO arguments matching `config` (our PointMass preset, with any overrides) in batch shape and sizes."""
    if config.batch_size % episode_length:
        raise cfg.ConfigError(
            f"batch_size={config.batch_size}: must be a multiple of the episode length {episode_length}"
        )
    num_envs = config.batch_size // episode_length
    return dict(
        num_envs=num_envs,
        episode_length=episode_length,
        unroll_length=episode_length,
        batch_size=num_envs,
        num_minibatches=1,
        num_updates_per_batch=config.opt_epochs,
        learning_rate=config.pr_lr,
        entropy_cost=config.policy_ent_coeff,
        discounting=config.discount,
        gae_lambda=config.gae_lambda,
        clipping_epsilon=config.lr_clip_range,
        policy_hidden_layer_sizes=tuple(config.pol_hidden_sizes),
        value_hidden_layer_sizes=tuple(config.vf_hidden_sizes),
        activation=config.hidden_nonlinearity,
    )


def ppo_throughput(
    config: cfg.Config, iterations: int, seed: int = 0, single_task: bool = False, env: PointMass | None = None
) -> dict:
    """Brax PPO env-steps/s on PointMass after compile, `iterations` training steps timed.

    Returns a bench row: settings, compile_s, wall_s_per_iteration, steps_per_s (our own clock
    between progress_fn calls) and brax_sps (Brax's training/sps of the timed epoch)."""
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    base = env if env is not None else PointMass(variant=cfg.resolve(config).env_variant)
    settings = peer_settings(config, base.max_episode_steps)
    activation = {"tanh": jnp.tanh, "relu": jax.nn.relu}[settings["activation"]]
    network_factory = functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=settings["policy_hidden_layer_sizes"],
        value_hidden_layer_sizes=settings["value_hidden_layer_sizes"],
        activation=activation,
        distribution_type="normal",  # ours is a plain Gaussian policy
    )
    steps_per_iteration = settings["batch_size"] * settings["num_minibatches"] * settings["unroll_length"]
    calls: list[tuple[float, int, dict]] = []

    def progress(step: int, metrics: dict) -> None:
        calls.append((time.perf_counter(), int(step), {k: float(v) for k, v in metrics.items() if k == "training/sps"}))

    t0 = time.perf_counter()
    with _jax_compat():
        ppo.train(
            environment=make_brax_env(base, single_task),
            num_timesteps=EPOCHS * iterations * steps_per_iteration,
            max_devices_per_host=1,
            num_envs=settings["num_envs"],
            episode_length=settings["episode_length"],
            unroll_length=settings["unroll_length"],
            batch_size=settings["batch_size"],
            num_minibatches=settings["num_minibatches"],
            num_updates_per_batch=settings["num_updates_per_batch"],
            learning_rate=settings["learning_rate"],
            entropy_cost=settings["entropy_cost"],
            discounting=settings["discounting"],
            gae_lambda=settings["gae_lambda"],
            clipping_epsilon=settings["clipping_epsilon"],
            network_factory=network_factory,
            seed=seed,
            num_evals=EPOCHS + 1,  # EPOCHS training epochs of `iterations` steps, progress_fn after each
            run_evals=False,
            use_pmap_on_reset=True,
            progress_fn=progress,
        )
    if len(calls) != EPOCHS:
        raise RuntimeError(f"brax ppo.train called progress_fn {len(calls)} times, expected {EPOCHS}")
    (t1, s1, _), (t2, s2, m2) = calls[-2:]
    warm, timed = t1 - t0, t2 - t1
    steps = s2 - s1
    if steps != iterations * steps_per_iteration:
        raise RuntimeError(
            f"brax ran {steps} env steps in the timed epoch, expected {iterations * steps_per_iteration}"
        )
    return {
        "preset": "brax-ppo/pointmass" + ("-single-task" if single_task else ""),
        "algo": "brax ppo",
        "brax": brax_version(),
        "members": 1,
        "batch_size": steps_per_iteration,
        "iterations": iterations,
        "compile_s": max(warm - (EPOCHS - 1) * timed, 0.0),
        "warmup_epochs_s": warm,
        "wall_s": timed,
        "wall_s_per_iteration": timed / iterations,
        "steps_per_s": steps / timed,
        "brax_sps": m2.get("training/sps"),
        "settings": {k: list(v) if isinstance(v, tuple) else v for k, v in settings.items()},
    }
