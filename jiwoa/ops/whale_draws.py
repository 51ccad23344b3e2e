"""The random numbers of a whale step: one Threefry hash per whale (``jiwoa.ops.whale``).

:func:`draw_whales` lays out the words of WOA's and IWOA's static configs (and of the vector
reading); :func:`draw_whales_data` those of the union of the variants, for the program whose
variant switches are data (``jiwoa.ops.whale.shared_form``): each variant reads the same words
as its static config.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jiwoa.ops.random import bit, index_from_bits, low_bits, threefry_words, uniform_from_bits

__all__ = ["WhaleDraws", "draw_whales", "draw_whales_data"]

# Populations up to this size take the X_rand index from 17 spare bits of the two words a WOA
# whale draws (relative selection bias <= 256 / 2**17 = 0.2%); larger ones draw a third word.
_SHARED_INDEX_MAX_POPULATION = 256


class WhaleDraws(NamedTuple):
    """The random numbers of one step, one entry per whale (r1, r2: [N, D] when drawn per
    dimension, ``coefficients="vector"``)."""

    r1: jax.Array  # U(0,1) for A = 2 a r1 - a (used by non-spiral whales)
    r2: jax.Array | None  # U(0,1) for C = 2 r2 (WOA only)
    l: jax.Array  # U(-1,1) for the spiral (used by spiral whales); l = 2 u - 1
    spiral: jax.Array  # bool: p >= 0.5, probability 1/2
    rand_index: jax.Array  # int32 in [0, N): X_rand for search moves


def draw_whales(key: jax.Array, population_size: int, dtype, with_r2: bool,
                extra: bool = False,
                num_dims: int | None = None) -> tuple[WhaleDraws, jax.Array | None]:
    """All per-whale random numbers of a step from 2 threefry words per whale (one hash).

    The words come from :func:`jiwoa.ops.random.threefry_words` (both halves of one
    Threefry-2x32 hash per whale).

    Bit layout of word 0: the top 23 bits give r1 for a non-spiral whale and l = 2u - 1 for a
    spiral whale (a whale uses one or the other, never both, so sharing the bits keeps every
    used number uniform and independent); bit 8 is the coin p >= 0.5; bits 0-7 are spare.
    Word 1: with ``with_r2`` (WOA) the top 23 bits give r2 and bits 0-8 together with word 0's
    bits 0-7 form a 17-bit field for the X_rand index; without (IWOA has no random C) all 32
    bits give the index. WOA populations over 256 whales draw a third word for the index.

    With ``extra`` one more row of words is drawn in the same call and returned as the second
    result (IWOA's per-step draws u and n of section 3.3); otherwise the second result is None.

    With ``num_dims`` (the vector reading, ``coefficients="vector"``) r1 and r2 are [N, D]:
    the per-whale words are laid out as without ``with_r2`` (word 0: l and the coin, word 1:
    the 32-bit X_rand index), the extra row follows, and then ceil(N D / 2) more hashes
    (N D with r2) give one word per coefficient: words 0 .. N D - 1 of the concatenated
    halves are r1 in row-major [N, D] order, the next N D are r2. One threefry call as before.
    """
    if num_dims is not None:
        return _draw_whales_vector(key, population_size, num_dims, dtype, with_r2, extra)
    third = with_r2 and population_size > _SHARED_INDEX_MAX_POPULATION
    num_pairs = population_size + int(extra) + (population_size if third else 0)
    first, second = threefry_words(key, num_pairs)
    w0, w1 = first[:population_size], second[:population_size]
    extra_words = (jnp.stack([first[population_size], second[population_size]])
                   if extra else None)
    u0 = uniform_from_bits(w0, dtype)
    spiral = bit(w0, 8)
    if with_r2:
        r2 = uniform_from_bits(w1, dtype)
        if third:
            rand_index = index_from_bits(first[-population_size:], 32, population_size)
        else:
            field = (low_bits(w1, 9) << jnp.uint32(8)) | low_bits(w0, 8)
            rand_index = index_from_bits(field, 17, population_size)
    else:
        r2 = None
        rand_index = index_from_bits(w1, 32, population_size)
    draws = WhaleDraws(r1=u0, r2=r2, l=2.0 * u0 - 1.0, spiral=spiral, rand_index=rand_index)
    return draws, extra_words


def draw_whales_data(key, population_size, dtype, woa_index):
    """``draw_whales`` for the union of the variants (:func:`shared_form`): the words of
    ``with_r2=True, extra=True``; the X_rand index of WOA's layout where ``woa_index`` (an
    unbatched bool: C random), else IWOA's 32-bit one, both from the same words as theirs."""
    n = population_size
    third = n > _SHARED_INDEX_MAX_POPULATION
    # hash n is IWOA's extra row and, over 256 whales, WOA's first third word: one variant
    # reads it, never both
    first, second = threefry_words(key, 2 * n if third else n + 1)
    w0, w1 = first[:n], second[:n]
    extra_words = jnp.stack([first[n], second[n]])
    u0 = uniform_from_bits(w0, dtype)
    if third:
        woa = index_from_bits(first[n:2 * n], 32, n)
    else:
        woa = index_from_bits((low_bits(w1, 9) << jnp.uint32(8)) | low_bits(w0, 8), 17, n)
    rand_index = jnp.where(woa_index, woa, index_from_bits(w1, 32, n))
    draws = WhaleDraws(r1=u0, r2=uniform_from_bits(w1, dtype), l=2.0 * u0 - 1.0,
                       spiral=bit(w0, 8), rand_index=rand_index)
    return draws, extra_words


def _draw_whales_vector(key, population_size, num_dims, dtype, with_r2, extra):
    """``draw_whales`` with per-dimension r1 (and r2): the layout of its docstring."""
    n = population_size
    per_coefficient = n * num_dims
    num_coefficients = per_coefficient * (2 if with_r2 else 1)
    head = n + int(extra)
    first, second = threefry_words(key, head + -(-num_coefficients // 2))
    w0, w1 = first[:n], second[:n]
    extra_words = jnp.stack([first[n], second[n]]) if extra else None
    words = jnp.concatenate([first[head:], second[head:]])
    r1 = uniform_from_bits(words[:per_coefficient], dtype).reshape(n, num_dims)
    r2 = (uniform_from_bits(words[per_coefficient:2 * per_coefficient], dtype)
          .reshape(n, num_dims) if with_r2 else None)
    draws = WhaleDraws(r1=r1, r2=r2, l=2.0 * uniform_from_bits(w0, dtype) - 1.0,
                       spiral=bit(w0, 8), rand_index=index_from_bits(w1, 32, n))
    return draws, extra_words
