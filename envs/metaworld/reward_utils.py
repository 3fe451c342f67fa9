"""Meta-World's reward utilities as branch-free `jax.numpy`.

A port of `metaworld/utils/reward_utils.py` (metaworld 3.0.0, itself from
dm_control) and of `SawyerXYZEnv._gripper_caging_reward`
(`metaworld/sawyer_xyz_env.py`), plus the push-back family's override of the
latter. Every function is elementwise / pure, so it works under `jit`, `vmap`
and `grad` (gradients are not guaranteed finite at the kinks: the
reference functions are piecewise).

Conventions:
  * Values that select code paths (sigmoid type strings, density flags) are
    Python values, static under `jit`.
  * Numeric arguments (`x`, bounds, margin, positions) may be traced. The
    reference raises `ValueError` on invalid numbers (margin < 0, lower >
    upper, hamacher inputs outside [0, 1], ...); here those checks run only when
    the number is a concrete Python / NumPy scalar. Traced invalid inputs are
    not checked (a negative traced margin gives the value for `|margin|` with
    the symmetric sigmoids).
  * Constants are Python floats (weakly typed), so float32 inputs give float32
    outputs; nothing is upcast.
  * No implicit rank promotion is used (the repo runs with
    `jax_numpy_rank_promotion="raise"`): array arguments of one call must have
    the same rank, or be scalars. Batch with `vmap`.
"""

from __future__ import annotations

from typing import Any, Literal, get_args

import jax.numpy as jnp
import numpy as np

Array = Any  # a jax.Array or anything jnp.asarray accepts

# The value returned by tolerance() at `margin` distance from `bounds` interval.
_DEFAULT_VALUE_AT_MARGIN = 0.1

SIGMOID_TYPE = Literal[
    "gaussian",
    "hyperbolic",
    "long_tail",
    "reciprocal",
    "cosine",
    "linear",
    "quadratic",
    "tanh_squared",
]
SIGMOID_TYPES: tuple[str, ...] = get_args(SIGMOID_TYPE)


def _static_float(v: Any) -> float | None:
    """`float(v)` if `v` is a concrete Python / NumPy scalar, else None.

    JAX arrays (traced or not) return None: they are never inspected on the
    host, so the caller takes the branch-free path.
    """
    if isinstance(v, (int, float, np.number)):
        return float(v)
    if isinstance(v, np.ndarray) and v.ndim == 0:
        return float(v)
    return None


def _as_float(x: Array) -> jnp.ndarray:
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def _sigmoids(x: Array, value_at_1: float | Array, sigmoid: str) -> jnp.ndarray:
    """Maps `x` to [0, 1]: 1 at x == 0, `value_at_1` at |x| == 1.

    Port of metaworld's `_sigmoids`.

    Args:
      x: array of any shape.
      value_at_1: the output at |x| == 1. A Python float (validated like
        metaworld: in (0, 1), or [0, 1) for 'cosine', 'linear', 'quadratic'),
        or a scalar array (traced; not validated).
      sigmoid: one of `SIGMOID_TYPES` (static).

    Returns:
      Array of `x`'s shape.
    """
    if sigmoid not in SIGMOID_TYPES:
        raise ValueError(f"Unknown sigmoid type {sigmoid!r}.")
    v = _static_float(value_at_1)
    if v is not None:
        if sigmoid in ("cosine", "linear", "quadratic"):
            if not 0 <= v < 1:
                raise ValueError(f"`value_at_1` must be nonnegative and smaller than 1, got {v}.")
        elif not 0 < v < 1:
            raise ValueError(f"`value_at_1` must be strictly between 0 and 1, got {v}.")
        # Scale in float64 on the host, then a weakly typed Python float.
        xp, val = np, v
    else:
        xp, val = jnp, jnp.asarray(value_at_1)

    def s(expr):
        return float(expr) if xp is np else expr

    x = _as_float(x)
    if sigmoid == "gaussian":
        scale = s(xp.sqrt(-2 * xp.log(val)))
        return jnp.exp(-0.5 * (x * scale) ** 2)
    if sigmoid == "hyperbolic":
        scale = s(xp.arccosh(1 / val))
        return 1 / jnp.cosh(x * scale)
    if sigmoid == "long_tail":
        scale = s(xp.sqrt(1 / val - 1))
        return 1 / ((x * scale) ** 2 + 1)
    if sigmoid == "reciprocal":
        scale = s(1 / val - 1)
        return 1 / (jnp.abs(x) * scale + 1)
    if sigmoid == "cosine":
        scale = s(xp.arccos(2 * val - 1) / np.pi)
        scaled_x = x * scale
        return jnp.where(jnp.abs(scaled_x) < 1, (1 + jnp.cos(np.pi * scaled_x)) / 2, 0.0)
    if sigmoid == "linear":
        scale = s(1 - val)
        scaled_x = x * scale
        return jnp.where(jnp.abs(scaled_x) < 1, 1 - scaled_x, 0.0)
    if sigmoid == "quadratic":
        scale = s(xp.sqrt(1 - val))
        scaled_x = x * scale
        return jnp.where(jnp.abs(scaled_x) < 1, 1 - scaled_x**2, 0.0)
    # tanh_squared
    scale = s(xp.arctanh(xp.sqrt(1 - val)))
    return 1 - jnp.tanh(x * scale) ** 2


