"""envs.metaworld.reward_utils against metaworld 3.0.0's NumPy reference.

Every function is checked twice: in float64 (`jax.enable_x64`) to ~1e-12
against the reference, and in float32 to 1e-5 absolute (the float32 inputs'
exact float64 values go to the reference). Gripper caging is checked on
synthetic states (the metaworld method called on a stand-in `self`) and on
real push-v3 / push-back-v3 rollouts.
"""

from __future__ import annotations

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytestmark = pytest.mark.mjx  # needs Meta-World / MuJoCo MJX scenes, compile-heavy on CPU: `make test-fast` skips it

mw_ru = pytest.importorskip("metaworld.utils.reward_utils")

from envs.metaworld import reward_utils as ru  # noqa: E402

SIGMOIDS = ru.SIGMOID_TYPES
ZERO_OK = ("cosine", "linear", "quadratic")  # allow value_at_margin == 0
INF = math.inf
# float32-exact bounds and margins, so both sides compare identical numbers.
BOUNDS = [(0.0, 0.0), (-0.5, 0.25), (0.0, 0.046875), (-INF, 1.5), (-2.0, INF), (-INF, INF)]
MARGINS = [0.0, 0.125, 1.0, 3.5]


def _x64(fn, *args, **kw):
    with jax.enable_x64(True):
        out = fn(*args, **kw)
        assert jnp.asarray(out).dtype == jnp.float64
        return np.asarray(out)


def _x32(fn, *args, **kw):
    out = fn(*args, **kw)
    assert jnp.asarray(out).dtype == jnp.float32
    return np.asarray(out, np.float64)


def _inputs(lo, hi, margin, rng):
    """float32-exact test points: inside, on the bounds, at the margins, near, far."""
    pts = [0.0, 1e3, -1e3, 1e6, -1e6, 1e30, -1e30]
    m = margin if margin > 0 else 0.25
    for b, sgn in ((lo, -1.0), (hi, 1.0)):
        if math.isfinite(b):
            pts += [b, b + sgn * margin, b - sgn * margin, b + sgn * m * 0.5]
            pts += list(b + sgn * m * rng.uniform(0.0, 4.0, 24))
            pts += list(b + sgn * rng.uniform(1e-7, 1e-3, 4))
    if math.isfinite(lo) and math.isfinite(hi):
        pts += list(rng.uniform(lo, hi, 8))
    n = 128  # one shape for every case: eager op caches are reused
    pts += list(rng.normal(0.0, 3.0, n - len(pts)))
    return np.asarray(pts, np.float32).astype(np.float64)


def _vams(sigmoid):
    return [0.1, 0.5, 0.01, 0.9] + ([0.0] if sigmoid in ZERO_OK else [])


