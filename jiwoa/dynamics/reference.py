"""Reference trajectories for the quadrotor: a planned path parameterised in time.

:mod:`jiwoa.uav.path` and :mod:`jiwoa.uav.planning` give a path as dense samples of a cubic
B-spline, ``[M, 3]`` in **scene** coordinates ``(x, y, z)`` with z up (2-D scenes: ``[M, 2]``
or z = 0). The simulator flies in **NED** (north, east, down). :func:`from_samples` turns the
samples into references sampled at the control rate, in NED:

* **Frames.** :func:`scene_to_ned` maps ``(x, y, z_up) -> (n, e, d) = (y, x, -z)``: the usual
  ENU -> NED change, scene x read as east and y as north. Its matrix
  ``[[0, 1, 0], [1, 0, 0], [0, 0, -1]]`` has determinant +1 (a proper rotation, 180 degrees
  about the horizontal bisector of x and y), so right-handed stays right-handed, lengths and
  curvatures are unchanged, and the map is its own inverse (:func:`ned_to_scene`).
* **Arc length.** The samples are read as a polyline; ``s_k`` is the cumulative length at
  sample k (:func:`arc_length`), ``L = s_{M-1}``.
* **Speed profile.** A trapezoid from rest to rest along the path: ``s''= accel`` up to the
  peak speed ``v_p = min(speed, sqrt(accel L))``, cruise at ``v_p`` (only when ``v_p =
  speed``), then ``s'' = -accel`` down to rest at ``s = L``. When the path is shorter than
  ``speed^2 / accel`` the cruise is empty (triangular profile). Its duration is
  :func:`minimum_time`: ``2 v_p / accel + max(L - v_p^2 / accel, 0) / speed``; it is the
  ``arrival`` of the reference. Only the *along-path* acceleration is limited; the lateral one
  is ``s'^2 kappa`` (choose ``speed`` for the tightest turn).
* **Position** at time t: the polyline point at arc length ``s(t)`` (piecewise-linear
  interpolation written with ``searchsorted``), so the reference is exactly on the planned
  polyline, from the start (t = 0) to the goal.
* **Velocity** ``s'(t) T(s)`` with a *continuous* unit tangent field ``T``: at every sample the
  bisector of the unit directions of the neighbouring non-degenerate segments (a segment of
  zero length, i.e. a repeated sample, is skipped); at the two ends the bisector at the far
  end of the end segment reflected about that segment (so the end tangent is not the chord,
  which is half a turning angle off); linearly interpolated in s and normalised.
  On a dense sampling of a smooth spline this is the spline tangent up to O(h) and differs
  from the chord direction of the polyline by at most half the turning angle at a sample.
* **Acceleration** ``s''(t) T + s'(t)^2 dT/ds``, with ``dT/ds`` the exact derivative of that
  tangent field (``(I - T T^T) (T_{k+1} - T_k) / (|w| (s_{k+1} - s_k))`` on segment k, ``w``
  the un-normalised interpolated tangent): the curvature vector of the path, finite and
  piecewise smooth (it steps at samples by the change of curvature from one segment to the
  next, so it is usable as feed-forward). It is the exact time derivative of the velocity
  between samples and phase switches, and ``acceleration . T = s''`` exactly. A centred
  finite difference of the velocity on the time grid was not used: its result depends on dt
  versus the time spent per segment.
* **Yaw** ``atan2(v_e, v_n)`` (NED heading): the heading of the horizontal tangent is taken at
  every sample, unwrapped along the path (no 2 pi jumps) and interpolated linearly in s. It is
  a function of s, so at rest it is the path's heading at the start (before moving) and at the
  goal (after arrival): no NaN. Samples where the path is (nearly) vertical hold the heading
  of the previous sample (or the next, at the beginning; 0 for a wholly vertical path).
  Between samples this equals the velocity's heading up to O(turn per segment^3).
* **Horizon.** The reference has ``num_steps`` samples at ``t_i = i dt``, i = 0 .. num_steps-1.
  After ``arrival`` it holds the goal with zero velocity and acceleration (and the final yaw).
  When ``arrival > (num_steps - 1) dt`` the profile is truncated: the goal is not reached
  within the horizon, which the caller can read off ``arrival``.

Everything is jit-able, vmap-able over samples of the same M and over ``speed`` / ``accel``
(traced scalars), and differentiable w.r.t. the samples with finite gradients for every
finite input, repeated samples and zero-length paths included (norms, normalisations,
``sqrt`` and ``atan2`` are guarded by double ``where``).
"""