def tolerance(
    x: Array,
    bounds: tuple[float | Array, float | Array] = (0.0, 0.0),
    margin: float | Array = 0.0,
    sigmoid: SIGMOID_TYPE = "gaussian",
    value_at_margin: float | Array = _DEFAULT_VALUE_AT_MARGIN,
) -> jnp.ndarray:
    """1 when `x` is inside `bounds`, decaying sigmoidally to 0 outside.

    Port of metaworld's `reward_utils.tolerance`.

    Args:
      x: array of any shape (a Python scalar gives a 0-d array).
      bounds: inclusive `(lower, upper)`; scalars (Python or 0-d arrays, may be
        infinite or equal) or arrays of `x`'s shape.
      margin: >= 0; scalar or array of `x`'s shape. 0 gives a hard indicator of
        `bounds`. A Python number selects the branch at trace time; an array
        (e.g. a data-dependent margin) selects it per element with
        `jnp.where`, exactly matching the reference's `margin == 0` branch.
      sigmoid: one of `SIGMOID_TYPES` (static).
      value_at_margin: output at distance `margin` from the nearest bound
        (ignored for margin == 0). Validated as in metaworld when it is a
        Python float and `margin` is not a static 0.

    Returns:
      Array of `x`'s (broadcast) shape, values in [0, 1].
    """
    lower, upper = bounds
    lo, up, m = _static_float(lower), _static_float(upper), _static_float(margin)
    if lo is not None and up is not None and lo > up:
        raise ValueError("Lower bound must be <= upper bound.")
    if m is not None and m < 0:
        raise ValueError(f"`margin` must be non-negative. Current value: {margin}")

    # Static numbers become Python floats (weakly typed: no float64 upcast).
    lower = lower if lo is None else lo
    upper = upper if up is None else up
    x = _as_float(x)
    in_bounds = jnp.logical_and(lower <= x, x <= upper)
    if m == 0.0:
        return jnp.where(in_bounds, 1.0, 0.0).astype(x.dtype)
    dist = jnp.where(x < lower, lower - x, x - upper)
    if m is not None:  # static, > 0
        d = dist / m
        return jnp.where(in_bounds, 1.0, _sigmoids(d, value_at_margin, sigmoid))
    margin = jnp.asarray(margin)
    zero = margin == 0
    d = dist / jnp.where(zero, 1.0, margin)
    value = jnp.where(zero, 0.0, _sigmoids(d, value_at_margin, sigmoid))
    return jnp.where(in_bounds, 1.0, value)


def radius_tolerance(distance: Array, start_distance: Array, radius: float, sigmoid: SIGMOID_TYPE) -> jnp.ndarray:
    """`tolerance` as drawer-close, faucet-open and the windows use it for their in-place and reach terms: 1 within
    `radius` of 0, falling off over what the start distance exceeded the radius by (margin |start - radius|)."""
    return tolerance(distance, bounds=(0.0, radius), margin=jnp.abs(start_distance - radius), sigmoid=sigmoid)


