"""Numerics shared by every layer: the float dtype policy and NaN-safe elementwise math.

A leaf module: it imports only JAX and NumPy, so any module of jiwoa may use it.

**Dtype policy.** A ``dtype`` argument of ``None`` means JAX's default float dtype
(:func:`default_float_dtype`: float32 unless x64 is enabled); anything else must be float32
or float64, and float64 needs JAX's 64-bit mode (:func:`resolve_dtype` says so in a
ValueError instead of letting JAX truncate silently).
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

__all__ = ["default_float_dtype", "resolve_dtype"]


def default_float_dtype() -> np.dtype:
    """The float dtype JAX uses now: float64 when x64 is enabled, else float32."""
    return np.dtype(jax.dtypes.canonicalize_dtype(np.float64))


def resolve_dtype(dtype: Any = None) -> np.dtype:
    """Turn ``None``/"float32"/"float64"/a dtype into a numpy dtype JAX can honour.

    Raises ValueError when float64 is asked for but JAX runs without x64, instead of letting
    JAX silently truncate to float32.
    """
    if dtype is None:
        return default_float_dtype()
    try:
        dt = np.dtype(dtype)
    except TypeError as err:
        raise ValueError(f"dtype must be 'float32' or 'float64'; got {dtype!r}") from err
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"dtype must be 'float32' or 'float64'; got {dtype!r}")
    if dt == np.float64 and not jax.config.jax_enable_x64:
        raise ValueError(
            "dtype='float64' needs JAX's 64-bit mode: set JAX_ENABLE_X64=1 in the environment "
            "before starting Python, or call jax.config.update('jax_enable_x64', True) before "
            "creating any array."
        )
    return dt
