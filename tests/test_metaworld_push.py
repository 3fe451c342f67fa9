"""push-v3 in MJX against native metaworld: reset, random-action replay, the scripted expert.

MJX compiles slowly on CPU (about a minute per scene): one env, compiled once per module.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.metaworld.tasks.push import Push
from tests.side_by_side import compiled_env, expert, native_env, random_replay

pytestmark = pytest.mark.mjx  # needs Meta-World / MuJoCo MJX scenes, compile-heavy on CPU: `make test-fast` skips it

# tests/conftest.py sets XLA's CPU flag that MJX needs (MJX-NOTES.md).

NAME = "push-v3"
N_VARIATIONS = 3


@pytest.fixture(scope="module")
def mjx_push():
    return compiled_env(Push(), N_VARIATIONS)


def test_reset_and_random_replay_match_native(mjx_push):
    _, reset, _ = mjx_push
    _, obs = native_env(NAME, 1)
    state = reset(jax.random.PRNGKey(0), 1)
    assert state.obs.shape == (39,)
    np.testing.assert_allclose(np.asarray(state.obs), obs, atol=2e-4)
    assert len(list(random_replay(mjx_push, NAME, obs_atol=2e-3, reward_atol=1e-2))) == 25


def test_scripted_expert_succeeds_in_mjx(mjx_push):
    env, reset, step = mjx_push
    policy = expert(NAME)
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