def inverse_tolerance(
    x: Array,
    bounds: tuple[float | Array, float | Array] = (0.0, 0.0),
    margin: float | Array = 0.0,
    sigmoid: SIGMOID_TYPE = "reciprocal",
) -> jnp.ndarray:
    """0 when `x` is inside `bounds`, rising towards 1 outside.

    Port of metaworld's `inverse_tolerance`: `1 - tolerance(x, bounds, margin,
    sigmoid, value_at_margin=0)`. As in metaworld, value_at_margin 0 is only
    valid for 'cosine', 'linear' and 'quadratic'; other sigmoids raise
    ValueError unless `margin` is a static 0 (metaworld raises whenever margin
    != 0; with a traced margin the check cannot wait for the value, so it
    raises at trace time).

    Args / Returns: as `tolerance`; output has `x`'s shape.
    """
    bound = tolerance(x, bounds=bounds, margin=margin, sigmoid=sigmoid, value_at_margin=0)
    return 1 - bound


def rect_prism_tolerance(curr: Array, zero: Array, one: Array) -> jnp.ndarray:
    """Reward inside an axis-aligned box; 1.0 outside it.

    Port of metaworld's `rect_prism_tolerance`. Inside the box spanned by the
    corners `zero` and `one` (inclusive, any corner ordering), returns
    `prod_i (curr_i - zero_i) / (one_i - zero_i)`; outside, 1.0 (metaworld's
    behaviour). A degenerate axis (`zero_i == one_i == curr_i`) gives NaN, as
    in metaworld.

    Args:
      curr, zero, one: shape (..., 3), all the same rank (leading batch axes
        allowed).

    Returns:
      Array of shape `curr.shape[:-1]`.
    """
    curr, zero, one = _as_float(curr), _as_float(zero), _as_float(one)
    lo = jnp.minimum(zero, one)
    hi = jnp.maximum(zero, one)
    in_prism = jnp.all(jnp.logical_and(lo <= curr, curr <= hi), axis=-1)
    scale = (curr - zero) / (one - zero)
    value = scale[..., 0] * scale[..., 1] * scale[..., 2]
    return jnp.where(in_prism, value, 1.0)


def hamacher_product(a: Array, b: Array) -> jnp.ndarray:
    """Hamacher t-norm `a*b / (a + b - a*b)`, 0 where the denominator is <= 0.

    Port of metaworld's `hamacher_product`, elementwise. Inputs must lie in
    [0, 1]; checked (ValueError) only for concrete Python / NumPy scalars.

    Args:
      a, b: arrays of the same shape (or scalars).

    Returns:
      Array of the broadcast shape, values in [0, 1].
    """
    for v in (_static_float(a), _static_float(b)):
        if v is not None and not 0.0 <= v <= 1.0:
            raise ValueError(f"a ({a}) and b ({b}) must range between 0 and 1")
    a, b = _as_float(a), _as_float(b)
    prod = a * b
    denominator = a + b - prod
    positive = denominator > 0
    return jnp.where(positive, prod / jnp.where(positive, denominator, 1.0), 0.0)


