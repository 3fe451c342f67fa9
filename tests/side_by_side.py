"""What the Meta-World task tests share: an MJX env compiled once per module, metaworld's own env beside it, and the
three walks they compare the two on (random actions, the reward port fed native states, the scripted expert).

Each walk asserts what holds for every task and yields or returns the rest for the test's own, measured, bounds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np

from envs.metaworld.native import make_native_env
from envs.metaworld.sawyer import Readout, SawyerEnv


def compiled_env(task, n_variations: int) -> tuple[SawyerEnv, Callable, Callable]:
    """The MJX env and its jitted reset and step (a module fixture keeps them, so each compiles once).

    With MJX's own Cholesky (LAPACK), which compiles in about 0.6x the time of the CPU default's unrolled one;
    tests/test_mjx_swaps.py checks that MJX's solver steps alike with either, so parity holds for either."""
    env = SawyerEnv(task, n_variations=n_variations, cholesky="lapack")
    return env, jax.jit(env.reset), jax.jit(env.step)


def native_env(metaworld_name: str, variation: int):
    """metaworld's env for the task and variation, reset: (env, first observation)."""
    env = make_native_env(metaworld_name, variation)
    obs, _ = env.reset()
    return env, obs


def expert(metaworld_name: str):
    """metaworld's scripted policy for the task, from its own map (as envs.metaworld.parity takes it)."""
    from metaworld.policies import ENV_POLICY_MAP

    return ENV_POLICY_MAP[metaworld_name]()


def _float32(x) -> jax.Array:
    return jnp.asarray(np.asarray(x), jnp.float32)


def random_replay(
    env_fns, metaworld_name: str, obs_atol: float, reward_atol: float, variation: int = 1, steps: int = 25
):
    """The same uniform random actions natively and in MJX from the same reset. Asserts obs and reward within the
    tolerances and the same success flag at every step; yields (MJX state, native obs, native info) for more checks."""
    _, reset, step = env_fns
    native, _ = native_env(metaworld_name, variation)
    state = reset(jax.random.PRNGKey(0), variation)
    for a in np.random.default_rng(0).uniform(-1, 1, (steps, 4)).astype(np.float32):
        obs, reward, _, _, info = native.step(a)
        state = step(state, jnp.asarray(a))
        np.testing.assert_allclose(np.asarray(state.obs), obs, atol=obs_atol)
        assert abs(float(state.reward) - reward) < reward_atol
        assert bool(state.success) == bool(info["success"])
        assert 0.0 <= float(state.reward) <= 10.0 and not bool(state.terminated)
        assert np.isfinite(np.asarray(state.sim.data.qpos)).all()
        yield state, obs, info


@dataclass
class NativeRewardStep:
    native: Any  # metaworld's env after the step
    reward: float  # metaworld's reward
    info: dict  # metaworld's info
    metrics: Any  # the port's metrics on the same state


def reward_on_native_states(env_fns, metaworld_name: str, steps: int, atol: float = 1e-4) -> Iterator[NativeRewardStep]:
    """The reward port alone: the expert drives the native env, and the port, fed each native observation and
    native positions, must give native reward (float32: within `atol`) and success. Yields each step for the
    test's checks of the metrics against metaworld's info."""
    env, reset, _ = env_fns
    native, obs = native_env(metaworld_name, 0)
    u = native.unwrapped
    sim = reset(jax.random.PRNGKey(0), 0).sim
    sim = sim.replace(
        target_pos=_float32(u._target_pos), obj_init_pos=_float32(u.obj_init_pos), init_tcp=_float32(u.init_tcp)
    )
    reward_fn = jax.jit(env.task.reward)
    policy = expert(metaworld_name)
    for _ in range(steps):
        a = policy.get_action(obs)
        obs, reward, _, _, info = native.step(a)
        pads = _float32(u.get_body_com("leftpad")), _float32(u.get_body_com("rightpad"))
        readout = Readout(_float32(obs[:3]), _float32(u.tcp_center), *pads, _float32(obs[:18]), _float32(obs))
        got, success, metrics = reward_fn(jnp.asarray(a, jnp.float32), readout, sim)
        assert abs(float(got) - reward) < atol
        assert bool(success) == bool(info["success"])
        yield NativeRewardStep(native, reward, info, metrics)


@dataclass
class ExpertRun:
    native_first: int | None  # the first step (from 1) metaworld counts a success, None if none
    mjx_first: int | None
    obs_error: np.ndarray  # [steps, 39]: |MJX obs - native obs| after each step
    success_mismatches: int  # steps where the two success flags differ
    state: Any  # MJX's last state
    native: Any  # metaworld's env at the end
    native_obs: np.ndarray  # its last observation


def expert_side_by_side(env_fns, metaworld_name: str, steps: int) -> ExpertRun:
    """metaworld's expert on variation 0, one copy driven by native observations, one by MJX's."""
    _, reset, step = env_fns
    native, native_obs = native_env(metaworld_name, 0)
    native_policy, policy = expert(metaworld_name), expert(metaworld_name)
    state = reset(jax.random.PRNGKey(0), 0)
    native_first = mjx_first = None
    errors, mismatches = [], 0
    for t in range(1, steps + 1):
        native_obs, _, _, _, info = native.step(native_policy.get_action(native_obs))
        state = step(state, jnp.asarray(policy.get_action(np.asarray(state.obs, np.float64)), jnp.float32))
        errors.append(np.abs(np.asarray(state.obs) - native_obs))
        mismatches += bool(state.success) != bool(info["success"])
        native_first = native_first or (t if info["success"] else None)
        mjx_first = mjx_first or (t if bool(state.success) else None)
        assert 0.0 <= float(state.reward) <= 10.0
    return ExpertRun(native_first, mjx_first, np.stack(errors), mismatches, state, native, native_obs)
