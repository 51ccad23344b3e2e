"""Turning raw 32-bit random words into the numbers the algorithms need.

Random-number generation, not arithmetic, dominates a vmapped whale step on a CPU (a WOA step
with its draws replaced by constants runs about 2.3x faster). jiwoa therefore keeps JAX's
default threefry generator, whose results are identical under ``vmap``, across batch sizes and
across backends, and draws as few words as the update needs: each word is split into bit
fields instead of drawing one number per call.

* ``uniform_from_bits`` uses the top 23 bits of a word: exactly ``m * 2**-23`` for an integer
  ``m``, in ``[0, 1 - 2**-23]``, the same values in float32 and float64 (the same resolution
  ``jax.random.uniform`` has in float32). Coefficients such as r1, r2 and l of the whale update
  carry 23 random bits in both precisions; positions themselves are full precision.
* ``index_from_bits`` maps a field of ``bits`` random bits to ``[0, n)`` by multiply-shift.
  Each index then has probability ``floor(2**bits / n)`` or ``ceil(2**bits / n)`` over
  ``2**bits``: a relative bias of at most ``n / 2**bits``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["uniform_from_bits", "index_from_bits", "low_bits", "bit", "threefry2x32",
           "threefry_words", "materialize"]

_U = jnp.uint32


def uniform_from_bits(words: jax.Array, dtype) -> jax.Array:
    """Top 23 bits of ``words`` (uint32) as a uniform number in ``[0, 1)`` of ``dtype``."""
    return (words >> _U(9)).astype(dtype) * jnp.asarray(2.0**-23, dtype)


def low_bits(words: jax.Array, num_bits: int) -> jax.Array:
    """The lowest ``num_bits`` bits of ``words`` (the part ``uniform_from_bits`` ignores)."""
    return words & _U((1 << num_bits) - 1)


def bit(words: jax.Array, position: int) -> jax.Array:
    """Bit ``position`` of ``words`` as a bool array (a fair coin per word)."""
    return ((words >> _U(position)) & _U(1)).astype(jnp.bool_)


def index_from_bits(field: jax.Array, num_bits: int, n: int) -> jax.Array:
    """Map a uniform ``num_bits``-bit field (uint32) to an int32 index in ``[0, n)``.

    ``floor(field * n / 2**num_bits)``. For ``num_bits == 32`` the 64-bit product is formed
    from 16-bit halves, so it is exact without 64-bit integers. Requires ``n <= 2**16``.
    """
    if not 1 <= n <= 1 << 16:
        raise ValueError(f"index range n must be in [1, 65536]; got {n}")
    if num_bits > 32 or num_bits < 1:
        raise ValueError(f"num_bits must be in [1, 32]; got {num_bits}")
    field = field.astype(_U)
    nn = _U(n)
    if num_bits + (n - 1).bit_length() <= 32:
        return ((field * nn) >> _U(num_bits)).astype(jnp.int32)
    # high word of the 48-bit product field * n, with field split as hi * 2**16 + lo
    hi = field >> _U(16)
    lo = field & _U(0xFFFF)
    partial = hi * nn + ((lo * nn) >> _U(16))  # < 2**32 because n <= 2**16
    return (partial >> _U(num_bits - 16)).astype(jnp.int32)


# ----------------------------------------------------------------------------------------------
# Threefry-2x32 words, unrolled
#
# jax.random.bits(key, shape) with JAX's default (partitionable) threefry computes one
# Threefry-2x32 hash per output word and returns the XOR of the hash's two halves; on the CPU
# the hash is lowered as a rolled 5-iteration loop, which XLA cannot fuse with its consumers.
# ``threefry_words`` evaluates the same 20-round Threefry-2x32 (Salmon et al. 2011, the hash
# behind jax.random; checked bit for bit against jax.extend.random.threefry_2x32 in the tests)
# as straight-line uint32 arithmetic and keeps both 32-bit halves: two words per hash, fused
# into the update that uses them. Keys are still made and split by jax.random, so results stay
# identical under vmap and across batch sizes and backends.

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))


def _rotl(x, d: int, uint=_U):
    return (x << uint(d)) | (x >> uint(32 - d))


def threefry2x32(k1, k2, x1, x2, uint=_U):
    """The Threefry-2x32 block function with 20 rounds, unrolled; all arguments uint32.

    ``uint`` makes the constants: ``jnp.uint32`` (default, traced into a program) or
    ``np.uint32`` to hash NumPy arrays on the host (``jiwoa.core.trial_key_data``; wrap the
    call in ``np.errstate(over="ignore")``: the additions wrap by design)."""
    ks = (k1, k2, k1 ^ k2 ^ uint(0x1BD11BDA))
    x1 = x1 + ks[0]
    x2 = x2 + ks[1]
    for block in range(5):
        for r in _ROTATIONS[block % 2]:
            x1 = x1 + x2
            x2 = _rotl(x2, r, uint) ^ x1
        x1 = x1 + ks[(block + 1) % 3]
        x2 = x2 + ks[(block + 2) % 3] + uint(block + 1)
    return x1, x2


def threefry_words(key: jax.Array, num_pairs: int) -> tuple[jax.Array, jax.Array]:
    """Two arrays of ``num_pairs`` uniform uint32 words from one typed threefry key.

    Hash ``i`` is Threefry-2x32 of the counter ``(i, 0)`` under the key; its two halves are
    the ``i``-th entries of the two arrays.
    """
    data = jax.random.key_data(key)
    counter = jnp.arange(num_pairs, dtype=_U)
    words = threefry2x32(data[0], data[1], counter, jnp.zeros_like(counter))
    return materialize(words)


def materialize(arrays):
    """Force XLA to compute each array of ``arrays`` once into a buffer.

    XLA's CPU pipeline drops ``optimization_barrier`` before fusion and duplicates cheap
    producers into every consumer: the Threefry hash (and the per-whale coefficients derived
    from it) would be recomputed for each of the [population, dims] elements of the update
    that uses it, 30x the work for 30 dimensions. A reduction over a stacked pair with the
    identity element (``x | 0``, ``x + 0``) is a no-op that the simplifier keeps and that
    fusion does not duplicate. Measured by ``benchmarks/throughput.py``.
    """
    return tuple(_materialize_one(a) for a in arrays)


def _materialize_one(a):
    if a.dtype == jnp.bool_:
        return _materialize_one(a.astype(jnp.uint8)).astype(jnp.bool_)
    if jnp.issubdtype(a.dtype, jnp.integer):
        op, zero = jax.lax.bitwise_or, jnp.zeros((), a.dtype)
    else:
        op, zero = jax.lax.add, jnp.zeros((), a.dtype)
    stacked = jnp.stack([a, jnp.zeros_like(a)])
    return jax.lax.reduce(stacked, zero, op, (0,))