def gripper_caging_reward(
    action: Array,
    obj_pos: Array,
    obj_radius: float | Array,
    pad_success_thresh: float | Array,
    object_reach_radius: float | Array,
    xz_thresh: float | Array,
    desired_gripper_effort: float | Array = 1.0,
    high_density: bool = False,
    medium_density: bool = False,
    *,
    tcp_center: Array,
    left_pad: Array,
    right_pad: Array,
    init_tcp: Array,
    obj_init_pos: Array,
) -> jnp.ndarray:
    """Reward for caging / grasping an object: `SawyerXYZEnv._gripper_caging_reward`.

    The method body of `metaworld/sawyer_xyz_env.py` (3.0.0) as a pure
    function; the env state it reads becomes keyword-only arguments. One
    state, unbatched (use `vmap` for batches).

    Args:
      action: (4,) action; only `action[-1]` (gripper effort) is used.
      obj_pos: (3,) current object position (tasks pass `obs[4:7]`).
      obj_radius: lower bound of the pad-to-object Y distance.
      pad_success_thresh: upper bound of the pad-to-object Y distance.
      object_reach_radius: reach radius (only used with `medium_density`).
      xz_thresh: successful TCP-to-object distance in the XZ plane.
      desired_gripper_effort: effort at which `gripper_closed` saturates to 1.
      high_density, medium_density: static flags (not both; ValueError).
      tcp_center: (3,) `env.tcp_center`: the mean of
        `env.data.site("rightEndEffector").xpos` and
        `env.data.site("leftEndEffector").xpos` at the current state.
      left_pad: (3,) `env.get_body_com("leftpad")` =
        `env.data.body("leftpad").xpos`, current state.
      right_pad: (3,) `env.get_body_com("rightpad")`, current state.
      init_tcp: (3,) `env.init_tcp`: `tcp_center` recorded at the end of
        `SawyerXYZEnv._reset_hand` (i.e. after each reset).
      obj_init_pos: (3,) `env.obj_init_pos`: set by the task's `reset_model`.

    The base method does not read `env.init_left_pad` / `env.init_right_pad`
    (only the push-back family's override does: see
    `push_back_gripper_caging_reward`).

    Returns:
      Scalar array in [0, 1].
    """
    if high_density and medium_density:
        raise ValueError("Can only be either high_density or medium_density")
    action = _as_float(action)
    obj_pos, tcp = _as_float(obj_pos), _as_float(tcp_center)
    left_pad, right_pad = _as_float(left_pad), _as_float(right_pad)
    init_tcp, obj_init_pos = _as_float(init_tcp), _as_float(obj_init_pos)

    # Y caging: each pad's |y - obj_y| in [obj_radius, pad_success_thresh].
    pad_y_lr = jnp.stack((left_pad[1], right_pad[1]))
    pad_to_obj_lr = jnp.abs(pad_y_lr - obj_pos[1])
    pad_to_objinit_lr = jnp.abs(pad_y_lr - obj_init_pos[1])
    caging_lr_margin = jnp.abs(pad_to_objinit_lr - pad_success_thresh)
    caging_lr = tolerance(
        pad_to_obj_lr,
        bounds=(obj_radius, pad_success_thresh),
        margin=caging_lr_margin,
        sigmoid="long_tail",
    )
    caging_y = hamacher_product(caging_lr[0], caging_lr[1])

    # XZ caging.
    xz = np.array([0, 2])
    caging_xz_margin = jnp.linalg.norm(obj_init_pos[xz] - init_tcp[xz]) - xz_thresh
    caging_xz = tolerance(
        jnp.linalg.norm(tcp[xz] - obj_pos[xz]),
        bounds=(0.0, xz_thresh),
        margin=caging_xz_margin,
        sigmoid="long_tail",
    )

    gripper_closed = jnp.minimum(jnp.maximum(0.0, action[-1]), desired_gripper_effort) / desired_gripper_effort

    caging = hamacher_product(caging_y, caging_xz)
    gripping = jnp.where(caging > 0.97, gripper_closed, 0.0)
    caging_and_gripping = hamacher_product(caging, gripping)

    if high_density:
        caging_and_gripping = (caging_and_gripping + caging) / 2
    if medium_density:
        tcp_to_obj = jnp.linalg.norm(obj_pos - tcp)
        tcp_to_obj_init = jnp.linalg.norm(obj_init_pos - init_tcp)
        reach_margin = jnp.abs(tcp_to_obj_init - object_reach_radius)
        reach = tolerance(
            tcp_to_obj,
            bounds=(0.0, object_reach_radius),
            margin=reach_margin,
            sigmoid="long_tail",
        )
        caging_and_gripping = (caging_and_gripping + reach) / 2
    return caging_and_gripping


