"""push-v3 in MJX against native metaworld: reset, random-action replay, the scripted expert.

MJX compiles slowly on CPU (about a minute per scene): one env, compiled once per module.
"""
import numpy as np
import pytest

import jax
import jax.numpy as jnp

from envs.metaworld.native import make_native_env
from envs.metaworld.sawyer import SawyerEnv
from envs.metaworld.tasks.push import Push

# tests/conftest.py sets XLA's CPU flag that MJX needs (MJX-NOTES.md).

N_VARIATIONS = 3


@pytest.fixture(scope="module")
def mjx_push():
    env = SawyerEnv(Push(), n_variations=N_VARIATIONS)
    return env, jax.jit(env.reset), jax.jit(env.step)


def native_push(variation: int):
    env = make_native_env("push-v3", variation)
    obs, _ = env.reset()
    return env, obs


def test_reset_and_random_replay_match_native(mjx_push):
    env, reset, step = mjx_push
    native, obs = native_push(1)
    state = reset(jax.random.PRNGKey(0), 1)
    assert state.obs.shape == (39,)
    np.testing.assert_allclose(np.asarray(state.obs), obs, atol=2e-4)
    actions = np.random.default_rng(0).uniform(-1, 1, (25, 4)).astype(np.float32)
    for a in actions:
        obs, reward, terminated, truncated, info = native.step(a)
        state = step(state, jnp.asarray(a))
        np.testing.assert_allclose(np.asarray(state.obs), obs, atol=2e-3)
        assert abs(float(state.reward) - reward) < 1e-2
        assert 0.0 <= float(state.reward) <= 10.0
        assert bool(state.success) == bool(info["success"])
        assert not bool(state.terminated)


def test_scripted_expert_succeeds_in_mjx(mjx_push):
    from metaworld.policies import SawyerPushV3Policy

    env, reset, step = mjx_push
    policy = SawyerPushV3Policy()
    state = reset(jax.random.PRNGKey(0), 0)
    successes = []
    for _ in range(90):
        state = step(state, jnp.asarray(policy.get_action(np.asarray(state.obs)), jnp.float32))
        successes.append(bool(state.success))
    assert any(successes)  # natively the expert first succeeds at step 62 on this variation


def test_push_keeps_the_deepest_16_of_its_20_contact_slots():
    """scene.py step 8: at most 12 of push's 20 slots touch in the parity run, so the plan caps them at 16."""
    import dataclasses

    from envs.metaworld import scene

    plan = Push().plan
    assert plan.max_contacts == 16
    capped, every_slot = scene.make_mjx_ready(plan), scene.make_mjx_ready(dataclasses.replace(plan, max_contacts=None))
    assert (scene.census(capped).mjx_constraint_rows, scene.census(every_slot).mjx_constraint_rows) == (63, 75)
