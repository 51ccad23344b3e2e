"""Numerics shared by every layer: the float dtype policy and NaN-safe elementwise math.

A leaf module: it imports only JAX and NumPy, so any module of jiwoa may use it.

**Dtype policy.** A ``dtype`` argument of ``None`` means JAX's default float dtype
(:func:`default_float_dtype`: float32 unless x64 is enabled); anything else must be float32
or float64, and float64 needs JAX's 64-bit mode (:func:`resolve_dtype` says so in a
ValueError instead of letting JAX truncate silently). :func:`float_dtype` is the same rule for
the few functions that accept any floating dtype (float16 and bfloat16 too).

**Safe math.** "Safe" means: defined, finite *and with a finite gradient* for every finite
input, including the points where the plain formula's derivative is infinite or 0/0 (the zero
vector of a norm, 0 of a square root, (0, 0) of atan2). Each guard is the double ``where``:
the unsafe operation only ever sees a harmless substitute where the guard is active, so
neither its value nor its cotangent there can be NaN, and the result and its gradient (0
there) come from the outer ``where``. Away from the guarded points every function is exactly
the plain formula, operation for operation (so replacing a local copy by it changes no bit).

Two shapes of input are served: arrays with the coordinates on an axis (:func:`safe_norm`,
:func:`safe_normalize`), and vectors given as sequences of coordinate *rows*, one array per
coordinate (:func:`safe_norm_rows`, :func:`dot3`, :func:`cross3`): XLA's CPU code is many
times slower on arrays whose minor axis has 2 or 3 entries, so the path cost and the
quadrotor kernels work on rows.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["default_float_dtype", "resolve_dtype", "float_dtype", "safe_sqrt", "safe_norm",
           "safe_norm_rows", "safe_normalize", "safe_atan2", "dot3", "cross3", "device_array"]


_X64_MESSAGE = (
    "dtype='float64' needs JAX's 64-bit mode: set JAX_ENABLE_X64=1 in the environment "
    "before starting Python, or call jax.config.update('jax_enable_x64', True) before "
    "creating any array."
)
_FLOATING = "a floating dtype (float16, bfloat16, float32 or float64)"


def default_float_dtype() -> np.dtype:
    """The float dtype JAX uses now: float64 when x64 is enabled, else float32."""
    return np.dtype(jax.dtypes.canonicalize_dtype(np.float64))


def _checked_float(dtype: Any, accepts: Any, accepted: str) -> np.dtype:
    """The one rule behind both dtype functions: None -> :func:`default_float_dtype`; else a
    dtype for which ``accepts(dt)`` holds (ValueError naming ``dtype`` and ``accepted``
    otherwise), 64-bit only with JAX's x64 mode."""
    if dtype is None:
        return default_float_dtype()
    try:
        dt = np.dtype(jnp.dtype(dtype))
    except TypeError as err:
        raise ValueError(f"dtype must be {accepted}; got {dtype!r}") from err
    if not accepts(dt):
        raise ValueError(f"dtype must be {accepted}; got {dtype!r}")
    if dt.itemsize == 8 and not jax.config.jax_enable_x64:
        raise ValueError(_X64_MESSAGE)
    return dt


def device_array(x: Any, dtype: Any) -> jax.Array:
    """``x`` as a device array of ``dtype`` (booleans stay booleans), the cast done by NumPy
    (round to nearest even, as XLA's convert) and the result put on the device as it is:
    ``jnp.asarray(x, dtype)`` would run an eager program compiled of its own. A jax array
    already of ``dtype`` is returned as it is."""
    dt = np.dtype(dtype)
    if isinstance(x, jax.Array) and x.dtype == dt:
        return x
    arr = np.asarray(x)
    if arr.dtype != np.bool_:
        arr = arr.astype(dt, copy=False)
    return jax.device_put(arr)


def resolve_dtype(dtype: Any = None) -> np.dtype:
    """Turn ``None``/"float32"/"float64"/a dtype into a numpy dtype JAX can honour.

    Raises ValueError when float64 is asked for but JAX runs without x64, instead of letting
    JAX silently truncate to float32.
    """
    return _checked_float(dtype, lambda dt: dt in (np.dtype(np.float32), np.dtype(np.float64)),
                          "'float32' or 'float64'")


def float_dtype(dtype: Any = None) -> np.dtype:
    """:func:`resolve_dtype` for functions that take any floating dtype, not only 32/64 bits.

    ``None`` -> :func:`default_float_dtype`; otherwise any floating dtype JAX knows (float16,
    bfloat16, float32, float64), float64 only with JAX's 64-bit mode. ValueError naming
    ``dtype`` and the accepted values otherwise.
    """
    return _checked_float(dtype, lambda dt: jnp.issubdtype(dt, jnp.floating), _FLOATING)


# ---------------------------------------------------------------------------------------------
# Safe math (see the module docstring for what "safe" means)


def safe_sqrt(x, tiny: float = 0.0, xp: Any = jnp):
    """``sqrt(x)`` where ``x > tiny``, else 0, with gradient 0 (not inf/NaN) there.

    ``tiny`` (default 0) is the threshold below which ``x`` counts as zero (a caller working
    with squared norms near underflow passes e.g. ``sqrt(finfo.tiny)``). ``xp``: ``jax.numpy``
    (default) or ``numpy``, for host-side use of the same formula.
    """
    ok = x > tiny
    return xp.where(ok, xp.sqrt(xp.where(ok, x, 1.0)), 0.0)


def safe_norm(v, axis: int = -1, tiny: float = 0.0):
    """Euclidean norm of ``v`` over ``axis``, with a zero (not NaN) gradient at the zero vector.

    ``|v| = safe_sqrt(sum(v * v, axis), tiny)``: exactly ``sqrt`` of the sum of squares
    where that exceeds ``tiny`` (default 0), and 0 with gradient 0 elsewhere.
    """
    return safe_sqrt(jnp.sum(v * v, axis=axis), tiny)


def safe_norm_rows(rows):
    """Euclidean norm of vectors given as coordinate rows (a sequence of same-shape arrays,
    e.g. ``[x, y, z]`` of ``[S]`` each): ``safe_sqrt(sum(r * r for r in rows))``.

    The sum is Python's ``sum`` over the rows, in order (the operations of the code it
    replaced); 0 with gradient 0 where every row is 0.
    """
    return safe_sqrt(sum(r * r for r in rows))


def safe_normalize(v, axis: int = -1, tiny: float = 0.0):
    """``v / |v|`` over ``axis`` (as ``v * rsqrt(|v|^2)``); 0 with gradient 0 where
    ``|v|^2 <= tiny`` (default 0)."""
    sq = jnp.sum(v * v, axis=axis, keepdims=True)
    ok = sq > tiny
    return jnp.where(ok, v * jax.lax.rsqrt(jnp.where(ok, sq, 1.0)), 0.0)


def safe_atan2(y, x):
    """``atan2(y, x)`` with ``atan2(0, 0) = 0`` and a zero (not NaN) gradient there."""
    zero = (y == 0) & (x == 0)
    return jnp.where(zero, 0.0, jnp.arctan2(jnp.where(zero, 0.0, y), jnp.where(zero, 1.0, x)))


def dot3(a, b):
    """``a . b`` of two 3-vectors given as sequences of 3 coordinates (scalars or same-shape
    rows): ``a[0] b[0] + a[1] b[1] + a[2] b[2]``, summed in that order. No guard needed."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross3(a, b):
    """``a x b`` of two 3-vectors given as sequences of 3 coordinates (scalars or same-shape
    rows), as a tuple of 3 coordinates. No guard needed."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