def push_back_gripper_caging_reward(
    action: Array,
    obj_pos: Array,
    obj_radius: float | Array,
    *,
    tcp_center: Array,
    left_pad: Array,
    right_pad: Array,
    init_left_pad: Array,
    init_right_pad: Array,
    init_tcp: Array,
    obj_init_pos: Array,
    pad_success_margin: float = 0.05,
    grip_success_extra: float = 0.003,
    x_z_success_margin: float = 0.01,
) -> jnp.ndarray:
    """The push-back family's `_gripper_caging_reward` override, as a pure function.

    `SawyerPushBackEnvV3._gripper_caging_reward` (obj_radius =
    `OBJ_RADIUS` = 0.007 there). The same body, with other constants, is the
    override in sweep-v3 (`grip_success_extra=0.01, x_z_success_margin=0.005`),
    sweep-into-v3 (`grip_success_extra=0.005`) and soccer-v3
    (`grip_success_extra=0.01, x_z_success_margin=0.005`). Its extra
    positional arguments in metaworld (pad_success_thresh, ...) are unused
    there and dropped here; `action` is unused too (kept for parity).

    Args:
      action: (4,) action (unused).
      obj_pos: (3,) current object position (`obs[4:7]`).
      obj_radius: lower bound of the pad-to-object Y distance.
      tcp_center, left_pad, right_pad, init_tcp, obj_init_pos: as in
        `gripper_caging_reward`.
      init_left_pad, init_right_pad: (3,) `env.init_left_pad` /
        `env.init_right_pad`. NOTE: metaworld assigns them once in
        `SawyerXYZEnv.__init__` as `self.get_body_com(...)`, which is a *view*
        of `data.xpos`; so in a live metaworld env they always equal the
        *current* `left_pad` / `right_pad`. Pass the same arrays to reproduce
        metaworld exactly.
      pad_success_margin, grip_success_extra, x_z_success_margin: the
        override's constants (static Python floats).

    Returns:
      Scalar array in [0, 1].
    """
    del action
    obj_pos, tcp = _as_float(obj_pos), _as_float(tcp_center)
    left_pad, right_pad = _as_float(left_pad), _as_float(right_pad)
    init_left_pad, init_right_pad = _as_float(init_left_pad), _as_float(init_right_pad)
    init_tcp, obj_init_pos = _as_float(init_tcp), _as_float(obj_init_pos)
    grip_success_margin = obj_radius + grip_success_extra

    delta_object_y_left_pad = left_pad[1] - obj_pos[1]
    delta_object_y_right_pad = obj_pos[1] - right_pad[1]
    right_caging_margin = jnp.abs(jnp.abs(obj_pos[1] - init_right_pad[1]) - pad_success_margin)
    left_caging_margin = jnp.abs(jnp.abs(obj_pos[1] - init_left_pad[1]) - pad_success_margin)

    def tol(x, hi, margin):
        return tolerance(x, bounds=(obj_radius, hi), margin=margin, sigmoid="long_tail")

    right_caging = tol(delta_object_y_right_pad, pad_success_margin, right_caging_margin)
    left_caging = tol(delta_object_y_left_pad, pad_success_margin, left_caging_margin)
    right_gripping = tol(delta_object_y_right_pad, grip_success_margin, right_caging_margin)
    left_gripping = tol(delta_object_y_left_pad, grip_success_margin, left_caging_margin)

    y_caging = hamacher_product(right_caging, left_caging)
    y_gripping = hamacher_product(right_gripping, left_gripping)

    xz = np.array([0, 2])
    tcp_obj_norm_x_z = jnp.linalg.norm(tcp[xz] - obj_pos[xz])
    tcp_obj_x_z_margin = jnp.linalg.norm(obj_init_pos[xz] - init_tcp[xz]) - x_z_success_margin
    x_z_caging = tolerance(
        tcp_obj_norm_x_z,
        bounds=(0.0, x_z_success_margin),
        margin=tcp_obj_x_z_margin,
        sigmoid="long_tail",
    )

    caging = hamacher_product(y_caging, x_z_caging)
    gripping = jnp.where(caging > 0.95, y_gripping, 0.0)
    return (caging + gripping) / 2
