"""MJX's trace-time swaps (envs.metaworld.mjx_swap), and the loops of a scene's rollout. The `cholesky` env option:
the unrolled factor and solves give LAPACK's numbers, and on the CPU the step holds no LAPACK call by default
(jaxlib 0.10's batched LAPACK kernels can deadlock there)."""

import functools

import jax
import numpy as np
import pytest
from mujoco import mjx

from envs import registry
from envs.metaworld import cholesky
from envs.xla_flags import command_buffers_capture_loops

pytestmark = pytest.mark.mjx  # needs Meta-World / MuJoCo MJX scenes, compile-heavy on CPU: `make test-fast` skips it

STEPS = 20


@functools.lru_cache(maxsize=None)
def _push_rollout_jaxpr():
    """The jaxpr of push's training rollout (the program ate_jax.programs compiles per physics batch, the env step
    inside it) with the default Cholesky, traced once in this module."""
    from ate_jax.config import preset
    from ate_jax.train import make_trainer

    env = registry.make("push")
    trainer = make_trainer(preset("push/ate-ppo").replace(batch_size=env.max_episode_steps, opt_epochs=1), env)
    state = jax.eval_shape(trainer.init, jax.random.PRNGKey(0))
    (part,) = trainer.env.parts
    return jax.make_jaxpr(lambda s: trainer.collect(s, part=part))(state).jaxpr


def _primitives(jaxpr) -> frozenset[str]:
    return frozenset(eqn.primitive.name for _, eqn in _equations(jaxpr))


CONTROL_FLOW = ("while", "cond", "scan")


def _equations(jaxpr, path=()):
    """Every equation of a jaxpr, nested ones included, with the while / cond / scan enclosing it."""
    for eqn in jaxpr.eqns:
        yield path, eqn
        inner = path + (eqn.primitive.name,) if eqn.primitive.name in CONTROL_FLOW else path
        for sub in _subjaxprs(eqn.params):
            yield from _equations(sub, inner)


def _subjaxprs(params):
    for value in params.values():
        for v in value if isinstance(value, (tuple, list)) else (value,):
            if hasattr(v, "jaxpr") and hasattr(v, "consts"):  # ClosedJaxpr
                yield v.jaxpr
            elif hasattr(v, "eqns"):
                yield v


def _loops(jaxpr) -> list[tuple[tuple[str, ...], str, int | None]]:
    """Every while / cond / scan of a jaxpr, outermost first: (enclosing loops, primitive, scan length)."""
    return [
        (path, eqn.primitive.name, eqn.params.get("length"))
        for path, eqn in _equations(jaxpr)
        if eqn.primitive.name in CONTROL_FLOW
    ]


def test_push_rollout_program_loops_only_where_expected():
    """On a GPU each iteration of a data-dependent while and each cond reads a flag back to the host (jax issue
    2491): the training rollout of a scene (the program ate_jax.programs compiles per physics batch) holds the
    episode's scan, the frame skip's, MJX's Newton loop as its one while and the line search's scan, and no cond."""
    from envs.metaworld.sawyer import FRAME_SKIP

    env = registry.make("push")
    options = env.model.opt  # the scene plan's Newton and line-search iterations
    assert _loops(_push_rollout_jaxpr()) == [
        ((), "scan", env.max_episode_steps),
        (("scan",), "scan", FRAME_SKIP),
        (("scan", "scan"), "while", None),  # MJX's Newton loop
        (("scan", "scan", "while"), "scan", options.ls_iterations),  # MJX's line search
    ]


def test_swap_is_undone():
    from mujoco.mjx._src import solver

    original = solver.jax
    with cholesky.factor_and_solves("unrolled"):
        assert solver.jax is not original and solver.jax.numpy is original.numpy
        assert solver.jax.scipy.linalg.cho_factor is cholesky.cho_factor
    assert solver.jax is original


def _spd(rng, batch: int, n: int) -> np.ndarray:
    a = rng.normal(size=(batch, n, n)).astype(np.float32)
    return a @ a.transpose(0, 2, 1) + n * np.eye(n, dtype=np.float32)


