"""PointMass, Navigation, the wrappers and the registry."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import registry
from envs.navigation import Navigation
from envs.point_mass import PointMass
from envs.wrappers import AutoReset, EpisodeLimit, compose

KEY = jax.random.PRNGKey(0)


def run_steps(env, state, actions):
    """Scans env.step over actions [T, ...]; returns the final state and the stacked states."""

    def body(s, a):
        s = env.step(s, a)
        return s, s

    return jax.lax.scan(body, state, actions)


# ----------------------------------------------------------------------------- PointMass


def test_pointmass_goals_by_task_id():
    env = PointMass()
    np.testing.assert_allclose(env.goals, [[0, 3], [3, 0], [0, -3], [-3, 0]])
    for k, goal in enumerate([(0, 3), (3, 0), (0, -3), (-3, 0)]):
        s = env.reset(KEY, jnp.int32(k))
        np.testing.assert_allclose(s.obs, [0.0, 0.0, 3.0], atol=1e-6)
        # moving one full step towards the goal shrinks the distance by exactly 0.1
        s = env.step(s, 0.1 * jnp.asarray(goal, jnp.float32) / 3.0)
        np.testing.assert_allclose(s.obs[2], 2.9, atol=1e-5)
        np.testing.assert_allclose(s.obs[:2], 0.1 * np.asarray(goal) / 3.0, atol=1e-6)


def test_pointmass_action_clipping_and_obs():
    env = PointMass()
    s = env.reset(KEY, jnp.int32(0))
    s = env.step(s, jnp.array([5.0, -5.0]))
    np.testing.assert_allclose(s.obs[:2], [0.1, -0.1], atol=1e-6)
    np.testing.assert_allclose(s.obs[2], math.hypot(0.1, 3.1), rtol=1e-6)
    np.testing.assert_allclose(s.metrics.distance, s.obs[2], rtol=1e-6)
    assert s.obs.shape == (env.obs_size,)
    assert int(s.steps) == 1


def test_pointmass_reference_reward_is_negative_distance():
    env = PointMass(variant="reference")
    s = env.step(env.reset(KEY, jnp.int32(1)), jnp.array([0.0, 0.05]))
    np.testing.assert_allclose(s.reward, -math.hypot(3.0, 0.05), rtol=1e-6)
    assert not bool(s.terminated)


def _near_goal_state(env, task):
    """A state 0.15 before the goal along the axis (one step away from reaching it)."""
    s = env.reset(KEY, jnp.int32(task))
    goal = env.goals[task]
    start = goal * (1.0 - 0.15 / 3.0)
    return s.replace(sim=start), goal


@pytest.mark.parametrize("variant", ["reference", "paper"])
def test_pointmass_reaching_goal(variant):
    env = PointMass(variant=variant)
    s, goal = _near_goal_state(env, 0)
    s = env.step(s, jnp.array([0.0, 0.1]))  # now 0.05 from the goal < sqrt(2)*0.1
    d = 0.05
    assert bool(s.terminated) and bool(s.success)
    assert not bool(s.truncated)
    expected = 10.0 - d if variant == "reference" else 10.0
    np.testing.assert_allclose(s.reward, expected, atol=1e-5)


def test_pointmass_goal_tolerance_boundary():
    env = PointMass()
    assert env.goal_tolerance == pytest.approx(math.sqrt(2) * 0.1)
    s = env.reset(KEY, jnp.int32(0))
    # 0.15 from the goal: not reached
    s_far = env.step(s.replace(sim=jnp.array([0.0, 2.75])), jnp.array([0.0, 0.1]))
    assert not bool(s_far.terminated)
    # 0.13 from the goal: reached (inside sqrt(2)*0.1 ~ 0.1414)
    s_in = env.step(s.replace(sim=jnp.array([0.0, 2.77])), jnp.array([0.0, 0.1]))
    assert bool(s_in.terminated)


def test_pointmass_paper_reward_sparse():
    env = PointMass(variant="paper")
    s = env.reset(KEY, jnp.int32(2))
    _, traj = run_steps(env, s, jnp.tile(jnp.array([0.1, 0.1]), (20, 1)))
    np.testing.assert_array_equal(np.asarray(traj.reward), 0.0)
    assert not bool(traj.terminated.any())


def test_pointmass_variant_validation():
    with pytest.raises(ValueError):
        PointMass(variant="bogus")


def test_pointmass_truncation_after_100_steps():
    benv = compose(PointMass(), episodes_per_task=1)
    state = benv.reset(KEY)
    # standing still at the origin: no goal is ever reached
    actions = jnp.zeros((100, benv.n_envs, 2))
    final, traj = run_steps(benv, state, actions)
    truncated = np.asarray(traj.truncated)  # [T, E]
    terminated = np.asarray(traj.terminated)
    assert not terminated.any()
    assert truncated[:99].sum() == 0
    assert truncated[99].all()
    # the step counter runs 1..99 then resets to 0 on the done step
    np.testing.assert_array_equal(np.asarray(traj.steps)[:99, 0], np.arange(1, 100))
    np.testing.assert_array_equal(np.asarray(final.steps), 0)


def test_pointmass_episode_limit_alone():
    env = EpisodeLimit(PointMass(), 5)
    assert env.max_episode_steps == 5
    s = env.reset(KEY, jnp.int32(0))
    _, traj = run_steps(env, s, jnp.zeros((5, 2)))
    np.testing.assert_array_equal(np.asarray(traj.truncated), [False] * 4 + [True])


def test_pointmass_terminated_not_truncated_at_limit():
    """Reaching the goal on the very last allowed step counts as terminated only."""
    env = EpisodeLimit(PointMass(), 1)
    s, _ = _near_goal_state(PointMass(), 0)
    s = env.step(s, jnp.array([0.0, 0.1]))
    assert bool(s.terminated) and not bool(s.truncated)


def test_pointmass_scripted_policy_reaches_goal_in_about_30_steps():
    env = PointMass()
    for task in range(4):
        s = env.reset(KEY, jnp.int32(task))
        direction = env.goals[task] / 3.0
        _, traj = run_steps(env, s, jnp.tile(direction, (40, 1)))
        term = np.asarray(traj.terminated)
        assert term.any()
        first = int(np.argmax(term)) + 1  # steps taken
        assert 28 <= first <= 31, first
        np.testing.assert_allclose(traj.reward[first - 1], 10.0)


# ----------------------------------------------------------------------------- Navigation


def test_navigation_goals():
    env = Navigation()
    np.testing.assert_allclose(env.goals, [[1.0, 0.0], [0.6, 1.0], [0.6, -1.0]])
    for k in range(3):
        s = env.reset(KEY, jnp.int32(k))
        np.testing.assert_allclose(s.obs, [0.0, 0.0])
        np.testing.assert_allclose(s.metrics.distance, np.linalg.norm(np.asarray(env.goals[k])), rtol=1e-6)


@pytest.mark.parametrize("variant,width", [("paper", 0.2), ("reference", 0.1)])
def test_navigation_corridor(variant, width):
    env = Navigation(variant=variant)
    up = jnp.array([0.0, 10.0])  # clipped / scaled to +0.1 in both variants
    s = env.reset(KEY, jnp.int32(1))
    _, traj = run_steps(env, s, jnp.tile(up, (10, 1)))
    y = np.asarray(traj.obs[:, 1])
    assert np.all(np.abs(y) <= width + 1e-6)
    np.testing.assert_allclose(y[-1], width, atol=1e-6)
    assert np.asarray(traj.metrics.in_corridor).all()
    # and downwards
    _, traj = run_steps(env, s, jnp.tile(-up, (10, 1)))
    np.testing.assert_allclose(traj.obs[-1, 1], -width, atol=1e-6)


def test_navigation_free_outside_corridor():
    env = Navigation()
    s = env.reset(KEY, jnp.int32(1)).replace(sim=jnp.array([0.5, 0.0]))
    _, traj = run_steps(env, s, jnp.tile(jnp.array([0.0, 0.1]), (5, 1)))
    np.testing.assert_allclose(traj.obs[:, 1], 0.1 * np.arange(1, 6), atol=1e-5)
    assert not np.asarray(traj.metrics.in_corridor).any()
    # stepping from inside the corridor to x >= 0.5 leaves y unclipped on that step
    s = env.reset(KEY, jnp.int32(1)).replace(sim=jnp.array([0.45, 0.2]))
    s = env.step(s, jnp.array([0.1, 0.1]))
    np.testing.assert_allclose(s.obs, [0.55, 0.3], atol=1e-6)


def test_navigation_reward_is_negative_distance():
    env = Navigation()
    s = env.step(env.reset(KEY, jnp.int32(2)), jnp.array([0.1, -0.1]))
    np.testing.assert_allclose(s.obs, [0.1, -0.1], atol=1e-6)
    np.testing.assert_allclose(s.reward, -math.hypot(0.5, 0.9), rtol=1e-6)


def test_navigation_terminates_near_goal():
    env = Navigation()
    s = env.reset(KEY, jnp.int32(0)).replace(sim=jnp.array([0.905, 0.0]))
    s = env.step(s, jnp.array([0.09, 0.0]))
    assert bool(s.terminated) and bool(s.success)
    s = env.reset(KEY, jnp.int32(0)).replace(sim=jnp.array([0.8, 0.0]))
    s = env.step(s, jnp.array([0.1, 0.0]))
    assert not bool(s.terminated)


@pytest.mark.parametrize(
    "variant,action,moved",
    [
        ("reference", 1.0, 0.1),
        ("reference", 0.5, 0.05),
        ("reference", 5.0, 0.1),
        ("paper", 0.05, 0.05),
        ("paper", 1.0, 0.1),
    ],
)
def test_navigation_action_scale(variant, action, moved):
    env = Navigation(variant=variant)
    s = env.step(env.reset(KEY, jnp.int32(0)), jnp.array([action, -action]))
    np.testing.assert_allclose(s.obs, [moved, -moved], atol=1e-6)


@pytest.mark.parametrize("variant", ["paper", "reference"])
def test_navigation_standing_still_return(variant):
    benv = compose(Navigation(variant=variant), episodes_per_task=1)
    state = benv.reset(KEY)
    _, traj = run_steps(benv, state, jnp.zeros((100, benv.n_envs, 2)))
    returns = np.asarray(traj.reward).sum(axis=0)  # [3]
    np.testing.assert_allclose(returns, [-100.0, -100 * math.sqrt(1.36), -100 * math.sqrt(1.36)], rtol=1e-5)
    assert returns.mean() == pytest.approx(-111.08, abs=0.05)
    assert np.asarray(traj.truncated)[-1].all()


def test_navigation_variant_validation():
    with pytest.raises(ValueError):
        Navigation(variant="bogus")


# ----------------------------------------------------------------------------- wrappers


@pytest.mark.parametrize("env_cls,k", [(PointMass, 3), (Navigation, 2)])
def test_compose_task_major(env_cls, k):
    env = env_cls()
    benv = compose(env, episodes_per_task=k)
    n = env.tasks.n_tasks
    assert benv.n_envs == n * k
    np.testing.assert_array_equal(benv.task_ids, np.repeat(np.arange(n), k))
    state = benv.reset(KEY)
    np.testing.assert_array_equal(state.task_id, np.repeat(np.arange(n), k))
    assert state.obs.shape == (n * k, env.obs_size)


def test_compose_rejects_zero_episodes():
    with pytest.raises(ValueError):
        compose(PointMass(), episodes_per_task=0)


def test_batched_matches_single_envs():
    env = PointMass(variant="reference")
    benv = compose(env, episodes_per_task=2)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (15, benv.n_envs, 2), minval=-0.2, maxval=0.2)
    _, btraj = run_steps(benv, benv.reset(KEY), actions)
    single = EpisodeLimit(env, env.max_episode_steps)
    run_single = jax.jit(lambda task, acts: run_steps(single, single.reset(KEY, task), acts)[1])
    for i, task in enumerate(np.asarray(benv.task_ids)):
        straj = run_single(jnp.int32(task), actions[:, i])
        np.testing.assert_allclose(btraj.obs[:, i], straj.obs, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(btraj.reward[:, i], straj.reward, rtol=1e-6, atol=1e-6)
    # the four tasks see different rewards for identical actions
    same_actions = jnp.tile(jnp.array([0.1, 0.05]), (3, benv.n_envs, 1))
    _, traj = run_steps(benv, benv.reset(KEY), same_actions)
    per_task = np.asarray(traj.reward[-1]).reshape(4, 2)
    np.testing.assert_allclose(per_task[:, 0], per_task[:, 1])
    assert len(np.unique(np.round(per_task[:, 0], 5))) == 4
    dist = np.asarray(traj.obs[-1, :, 2]).reshape(4, 2)[:, 0]
    assert len(np.unique(np.round(dist, 5))) == 4


def test_autoreset_after_termination():
    env = AutoReset(EpisodeLimit(PointMass(variant="reference"), 100))
    s0 = env.reset(KEY, jnp.int32(0))
    start_obs = np.asarray(s0.obs)
    s = s0.replace(sim=s0.sim.replace(current=jnp.array([0.0, 2.85])), steps=jnp.int32(7))
    s = env.step(s, jnp.array([0.0, 0.1]))
    # the done step's flags, reward and metrics are kept ...
    assert bool(s.terminated) and not bool(s.truncated) and bool(s.success)
    np.testing.assert_allclose(s.reward, 10.0 - 0.05, atol=1e-5)
    np.testing.assert_allclose(s.metrics.distance, 0.05, atol=1e-5)
    # ... its obs / sim / steps are the fresh episode's
    np.testing.assert_allclose(s.obs, start_obs)
    np.testing.assert_allclose(s.sim.current, [0.0, 0.0])
    assert int(s.steps) == 0
    # the next step is an ordinary first step of a new episode
    s = env.step(s, jnp.array([0.0, 0.1]))
    assert not bool(s.terminated) and not bool(s.truncated)
    np.testing.assert_allclose(s.obs, [0.0, 0.1, 2.9], atol=1e-5)
    assert int(s.steps) == 1


def test_autoreset_after_truncation():
    env = AutoReset(EpisodeLimit(Navigation(), 3))
    s = env.reset(KEY, jnp.int32(0))
    _, traj = run_steps(env, s, jnp.tile(jnp.array([0.1, 0.0]), (7, 1)))
    np.testing.assert_array_equal(np.asarray(traj.truncated), [0, 0, 1, 0, 0, 1, 0])
    np.testing.assert_array_equal(np.asarray(traj.steps), [1, 2, 0, 1, 2, 0, 1])
    np.testing.assert_allclose(traj.obs[:, 0], [0.1, 0.2, 0.0, 0.1, 0.2, 0.0, 0.1], atol=1e-6)
    # reward of the truncating step is that of the position before reset (x = 0.3)
    np.testing.assert_allclose(traj.reward[2], -0.7, atol=1e-6)


def test_wrappers_forward_properties():
    env = compose(Navigation(), 2).env
    assert env.obs_size == 2 and env.action_size == 2
    assert env.max_episode_steps == 100
    assert isinstance(env.unwrapped, Navigation)
    assert env.tasks.n_tasks == 3


def test_batched_step_is_jittable():
    benv = compose(PointMass(), 1)
    s = jax.jit(benv.reset)(KEY)
    s = jax.jit(benv.step)(s, jnp.ones((4, 2)))
    np.testing.assert_allclose(s.obs[:, :2], 0.1)


# ----------------------------------------------------------------------------- registry


def test_registry_make():
    assert set(registry.ENV_NAMES) >= {"pointmass", "navigation"}
    env = registry.make("navigation", variant="reference")
    assert isinstance(env, Navigation) and env.variant == "reference"
    assert isinstance(registry.make("pointmass"), PointMass)


def test_registry_unknown_env_lists_names():
    with pytest.raises(ValueError) as err:
        registry.make("nope")
    msg = str(err.value)
    assert "nope" in msg and "pointmass" in msg and "navigation" in msg


def test_registry_unknown_override():
    with pytest.raises(ValueError) as err:
        registry.make("pointmass", not_a_field=1)
    assert "not_a_field" in str(err.value)


def test_registry_bad_variant():
    with pytest.raises(ValueError):
        registry.make("pointmass", variant="bogus")
    with pytest.raises(ValueError):
        registry.make("navigation", variant="bogus")