from __future__ import annotations

import functools
import operator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa.dynamics.rollout import Reference
from jiwoa.numerics import default_float_dtype, safe_norm, safe_normalize, safe_sqrt

__all__ = ["Reference", "scene_to_ned", "ned_to_scene", "from_samples", "minimum_time",
           "arc_length"]

# Unit-tangent horizontal norm below which a sample counts as vertical (pitch > ~89.99 deg).
VERTICAL_TOLERANCE = 1e-4


# --------------------------------------------------------------------------- frames


def _swap_flip(points: Any) -> Any:
    xp = jnp if isinstance(points, jax.Array) else np
    p = points if xp is jnp else np.asarray(points)
    if p.ndim < 1 or p.shape[-1] not in (2, 3):
        raise ValueError(f"points must have a last axis of size 2 or 3; got shape {p.shape}")
    if p.shape[-1] == 2:
        return xp.stack([p[..., 1], p[..., 0]], axis=-1)
    return xp.stack([p[..., 1], p[..., 0], -p[..., 2]], axis=-1)


def scene_to_ned(points: Any) -> Any:
    """Scene ``(x, y, z_up)`` -> NED ``(n, e, d) = (y, x, -z)`` along the last axis.

    ENU -> NED (scene x = east, y = north): a proper rotation (determinant +1), its own
    inverse. A last axis of size 2 maps ``(x, y) -> (n, e) = (y, x)``. NumPy in, NumPy out;
    JAX in, JAX out.
    """
    return _swap_flip(points)


def ned_to_scene(points: Any) -> Any:
    """NED ``(n, e, d)`` -> scene ``(x, y, z_up) = (e, n, -d)``; inverse of :func:`scene_to_ned`."""
    return _swap_flip(points)


# --------------------------------------------------------------------------- guarded maths
# (safe_norm, safe_normalize, safe_sqrt: jiwoa.numerics; here with ``tiny`` below)


def _wrap(x: jax.Array) -> jax.Array:
    """Angle to [-pi, pi) (gradient 1)."""
    return x - 2 * jnp.pi * jnp.floor((x + jnp.pi) / (2 * jnp.pi))


def _tiny(dtype: Any) -> float:
    return float(jnp.finfo(dtype).tiny) ** 0.5  # a squared norm below this is "zero"


# --------------------------------------------------------------------------- arc length, time