@pytest.mark.parametrize("sigmoid", SIGMOIDS)
def test_tolerance_matches_numpy(sigmoid):
    rng = np.random.default_rng(SIGMOIDS.index(sigmoid))
    for (lo, hi), margin, vam in itertools.product(BOUNDS, MARGINS, _vams(sigmoid)):
        x = _inputs(lo, hi, margin, rng)
        kw = dict(bounds=(lo, hi), margin=margin, sigmoid=sigmoid, value_at_margin=vam)
        with np.errstate(all="ignore"):
            ref = mw_ru.tolerance(x, **kw)
        np.testing.assert_allclose(_x64(ru.tolerance, x, **kw), ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(_x32(ru.tolerance, x.astype(np.float32), **kw), ref, rtol=0, atol=1e-5)
        # Python scalars: metaworld returns a float, the port a 0-d array.
        for xs in (float(x[1]), float(x[-1])):
            with np.errstate(all="ignore"):
                ref_s = mw_ru.tolerance(xs, **kw)
            assert isinstance(ref_s, float)
            out = _x64(ru.tolerance, xs, **kw)
            assert out.shape == ()
            np.testing.assert_allclose(out, ref_s, rtol=1e-12, atol=1e-12)
        # At the margin the value is value_at_margin (margin > 0).
        if margin > 0 and math.isfinite(hi):
            np.testing.assert_allclose(_x64(ru.tolerance, hi + margin, **kw), vam, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("sigmoid", SIGMOIDS)
def test_tolerance_traced_args_jit_vmap(sigmoid):
    """Bounds, margin (with per-element zeros) and value_at_margin traced."""
    rng = np.random.default_rng(100 + SIGMOIDS.index(sigmoid))
    n = 256
    x = rng.normal(0.0, 1.0, n).astype(np.float32)
    lo = rng.uniform(-1.0, 0.0, n).astype(np.float32)
    hi = (lo + rng.uniform(0.0, 1.0, n) * (rng.uniform(size=n) > 0.2)).astype(np.float32)
    margin = (rng.uniform(0.0, 2.0, n) * (rng.uniform(size=n) > 0.25)).astype(np.float32)
    x[:8] = lo[:8]  # on the bounds
    x[8:16] = hi[8:16]
    x[16:24] = hi[16:24] + margin[16:24]  # at the margin
    vam = 0.3

    def ref_fn(i, v=vam):
        return mw_ru.tolerance(
            float(x[i]),
            bounds=(float(lo[i]), float(hi[i])),
            margin=float(margin[i]),
            sigmoid=sigmoid,
            value_at_margin=v,
        )

    ref = np.array([ref_fn(i) for i in range(n)])

    def f(x, lo, hi, m, v):
        return ru.tolerance(x, bounds=(lo, hi), margin=m, sigmoid=sigmoid, value_at_margin=v)

    for dtype, atol in ((np.float64, 1e-12), (np.float32, 1e-5)):
        ctx = jax.enable_x64(dtype == np.float64)
        with ctx:
            args = [jnp.asarray(a, dtype) for a in (x, lo, hi, margin)]
            out_jit = np.asarray(jax.jit(f)(*args, jnp.asarray(vam, dtype)))
            out_vmap = np.asarray(jax.jit(jax.vmap(f, (0, 0, 0, 0, None)))(*args, vam))
            out_static_v = np.asarray(jax.jit(lambda *a: f(*a, vam))(*args))
        for out in (out_jit, out_vmap, out_static_v):
            assert out.dtype == dtype
            np.testing.assert_allclose(out, ref, rtol=0, atol=atol)


def test_tolerance_errors_match_numpy():
    bad = [
        dict(bounds=(1.0, 0.0)),
        dict(margin=-1.0),
        dict(margin=1.0, sigmoid="nope"),
        dict(margin=1.0, sigmoid="gaussian", value_at_margin=0.0),
        dict(margin=1.0, sigmoid="long_tail", value_at_margin=1.0),
        dict(margin=1.0, sigmoid="linear", value_at_margin=1.0),
        dict(margin=1.0, sigmoid="cosine", value_at_margin=-0.1),
    ]
    for kw in bad:
        with pytest.raises(ValueError):
            mw_ru.tolerance(np.zeros(3), **kw)
        with pytest.raises(ValueError):
            ru.tolerance(jnp.zeros(3), **kw)
    # Margin 0 ignores value_at_margin in both.
    kw = dict(bounds=(0.0, 1.0), margin=0.0, sigmoid="gaussian", value_at_margin=0.0)
    x = np.array([-1.0, 0.0, 0.5, 1.0, 2.0])
    np.testing.assert_array_equal(ru.tolerance(x, **kw), mw_ru.tolerance(x, **kw))


def test_inverse_tolerance_matches_numpy():
    rng = np.random.default_rng(7)
    for lo, hi in BOUNDS:
        x = _inputs(lo, hi, 0.5, rng)
        kw = dict(bounds=(lo, hi), margin=0.0)  # default reciprocal sigmoid
        ref = mw_ru.inverse_tolerance(x, **kw)
        np.testing.assert_allclose(_x64(ru.inverse_tolerance, x, **kw), ref, atol=1e-12)
        np.testing.assert_allclose(_x32(ru.inverse_tolerance, x.astype(np.float32), **kw), ref, atol=1e-5)
        for sigmoid, margin in itertools.product(ZERO_OK, (0.125, 1.0)):
            kw = dict(bounds=(lo, hi), margin=margin, sigmoid=sigmoid)
            with np.errstate(all="ignore"):
                ref = mw_ru.inverse_tolerance(x, **kw)
            np.testing.assert_allclose(_x64(ru.inverse_tolerance, x, **kw), ref, atol=1e-12)
            np.testing.assert_allclose(_x32(ru.inverse_tolerance, x.astype(np.float32), **kw), ref, atol=1e-5)
        assert mw_ru.inverse_tolerance(0.3, bounds=(lo, hi)) == float(ru.inverse_tolerance(0.3, bounds=(lo, hi)))
    # Reciprocal with a non-zero margin is invalid (value_at_margin 0) in both.
    with pytest.raises(ValueError):
        mw_ru.inverse_tolerance(np.zeros(2), bounds=(0.0, 1.0), margin=1.0)
    with pytest.raises(ValueError):
        ru.inverse_tolerance(jnp.zeros(2), bounds=(0.0, 1.0), margin=1.0)


def test_hamacher_product_matches_numpy():
    rng = np.random.default_rng(3)
    special = np.array([0.0, 1.0, 0.5, 1e-30, 1e-7, 1.0 - 1e-7], np.float32)
    a = np.concatenate([rng.uniform(0, 1, 400), np.repeat(special, special.size)]).astype(np.float32)
    b = np.concatenate([rng.uniform(0, 1, 400), np.tile(special, special.size)]).astype(np.float32)
    a64, b64 = a.astype(np.float64), b.astype(np.float64)
    ref = np.array([mw_ru.hamacher_product(float(p), float(q)) for p, q in zip(a64, b64)])
    np.testing.assert_allclose(_x64(jax.jit(ru.hamacher_product), a64, b64), ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(_x32(jax.jit(ru.hamacher_product), a, b), ref, rtol=1e-6, atol=1e-7)
    assert float(ru.hamacher_product(0.0, 0.0)) == mw_ru.hamacher_product(0.0, 0.0) == 0
    assert float(ru.hamacher_product(0.3, 0.6)) == pytest.approx(mw_ru.hamacher_product(0.3, 0.6), rel=1e-6)
    for p, q in ((-0.1, 0.5), (0.5, 1.1)):
        with pytest.raises(ValueError):
            mw_ru.hamacher_product(p, q)
        with pytest.raises(ValueError):
            ru.hamacher_product(p, q)


def test_rect_prism_tolerance_matches_numpy():
    rng = np.random.default_rng(5)
    n = 600
    zero = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    one = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    t = rng.uniform(-0.3, 1.3, (n, 3))  # mostly inside, some outside
    t[:60] = rng.choice([0.0, 1.0], (60, 3))  # on corners / faces
    curr = (zero + t * (one - zero)).astype(np.float32)
    curr[60:80] = zero[60:80]
    curr[80:100] = one[80:100]
    z64, o64, c64 = (a.astype(np.float64) for a in (zero, one, curr))
    ref = np.array([mw_ru.rect_prism_tolerance(c, z, o) for c, z, o in zip(c64, z64, o64)])
    assert 100 < np.sum(ref != 1.0) < n  # both branches exercised
    np.testing.assert_allclose(_x64(jax.jit(ru.rect_prism_tolerance), c64, z64, o64), ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(_x32(jax.jit(ru.rect_prism_tolerance), curr, zero, one), ref, rtol=0, atol=1e-5)
    # vmap of the unbatched call gives the same.
    out_v = np.asarray(jax.vmap(ru.rect_prism_tolerance)(curr, zero, one), np.float64)
    np.testing.assert_allclose(out_v, ref, atol=1e-5)
    # The peg-insertion call pattern: one point, fixed boxes.
    c = np.array([0.1, 0.6, 0.05])
    z, o = np.array([0.0, 0.5, 0.0]), np.array([0.2, 0.8, 0.1])
    assert float(_x64(ru.rect_prism_tolerance, c, z, o)) == pytest.approx(
        mw_ru.rect_prism_tolerance(c, z, o), rel=1e-12
    )
    # Degenerate axis: NaN in both.
    c = np.array([0.1, 0.5, 0.05])
    z, o = np.array([0.0, 0.5, 0.0]), np.array([0.2, 0.5, 0.1])
    with np.errstate(all="ignore"):
        assert np.isnan(mw_ru.rect_prism_tolerance(c, z, o))
    assert np.isnan(_x64(ru.rect_prism_tolerance, c, z, o))


# ----------------------------------------------------------------------------- gripper caging

# (obj_radius, pad_success_thresh, object_reach_radius, xz_thresh, effort, high, medium):
# push / push-wall, pick-place-wall, bin-picking, and medium / plain variants.
CAGING_ARGS = [
    (0.015, 0.05, 0.01, 0.005, 1.0, True, False),
    (0.015, 0.05, 0.01, 0.005, 1.0, False, False),
    (0.015, 0.05, 0.01, 0.01, 0.7, True, False),
    (0.02, 0.05, 0.01, 0.005, 1.0, False, True),
    (0.01, 0.06, 0.02, 0.01, 0.5, False, True),
]
# (obj_radius, grip_success_extra, x_z_success_margin): push-back, sweep-into, sweep / soccer.
PUSH_BACK_ARGS = [(0.007, 0.003, 0.01), (0.02, 0.005, 0.01), (0.02, 0.01, 0.005)]
FIELDS = ("action", "obj_pos", "tcp_center", "left_pad", "right_pad", "init_tcp", "obj_init_pos")


class _StandIn:
    """The attributes `_gripper_caging_reward` reads from `self`, from one state row."""

    def __init__(self, s):
        self.tcp_center = s["tcp_center"]
        self.init_tcp = s["init_tcp"]
        self.obj_init_pos = s["obj_init_pos"]
        self.init_left_pad = s["left_pad"]  # metaworld's live view: the current pads
        self.init_right_pad = s["right_pad"]
        self._pads = {"leftpad": s["left_pad"], "rightpad": s["right_pad"]}

    def get_body_com(self, name):
        return self._pads[name]


def _row(states, i, dtype=np.float64):
    return {k: np.asarray(v[i], dtype) for k, v in states.items()}


def _jax_caging(states, dtype, args):
    r, p, reach, xz, eff, high, med = args

    def f(s):
        return ru.gripper_caging_reward(
            s["action"],
            s["obj_pos"],
            r,
            p,
            reach,
            xz,
            eff,
            high,
            med,
            tcp_center=s["tcp_center"],
            left_pad=s["left_pad"],
            right_pad=s["right_pad"],
            init_tcp=s["init_tcp"],
            obj_init_pos=s["obj_init_pos"],
        )

    with jax.enable_x64(dtype == np.float64):
        out = jax.jit(jax.vmap(f))({k: jnp.asarray(v, dtype) for k, v in states.items()})
        assert out.dtype == dtype
        return np.asarray(out, np.float64)


def _jax_push_back(states, dtype, args):
    r, extra, xz = args

    def f(s):
        return ru.push_back_gripper_caging_reward(
            s["action"],
            s["obj_pos"],
            r,
            tcp_center=s["tcp_center"],
            left_pad=s["left_pad"],
            right_pad=s["right_pad"],
            init_left_pad=s["left_pad"],
            init_right_pad=s["right_pad"],
            init_tcp=s["init_tcp"],
            obj_init_pos=s["obj_init_pos"],
            grip_success_extra=extra,
            x_z_success_margin=xz,
        )

    with jax.enable_x64(dtype == np.float64):
        out = jax.jit(jax.vmap(f))({k: jnp.asarray(v, dtype) for k, v in states.items()})
        assert out.dtype == dtype
        return np.asarray(out, np.float64)


def _push_back_ref(self_, s, args):
    from metaworld.envs.sawyer_push_back_v3 import SawyerPushBackEnvV3

    r, extra, xz = args
    ref = SawyerPushBackEnvV3._gripper_caging_reward(self_, s["action"], s["obj_pos"], r)
    if (extra, xz) == (0.003, 0.01):
        return ref
    mod = {(0.005, 0.01): "sawyer_sweep_into_goal_v3", (0.01, 0.005): "sawyer_soccer_v3"}[(extra, xz)]
    import importlib

    m = importlib.import_module(f"metaworld.envs.{mod}")
    cls = {"sawyer_sweep_into_goal_v3": "SawyerSweepIntoGoalEnvV3", "sawyer_soccer_v3": "SawyerSoccerEnvV3"}[mod]
    return getattr(m, cls)._gripper_caging_reward(self_, s["action"], s["obj_pos"], r)


def _synthetic_states(n, seed):
    """States around a grasp (so caging > 0.97 / 0.95 happens), float32-exact."""
    rng = np.random.default_rng(seed)
    obj = np.stack([rng.uniform(-0.1, 0.1, n), rng.uniform(0.6, 0.8, n), rng.uniform(0.0, 0.2, n)], 1)
    obj_init = obj + rng.normal(0, 0.03, (n, 3)) * (rng.uniform(size=(n, 1)) > 0.3)
    obj_init[:, 2] = np.minimum(obj_init[:, 2], 0.25)
    tcp = obj + rng.normal(0, 1, (n, 3)) * np.where(rng.uniform(size=(n, 1)) > 0.5, 0.002, 0.05)
    half = np.where(rng.uniform(size=n) > 0.5, rng.uniform(0.01, 0.06, n), rng.uniform(0.0, 0.15, n))
    left = tcp + np.stack([np.zeros(n), half, np.zeros(n)], 1) + rng.normal(0, 0.003, (n, 3))
    right = tcp - np.stack([np.zeros(n), half, np.zeros(n)], 1) + rng.normal(0, 0.003, (n, 3))
    init_tcp = np.stack([rng.uniform(-0.1, 0.1, n), rng.uniform(0.4, 0.6, n), rng.uniform(0.3, 0.45, n)], 1)
    action = rng.uniform(-1.5, 1.5, (n, 4))
    s = dict(
        action=action,
        obj_pos=obj,
        tcp_center=tcp,
        left_pad=left,
        right_pad=right,
        init_tcp=init_tcp,
        obj_init_pos=obj_init,
    )
    return {k: v.astype(np.float32).astype(np.float64) for k, v in s.items()}


@pytest.mark.parametrize("args", CAGING_ARGS)
def test_gripper_caging_synthetic(args):
    from metaworld.sawyer_xyz_env import SawyerXYZEnv

    r, p, reach, xz, eff, high, med = args
    states = _synthetic_states(400, seed=int(1000 * r + 100 * eff))
    ref = np.array(
        [
            SawyerXYZEnv._gripper_caging_reward(
                _StandIn(s := _row(states, i)), s["action"], s["obj_pos"], r, p, reach, xz, eff, high, med
            )
            for i in range(len(states["action"]))
        ]
    )
    assert np.sum(ref > 0.5) > 20 and np.sum(ref < 0.3) > 10  # grasping branch exercised
    np.testing.assert_allclose(_jax_caging(states, np.float64, args), ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(_jax_caging(states, np.float32, args), ref, rtol=0, atol=1e-5)


@pytest.mark.parametrize("args", PUSH_BACK_ARGS)
def test_push_back_caging_synthetic(args):
    states = _synthetic_states(400, seed=int(1000 * args[0]))
    ref = np.array([_push_back_ref(_StandIn(s := _row(states, i)), s, args) for i in range(len(states["action"]))])
    assert np.sum(ref > 0.5) > 10
    np.testing.assert_allclose(_jax_push_back(states, np.float64, args), ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(_jax_push_back(states, np.float32, args), ref, rtol=0, atol=1e-5)


def test_gripper_caging_flags_and_scalar_call():
    s = _row(_synthetic_states(1, 0), 0)
    kw = dict(
        tcp_center=s["tcp_center"],
        left_pad=s["left_pad"],
        right_pad=s["right_pad"],
        init_tcp=s["init_tcp"],
        obj_init_pos=s["obj_init_pos"],
    )
    with pytest.raises(ValueError):
        ru.gripper_caging_reward(
            s["action"], s["obj_pos"], 0.015, 0.05, 0.01, 0.005, high_density=True, medium_density=True, **kw
        )
    out = jax.jit(ru.gripper_caging_reward, static_argnums=(7, 8))(
        s["action"], s["obj_pos"], 0.015, 0.05, 0.01, 0.005, 1.0, True, False, **kw
    )
    assert out.shape == () and out.dtype == jnp.float32


# ----------------------------------------------------------------------------- real envs


def _patch_metaworld():
    try:
        from envs.metaworld import compat
    except ImportError:
        compat = None
    if compat is not None and hasattr(compat, "apply"):
        compat.apply()
        return
    import mujoco
    from metaworld import sawyer_xyz_env

    weld = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 5.0])

    def reset_mocap_welds(self):
        if self.model.nmocap > 0 and self.model.eq_data is not None:
            for i in range(self.model.eq_data.shape[0]):
                if self.model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
                    self.model.eq_data[i, : weld.size] = weld

    sawyer_xyz_env.SawyerMocapBase.reset_mocap_welds = reset_mocap_welds


def _rollout(env_name, env_cls, policy_cls, n_episodes, n_steps, caging_ref, noise=0.3):
    """Steps a real env (scripted policy + noise, and random); returns states and references."""
    import metaworld

    _patch_metaworld()
    mt1 = metaworld.MT1(env_name, seed=0)
    env, policy = env_cls(), policy_cls()
    rng = np.random.default_rng(0)
    rows, refs = {k: [] for k in FIELDS}, []
    for ep in range(n_episodes):
        env.set_task(mt1.train_tasks[ep])
        obs, _ = env.reset(seed=ep)
        for _ in range(n_steps):
            if ep < n_episodes - 1:
                a = policy.get_action(obs) + rng.normal(0.0, noise, 4)
            else:
                a = rng.uniform(-1, 1, 4)
            a = np.clip(a, -1.0, 1.0)  # float64 (a float32 action makes metaworld round to float32)
            obs, _, _, _, info = env.step(a)
            obj = obs[4:7]
            refs.append(caging_ref(env, a, obj, info))
            state = dict(
                action=a,
                obj_pos=obj,
                tcp_center=env.tcp_center,
                left_pad=env.get_body_com("leftpad"),
                right_pad=env.get_body_com("rightpad"),
                init_tcp=env.init_tcp,
                obj_init_pos=env.obj_init_pos,
            )
            for k in FIELDS:
                rows[k].append(np.array(state[k], np.float64))
    env.close()
    return {k: np.stack(v) for k, v in rows.items()}, np.array(refs)


@pytest.fixture(scope="module")
def push_rollout():
    import warnings

    from metaworld.envs.sawyer_push_v3 import SawyerPushEnvV3
    from metaworld.policies.sawyer_push_v3_policy import SawyerPushV3Policy

    def ref(env, a, obj, info):
        out = [
            env._gripper_caging_reward(
                a,
                obj,
                obj_radius=r,
                pad_success_thresh=p,
                object_reach_radius=rr,
                xz_thresh=xz,
                desired_gripper_effort=e,
                high_density=h,
                medium_density=m,
            )
            for r, p, rr, xz, e, h, m in CAGING_ARGS
        ]
        # CAGING_ARGS[0] is exactly push-v3's compute_reward call.
        assert out[0] == info["grasp_reward"]
        return out

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _rollout("push-v3", SawyerPushEnvV3, SawyerPushV3Policy, 3, 70, ref)


def test_gripper_caging_push_env(push_rollout):
    states, refs = push_rollout
    assert np.sum(refs[:, 0] > 0.5) > 20  # the policy grasps: both branches seen
    assert states["init_tcp"].std(0).max() > 0  # several tasks / resets
    for j, args in enumerate(CAGING_ARGS):
        np.testing.assert_allclose(_jax_caging(states, np.float64, args), refs[:, j], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(_jax_caging(states, np.float32, args), refs[:, j], rtol=0, atol=1e-5)


def test_push_back_caging_env():
    import warnings

    from metaworld.envs.sawyer_push_back_v3 import SawyerPushBackEnvV3
    from metaworld.policies.sawyer_push_back_v3_policy import SawyerPushBackV3Policy

    def ref(env, a, obj, info):
        out = env._gripper_caging_reward(a, obj, env.OBJ_RADIUS)
        assert out == info["grasp_reward"]
        # metaworld's init pads are views of data.xpos: they are the current pads.
        np.testing.assert_array_equal(env.init_left_pad, env.get_body_com("leftpad"))
        return out

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        states, refs = _rollout("push-back-v3", SawyerPushBackEnvV3, SawyerPushBackV3Policy, 3, 100, ref, noise=0.1)
    assert np.sum(refs > 0.3) > 20
    args = PUSH_BACK_ARGS[0]
    np.testing.assert_allclose(_jax_push_back(states, np.float64, args), refs, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(_jax_push_back(states, np.float32, args), refs, rtol=0, atol=1e-5)