@pytest.mark.parametrize("n", [1, 3, 16])
@pytest.mark.parametrize("lower", [False, True])
def test_unrolled_cholesky_solves_as_lapack_does(n, lower):
    rng = np.random.default_rng(n)
    a, b, rhs = _spd(rng, 4, n), rng.normal(size=(4, n)).astype(np.float32), rng.normal(size=(n, 3)).astype(np.float32)
    want = np.linalg.solve(a.astype(np.float64), b[..., None].astype(np.float64))[..., 0]
    under_vmap = jax.vmap(lambda x, y: cholesky.cho_solve(cholesky.cho_factor(x, lower=lower), y))(a, b)
    np.testing.assert_allclose(np.asarray(under_vmap), want, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(
        np.asarray(cholesky.cho_solve(cholesky.cho_factor(a, lower=lower), b)), want, rtol=1e-4, atol=1e-5
    )
    matrix = cholesky.cho_solve(cholesky.cho_factor(a[0], lower=lower), rhs)
    np.testing.assert_allclose(np.asarray(matrix), np.linalg.solve(a[0], rhs), rtol=1e-4, atol=1e-5)
    factor, is_lower = cholesky.cho_factor(a, lower=lower)
    lapack, _ = jax.scipy.linalg.cho_factor(a, lower=lower)
    triangle = np.tril if lower else np.triu
    assert is_lower == lower and not np.any(
        np.asarray(factor) - triangle(np.asarray(factor))
    )  # the other triangle is zero
    np.testing.assert_allclose(np.asarray(factor), triangle(np.asarray(lapack)), rtol=1e-4, atol=1e-5)


def test_unrolled_cho_solve_reads_only_its_triangle():
    """MJX's put_data factors M with scipy, which leaves the other triangle as it was: it must not matter."""
    a = _spd(np.random.default_rng(0), 1, 5)[0]
    upper = np.triu(np.asarray(cholesky.cho_factor(a)[0]))
    with_garbage = upper + np.tril(np.full_like(upper, 7.0), -1)
    b = np.arange(5, dtype=np.float32)
    np.testing.assert_allclose(
        np.asarray(cholesky.cho_solve((with_garbage, False), b)), np.linalg.solve(a, b), rtol=1e-4, atol=1e-5
    )


def _push_step_primitives(cholesky_kind: str) -> frozenset[str]:
    """The primitives of one push env step (unbatched: a third of the rollout's tracing) with this Cholesky."""
    env = registry.make("push", cholesky=cholesky_kind)
    state = jax.eval_shape(env.reset, jax.random.PRNGKey(0), 0)
    return _primitives(jax.make_jaxpr(env.step)(state, jax.ShapeDtypeStruct((env.action_size,), np.float32)).jaxpr)


def test_cpu_rollout_holds_no_lapack_call_by_default():
    assert jax.default_backend() == "cpu" and cholesky.resolved("auto") == "unrolled"
    default = _primitives(_push_rollout_jaxpr())
    assert not {"cholesky", "triangular_solve"} & default
    # the step reaches MJX's dense Cholesky: with LAPACK's it calls it
    assert {"cholesky", "triangular_solve"} <= _push_step_primitives("lapack")


def _small_model_replay(cholesky_kind: str) -> tuple[frozenset[str], np.ndarray]:
    """The primitives of one batched mjx.step of tests/test_profile.py's small model (contacts, a constraint solve, a
    joint chain) traced under `factor_and_solves(cholesky_kind)`, and the qpos of STEPS steps of 3 such datas."""
    from tests.test_profile import small_model_and_datas

    model, data = small_model_and_datas(3)
    step = jax.vmap(lambda d: mjx.step(model, d))
    with cholesky.factor_and_solves(cholesky_kind), jax.numpy_rank_promotion("allow"):  # MJX broadcasts implicitly
        traced = jax.jit(step).trace(data)
    compiled = traced.lower().compile()
    qpos = []
    for _ in range(STEPS):
        data = compiled(data)
        qpos.append(np.asarray(data.qpos))
    return _primitives(traced.jaxpr.jaxpr), np.stack(qpos)


def test_unrolled_cholesky_replays_lapack():
    """MJX's Newton solver with the unrolled factor and solves steps as with LAPACK's (the factor itself under vmap:
    test_unrolled_cholesky_solves_as_lapack_does; the scenes' step takes the swap: the test above). A small model
    keeps the replay's compiles to seconds; the scenes replay against native metaworld in tests/test_metaworld_*.py."""
    lapack_primitives, want = _small_model_replay("lapack")
    unrolled_primitives, got = _small_model_replay("unrolled")
    assert {"cholesky", "triangular_solve"} <= lapack_primitives  # the model takes the Cholesky path swapped here
    assert not {"cholesky", "triangular_solve"} & unrolled_primitives
    assert np.abs(np.diff(want, axis=0)).max() > 1e-4  # the bodies move
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5)


def test_auto_takes_the_unrolled_cholesky_on_a_gpu_only_where_command_buffers_capture_loops(monkeypatch):
    """cuSOLVER's factor keeps MJX's solver loop out of a command buffer; unrolled, the step is captured."""
    cb = "--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUSTOM_CALL,WHILE,CONDITIONAL"
    assert command_buffers_capture_loops(f"--xla_gpu_autotune_level=4 {cb}")
    assert command_buffers_capture_loops("--xla_gpu_enable_command_buffer=+while")
    assert not command_buffers_capture_loops("--xla_gpu_enable_command_buffer=FUSION,CUBLAS")
    assert not command_buffers_capture_loops(f"{cb} --xla_gpu_enable_command_buffer=")  # the last one wins
    assert not command_buffers_capture_loops("--xla_gpu_enable_command_buffer_scheduling_mode=WHILE")
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    monkeypatch.setenv("XLA_FLAGS", cb)
    assert cholesky.resolved("auto") == "unrolled" and cholesky.resolved("lapack") == "lapack"
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_autotune_level=4")
    assert cholesky.resolved("auto") == "lapack" and cholesky.resolved("unrolled") == "unrolled"
    monkeypatch.delenv("XLA_FLAGS")
    assert cholesky.resolved("auto") == "lapack"


def test_bad_cholesky_kind_is_refused():
    with pytest.raises(ValueError, match="cholesky='qr'"):
        registry.make("push", cholesky="qr")


@pytest.mark.slow
def test_cpu_steps_of_500_push_wall_envs_return():
    """The case that hung with LAPACK's Cholesky (jaxlib 0.10, the 2-core CPU: 200 envs ran, 500 never returned)."""
    import subprocess
    import sys

    program = (
        "from envs import xla_flags; xla_flags.set_mjx_cpu_flags()\n"
        "import jax; from envs import registry; from envs.wrappers import compose\n"
        "batch = compose(registry.make('push-wall'), 10)\n"
        "def run(key):\n"
        "    step = lambda s, k: (batch.step(s, jax.random.uniform(k, (batch.n_envs, 4), minval=-1, maxval=1)), None)\n"
        "    return jax.lax.scan(step, batch.reset(key), jax.random.split(key, 2))[0].reward\n"
        "print(batch.n_envs, float(jax.jit(run)(jax.random.PRNGKey(0)).mean()))\n"
    )
    done = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1].split()[0] == "500"  # (MJX prints its warp notices first)