def arc_length(samples: Any, *, cumulative: bool = False) -> jax.Array:
    """Length of the polyline through ``samples`` ``[..., M, D]``.

    ``cumulative=False``: the total length ``[...]``; ``True``: the cumulative length ``s_k``
    at every sample, ``[..., M]``, starting at 0. Differentiable (gradient 0, not NaN, at
    repeated samples).
    """
    x = jnp.asarray(samples)
    if x.ndim < 2:
        raise ValueError(f"samples must be [..., M, D]; got shape {x.shape}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(default_float_dtype())
    seg = safe_norm(jnp.diff(x, axis=-2), tiny=_tiny(x.dtype))
    if not cumulative:
        return jnp.sum(seg, axis=-1)
    zero = jnp.zeros(seg.shape[:-1] + (1,), seg.dtype)
    return jnp.concatenate([zero, jnp.cumsum(seg, axis=-1)], axis=-1)


def _concrete(x: Any) -> np.ndarray | None:
    """NumPy value of ``x``, or None when it is traced."""
    if isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def _check_positive(name: str, value: Any, scalar: bool = False) -> None:
    v = _concrete(value)
    if v is None:
        return
    if v.dtype == bool or not np.issubdtype(v.dtype, np.number):
        raise ValueError(f"{name} must be a positive real number; got {value!r}")
    if scalar and v.shape != ():
        raise ValueError(f"{name} must be a scalar; got shape {v.shape}")
    if not (np.all(np.isfinite(v)) and np.all(v > 0)):
        raise ValueError(f"{name} must be finite and > 0; got {value!r}")


def minimum_time(length: Any, speed: Any, accel: Any) -> Any:
    """Duration of the rest-to-rest trapezoid (triangle when short) over ``length``.

    ``v_p = min(speed, sqrt(accel length))``; time ``2 v_p / accel + max(length - v_p^2 /
    accel, 0) / speed``. NumPy inputs give NumPy output; JAX inputs (traced included) give JAX
    output, differentiable (also at length 0). Broadcasts like its inputs (NumPy rules).
    """
    _check_positive("speed", speed)
    _check_positive("accel", accel)
    lv = _concrete(length)
    if lv is not None and not (np.all(np.isfinite(lv)) and np.all(lv >= 0)):
        raise ValueError(f"length must be finite and >= 0; got {length!r}")
    if any(isinstance(a, jax.Array) for a in (length, speed, accel)):
        return _minimum_time(jnp.asarray(length), jnp.asarray(speed), jnp.asarray(accel))[0]
    length, speed, accel = (np.asarray(a, dtype=np.float64) for a in (length, speed, accel))
    peak = np.minimum(speed, np.sqrt(accel * length))
    out = 2 * peak / accel + np.maximum(length - peak * peak / accel, 0.0) / speed
    return out[()] if out.ndim == 0 else out


def _minimum_time(length, speed, accel):
    """JAX trapezoid: (duration, peak speed, acceleration time, cruise time)."""
    peak = jnp.minimum(speed, safe_sqrt(accel * length))
    t_acc = peak / accel
    cruise = jnp.maximum(length - peak * t_acc, 0.0) / speed
    return 2 * t_acc + cruise, peak, t_acc, cruise


def _profile(t, length, speed, accel):
    """s(t), s'(t), s''(t) of the trapezoid on the time grid t; and its duration."""
    total, peak, t_acc, cruise = _minimum_time(length, speed, accel)
    t1, t2 = t_acc, t_acc + cruise
    tc = jnp.clip(t, 0.0, total)
    rem = total - tc
    s_acc = 0.5 * accel * tc * tc
    s_cru = 0.5 * peak * t_acc + peak * (tc - t1)
    s_dec = length - 0.5 * accel * rem * rem
    rising, falling = tc < t1, tc > t2
    s = jnp.where(rising, s_acc, jnp.where(falling, s_dec, s_cru))
    sd = jnp.where(rising, accel * tc, jnp.where(falling, accel * rem, peak))
    sdd = jnp.where(rising, accel, jnp.where(falling & (t < total), -accel, 0.0))
    return jnp.clip(s, 0.0, length), sd, sdd, total


# --------------------------------------------------------------------------- reference


def _last_index_at_or_before(valid: jax.Array) -> jax.Array:
    """For each k, the largest j <= k with valid[j], or -1."""
    idx = jnp.where(valid, jnp.arange(valid.shape[0]), -1)
    return jax.lax.cummax(idx, axis=0)


def _first_index_at_or_after(valid: jax.Array) -> jax.Array:
    """For each k, the smallest j >= k with valid[j], or n."""
    n = valid.shape[0]
    idx = jnp.where(valid, jnp.arange(n), n)
    return jax.lax.cummin(idx, axis=0, reverse=True)


def _vertex_tangents(direction: jax.Array, nonzero: jax.Array, tiny: float) -> jax.Array:
    """Unit tangent at each of the M samples from the M-1 unit segment directions.

    Bisector of the nearest non-degenerate segments before and after the sample (0 where
    they cancel: a cusp); at the ends (no segment on one side) see below; all 0 when every
    segment is degenerate (a point).
    """
    m1 = direction.shape[0]
    zero = jnp.zeros((1, direction.shape[1]), direction.dtype)
    prev = _last_index_at_or_before(nonzero)       # [M-1] segment j<=k nonzero
    nxt = _first_index_at_or_after(nonzero)        # [M-1] segment j>=k nonzero
    padded = jnp.concatenate([direction, zero], axis=0)   # index m1 -> 0 ("missing")
    before = padded[jnp.where(prev >= 0, prev, m1)]       # before segment k (incl.)
    after = padded[nxt]                                   # after segment k (incl.)
    # sample k sits between segment k-1 (before) and segment k (after)
    before_k = jnp.concatenate([zero, before], axis=0)    # [M]
    after_k = jnp.concatenate([after, zero], axis=0)      # [M]
    bisector = safe_normalize(before_k + after_k, tiny=tiny)
    # Ends (no segment before / after): the bisector at the far end of the end segment
    # reflected about that segment's direction, exact on a circle (the chord alone is half a
    # turning angle off, which would also halve the curvature on the end segments).
    first = jnp.minimum(nxt[0], m1 - 1)                   # first non-degenerate segment
    last = jnp.maximum(prev[-1], 0)                       # last non-degenerate segment

    def reflect(b, u):
        r = safe_normalize(2 * jnp.sum(u * b) * u - b, tiny=tiny)
        return jnp.where(jnp.sum(r * r) > 0, r, u)

    start = reflect(bisector[first + 1], direction[first])
    end = reflect(bisector[last], direction[last])
    no_before = jnp.all(before_k == 0, axis=1, keepdims=True)
    no_after = jnp.all(after_k == 0, axis=1, keepdims=True)
    tangent = jnp.where(no_before, start[None], jnp.where(no_after, end[None], bisector))
    return jnp.where(jnp.any(nonzero), tangent, 0.0)


def _vertex_yaw(tangent: jax.Array) -> jax.Array:
    """Unwrapped NED heading atan2(T_e, T_n) at each sample; vertical samples hold."""
    h = tangent[:, :2]
    hn = safe_norm(h)
    valid = hn > VERTICAL_TOLERANCE
    n = h.shape[0]
    safe_h = jnp.where(valid[:, None], h, jnp.ones_like(h))
    raw = jnp.where(valid, jnp.arctan2(safe_h[:, 1], safe_h[:, 0]), 0.0)
    last = _last_index_at_or_before(valid)
    first = _first_index_at_or_after(valid)[0]
    src = jnp.where(last >= 0, last, jnp.minimum(first, n - 1))
    held = jnp.where(jnp.any(valid), raw[src], 0.0)
    steps = _wrap(jnp.diff(held))
    return held[0] + jnp.concatenate([jnp.zeros((1,), held.dtype), jnp.cumsum(steps)])


@functools.partial(jax.jit, static_argnames=("num_steps",))
def _from_ned(points, speed, accel, dt, num_steps):
    dtype = points.dtype
    tiny = _tiny(dtype)
    seg = jnp.diff(points, axis=0)                              # [M-1, 3]
    seg_len = safe_norm(seg, tiny=tiny)                         # [M-1]
    nonzero = seg_len > 0
    direction = safe_normalize(seg, tiny=tiny)                  # [M-1, 3]
    s_k = jnp.concatenate([jnp.zeros((1,), dtype), jnp.cumsum(seg_len)])   # [M]
    length = s_k[-1]
    tangent = _vertex_tangents(direction, nonzero, tiny)        # [M, 3]
    yaw_k = _vertex_yaw(tangent)                                # [M]

    t = jnp.arange(num_steps, dtype=dtype) * dt
    s, sd, sdd, arrival = _profile(t, length, speed, accel)

    m = points.shape[0]
    k = jnp.clip(jnp.searchsorted(s_k, s, side="right") - 1, 0, m - 2)   # segment per step
    lk = seg_len[k]
    ok = lk > 0
    inv_len = jnp.where(ok, 1.0 / jnp.where(ok, lk, 1.0), 0.0)
    f = jnp.clip((s - s_k[k]) * inv_len, 0.0, 1.0)              # [T]
    fc = f[:, None]
    position = points[k] + fc * seg[k]

    t0, t1 = tangent[k], tangent[k + 1]
    w = (1 - fc) * t0 + fc * t1                                 # [T, 3]
    w_norm = safe_norm(w, tiny=tiny)[:, None]
    ok_w = w_norm > 0
    inv_w = jnp.where(ok_w, 1.0 / jnp.where(ok_w, w_norm, 1.0), 0.0)
    unit = w * inv_w
    dw = (t1 - t0) * inv_len[:, None]                           # dw/ds
    dunit = (dw - unit * jnp.sum(unit * dw, axis=1, keepdims=True)) * inv_w   # dT/ds

    velocity = sd[:, None] * unit
    acceleration = sdd[:, None] * unit + (sd * sd)[:, None] * dunit
    yaw = yaw_k[k] + f * (yaw_k[k + 1] - yaw_k[k])
    return Reference(position, velocity, acceleration, yaw, arrival)


def from_samples(samples: Any, *, speed: Any, accel: Any, dt: Any, num_steps: int,
                 altitude: Any = 0.0) -> Reference:
    """Reference (NED) for flying the polyline ``samples`` from rest to rest.

    Args:
      samples: ``[M, 3]`` scene points ``(x, y, z_up)``, or ``[M, 2]`` (then z = ``altitude``);
        M >= 2, finite. Under ``vmap`` the per-example shape.
      speed: maximum speed along the path (> 0; may be traced).
      accel: maximum along-path acceleration (> 0; may be traced).
      dt: control period (> 0).
      num_steps: number of reference samples (static int >= 2), at ``t_i = i dt``.
      altitude: z (scene, up) of a 2-D path.

    Returns:
      :class:`Reference` with ``[num_steps, 3]`` position, velocity, acceleration,
      ``[num_steps]`` yaw and the scalar ``arrival``. ``arrival > (num_steps - 1) * dt`` means
      the horizon ends before the goal (truncated profile).

    Values are checked before tracing (when concrete): ValueError naming the parameter.
    """
    if isinstance(num_steps, bool):
        raise ValueError(f"num_steps must be an integer >= 2; got {num_steps!r}")
    try:
        num_steps = operator.index(num_steps)
    except TypeError:
        raise ValueError(f"num_steps must be an integer >= 2; got {num_steps!r}") from None
    if num_steps < 2:
        raise ValueError(f"num_steps must be an integer >= 2; got {num_steps!r}")
    _check_positive("speed", speed, scalar=True)
    _check_positive("accel", accel, scalar=True)
    _check_positive("dt", dt, scalar=True)
    shape = np.shape(samples)
    if len(shape) != 2 or shape[1] not in (2, 3) or shape[0] < 2:
        raise ValueError(f"samples must be [M, 2] or [M, 3] with M >= 2; got shape {shape}")
    x = jnp.asarray(samples)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(default_float_dtype())
    value = _concrete(samples)
    if value is not None and not np.all(np.isfinite(value)):
        raise ValueError("samples must be finite")
    alt = _concrete(altitude)
    if alt is not None and (alt.shape != () or not np.isfinite(alt)):
        raise ValueError(f"altitude must be a finite scalar; got {altitude!r}")
    if shape[1] == 2:
        z = jnp.broadcast_to(jnp.asarray(altitude, x.dtype), (shape[0], 1))
        x = jnp.concatenate([x, z], axis=1)
    dtype = x.dtype
    return _from_ned(scene_to_ned(x), jnp.asarray(speed, dtype), jnp.asarray(accel, dtype),
                     jnp.asarray(dt, dtype), num_steps)
