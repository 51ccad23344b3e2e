"""Sorting helpers for large populations: integer-keyed row sorts and sums over a sorted set.

XLA's CPU sort calls a comparator per pair; for floats that comparator first maps both values
to an integer order. Sorting the integer keys directly is several times faster
(``sort_rows``), and many O(n^2) pairwise sums become O(n log n) over a sorted copy
(``sum_abs_deviation_sorted``, the kernel widths of ACO_R's large archives).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["sort_rows", "sum_abs_deviation_sorted"]


def sum_abs_deviation_sorted(archive: jax.Array, centres: jax.Array) -> jax.Array:
    """``sum_e |archive[e] - centres[j]|`` per coordinate (``[k, D], [m, D] -> [m, D]``) from
    the archive sorted per coordinate and its prefix sums, O(k D log k + m D log k).

    Per coordinate, with the archive column sorted, ``c`` the number of entries below the
    centre ``v``, ``P`` their sum and ``T`` the column's total::

        sum_e |s_e - v| = (c v - P) + ((T - P) - (k - c) v) = v (2c - k) + T - 2P

    (entries equal to ``v`` add 0 on either side, so any split among ties gives the same sum).
    The column is shifted by its middle sorted entry first, so the prefix sums carry the
    archive's spread, not its offset from the origin (a converged archive far from 0 would
    otherwise lose its spread to cancellation); the median also minimises the sum of absolute
    deviations, so the shifted total bounds the rounding relative to the result. The sum is the
    same as the direct one to rounding, not bit for bit (prefix sums associate differently); a
    rounding below zero, possible only where every term is about 0, is clamped to 0.
    """
    k = archive.shape[0]
    ordered = sort_rows(archive.T)  # [D, k]: each coordinate's archive column, ascending
    middle = ordered[:, k // 2]  # [D]
    prefix = jnp.cumsum(ordered - middle[:, None], axis=1)
    prefix = jnp.concatenate([jnp.zeros_like(prefix[:, :1]), prefix], axis=1)  # [D, k + 1]
    below = jax.vmap(lambda row, v: jnp.searchsorted(row, v, side="left"))(
        ordered, centres.T)  # [D, m]: the counts c
    partial = jnp.take_along_axis(prefix, below, axis=1)  # [D, m]: the sums P
    v = centres.T - middle[:, None]
    total = v * (2 * below - k).astype(v.dtype) + prefix[:, k:] - 2.0 * partial
    return jnp.maximum(total, 0.0).T


def sort_rows(x: jax.Array) -> jax.Array:
    """``jnp.sort(x, axis=1)`` for finite floats, by sorting their bit patterns as integers.

    A float's bits, with the magnitude bits flipped where the sign bit is set, are a signed
    integer in the same order as the float (-0.0 just before 0.0). XLA's CPU sort compares
    integers much faster than floats (whose comparator first maps them to that order itself):
    a [100, 4,096] float32 sort took 16 ms this way against 66 ms by ``jnp.sort`` on this
    2-core CPU, and sorting along the minor axis (rows) is twice as fast as along columns.
    """
    itype = jnp.int64 if x.dtype == jnp.float64 else jnp.int32
    flip = jnp.asarray(jnp.iinfo(itype).max, itype)
    bits = jax.lax.bitcast_convert_type(x, itype)
    keys = jnp.sort(bits ^ ((bits >> (8 * x.dtype.itemsize - 1)) & flip), axis=1)
    return jax.lax.bitcast_convert_type(keys ^ ((keys >> (8 * x.dtype.itemsize - 1)) & flip),
                                        x.dtype)
