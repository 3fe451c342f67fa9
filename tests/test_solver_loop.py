"""The `solver_loop` env option (envs.metaworld.solver_loop): MJX's solver loop as a fixed-length scan
gives the while loop's numbers, and the while loop is really gone from the traced step."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import registry
from envs.metaworld.solver_loop import fixed_iterations
from envs.wrappers import compose

STEPS = 20


def _replay(env):
    """obs and rewards of STEPS random-action steps on two push envs (the block is in reach of contact)."""
    batch = compose(env, 2)

    def run(key):
        def body(state, k):
            state = batch.step(state, jax.random.uniform(k, (batch.n_envs, env.action_size), minval=-1.0, maxval=1.0))
            return state, (state.obs, state.reward)

        return jax.lax.scan(body, batch.reset(key), jax.random.split(key, STEPS))[1]

    return jax.jit(run)(jax.random.PRNGKey(3))


def _primitives(env) -> set[str]:
    batch = compose(env, 1)
    state = jax.eval_shape(batch.reset, jax.random.PRNGKey(0))
    jaxpr = jax.make_jaxpr(batch.step)(state, jnp.zeros((batch.n_envs, env.action_size)))

    def names(j):
        for eqn in j.eqns:
            yield eqn.primitive.name
            for sub in _subjaxprs(eqn.params):
                yield from names(sub)

    return set(names(jaxpr.jaxpr))


def _subjaxprs(params):
    for value in params.values():
        for v in value if isinstance(value, (tuple, list)) else (value,):
            if hasattr(v, "jaxpr") and hasattr(v, "consts"):  # ClosedJaxpr
                yield v.jaxpr
            elif hasattr(v, "eqns"):
                yield v


def test_scan_solver_loop_replays_the_while_loop():
    want, got = _replay(registry.make("push", solver_loop="while")), _replay(registry.make("push", solver_loop="scan"))
    for w, g in zip(want, got):
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-5, atol=1e-5)
    assert float(jnp.abs(want[0] - want[0][:1]).max()) > 1e-2  # the arm moved


def test_scan_solver_loop_leaves_no_while_loop_in_the_step():
    assert "while" in _primitives(registry.make("push", solver_loop="while"))  # MJX's Newton loop
    assert "while" not in _primitives(registry.make("push", solver_loop="scan"))


def test_swap_is_undone_and_bad_kinds_are_refused():
    from mujoco.mjx._src import solver

    original = solver.jax
    with fixed_iterations("scan", 5):
        assert solver.jax is not original and solver.jax.numpy is original.numpy
    assert solver.jax is original
    with pytest.raises(ValueError, match="solver_loop='loop': expected one of while, scan"):
        registry.make("push", solver_loop="loop")
