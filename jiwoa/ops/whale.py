"""The whale update shared by WOA (section 2) and IWOA (section 3).

WOA and IWOA differ only in where the numbers come from (random C or the C(t) schedule, linear
a or IWOA's alpha, inertia weight gamma, uniform or Tent initialisation), not in the move
itself. ``whale_move`` is the deterministic move given those numbers; ``draw_whales`` turns one
block of random words into them; ``whale_init`` and ``whale_step`` assemble an algorithm from
a :class:`WhaleConfig`, so WOA is IWOA with every change switched off.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jiwoa import chaos, schedules
from jiwoa.ops import population as pop_ops
from jiwoa.ops.random import (bit, index_from_bits, low_bits, materialize, threefry_words,
                              uniform_from_bits)

__all__ = [
    "WhaleConfig",
    "WhaleParams",
    "WhaleState",
    "WhaleInfo",
    "WhaleBestInfo",
    "WhaleDraws",
    "whale_move",
    "draw_whales",
    "spiral_l",
    "whale_init",
    "whale_step",
]

# Populations up to this size take the X_rand index from 17 spare bits of the two words a WOA
# whale draws (relative selection bias <= 256 / 2**17 = 0.2%); larger ones draw a third word.
_SHARED_INDEX_MAX_POPULATION = 256


class WhaleConfig(NamedTuple):
    """Static settings of the whale family (hashable; changing one recompiles).

    Attributes:
      population_size: number of whales N.
      num_steps: number of iterations T.
      init: "uniform" (WOA) or "tent" (IWOA, section 3.1).
      coefficient: "random" (WOA: C = 2 r2 per whale) or "nonlinear" (IWOA: C = 2 - (t/T)^3,
        section 3.2).
      convergence: "linear" (WOA: a = 2 (1 - t/T)) or "cosine" (IWOA's two-branch alpha,
        section 3.3).
      weight: inertia weight gamma: "fixed" (gamma = 1, WOA), "linear" or "adaptive" (IWOA,
        section 3.4). Table 4.1 compares the three.
      diagnostics: record the population diversity and the step-size statistics of
        exploration / exploitation moves (EDBI, Table 4.1) in every step's info. Two extra
        passes over the population, about a third of a step's time on a CPU; with False the
        info is a :class:`WhaleBestInfo` (best-so-far, mean fitness, a, gamma).
      coefficients: how the paper's "coefficient vectors" A and C are read (section 2.1):

        * "scalar" (default): one r1 and one r2 per whale, as in Mirjalili's reference code,
          so A = 2 a r1 - a and C = 2 r2 are per-whale scalars and the |A| >= 1 test picks
          exploration or encircling for the whole whale. Every move is then X* (or X_rand)
          plus a multiple of the one vector |C X* - X|, whose coordinates are all >= 0:
          one number scales every coordinate's step, which pulls towards the origin.
          ``python benchmarks/coefficients.py`` (50 trials x 500 steps, N = 30, float64)
          measures it: scalar WOA / IWOA reach 1e-84 / 6e-67 on F1 and exactly 0 on F4 and
          F6 (the paper's Table 4.2 IWOA: 0, 1e-72, 1e-10), but 4e4 / 5e4 on the shifted F1s
          and 4e2 / 6e2 on F6s. The vector reading gets 3e-22 / 8e-18 on F1 and about 150
          on F4, but 14 / 2.8 on F1s and 1.1 / 1.0 on F6s. The default stays "scalar": it
          reproduces Table 4.2 (IWOA solves 5 of F1-F6 as in the paper; vector: 2).
        * "vector": r1 and r2 drawn per whale AND per dimension, so A and C are [N, D] and the
          products of equations 2.1-2.2 are elementwise, as the paper's notation
          (A . D, C . X*) reads. For IWOA the C of section 3.2 is the deterministic C(t),
          the same for every coordinate, so there the vector reading changes A only.
          The branch test is per dimension: coordinate d follows the search rule (2.1,
          towards X_rand) where |A_d| >= 1 and the encircling rule (2.2, towards X*) where
          |A_d| < 1. Reason: 2.1 and 2.2 are elementwise equations, so the coordinate-wise
          test is the one that applies each equation where its coefficient says so; it keeps
          the exploration share of the a-schedule of the scalar reading (a coordinate
          explores with probability 1 - 1/a for a > 1, never once a < 1, the paper's "|A| < 1
          forces exploitation"). A norm test would not: ||A|| of D uniform coordinates in
          [-a, a] is about a sqrt(D / 3) (3.2 a for D = 30), so whales would keep exploring
          far into the a < 1 half of the run. The spiral coin p and l stay one per whale.
          For EDBI (``diagnostics``) a non-spiral whale counts as exploring when at least
          half of its coordinates follow the search rule.
      spiral: the spiral parameter l of the bubble-net move (section 2.3): "paper" (default)
        draws l ~ U(-1, 1) as the paper states; "mirjalili" follows Mirjalili's reference
        code, l = (a2 - 1) r + 1 with r ~ U(0, 1) and a2 = -1 - t/T falling linearly from -1
        to -2 over the run (so l in (a2, 1]: later spirals get e^{b l} < e^{-1}, tighter
        around X*).
    """

    population_size: int = 30
    num_steps: int = 500
    init: str = "tent"
    coefficient: str = "nonlinear"
    convergence: str = "cosine"
    weight: str = "adaptive"
    diagnostics: bool = True
    coefficients: str = "scalar"
    spiral: str = "paper"


CONFIG_CHOICES = {
    "init": ("uniform", "tent"),
    "coefficient": ("random", "nonlinear"),
    "convergence": ("linear", "cosine"),
    "weight": schedules.WEIGHT_STRATEGIES,
    "diagnostics": (True, False),
    "coefficients": ("scalar", "vector"),
    "spiral": ("paper", "mirjalili"),
}


class WhaleParams(NamedTuple):
    """Dynamic numbers of the whale family (a new value never recompiles).

    Attributes:
      b: spiral shape constant of the bubble-net move (section 2.3); 1 in the paper.
      p_alpha: probability threshold P_alpha of IWOA's alpha (section 3.3), in [0, 1]; unused
        by WOA. The paper gives no value. 0.7 had the best mean rank of median final error over
        F1-F9 in ``JAX_ENABLE_X64=1 python benchmarks/p_alpha_sweep.py`` (P_alpha in 0, 0.1,
        ..., 1; 30 trials x 500 steps, population 30, float64, seed 2024): mean ranks 9.06
        (0.0), 7.33, 6.33, 5.78, 5.22, 5.89, 5.33, 4.78 (0.7), 5.44, 5.00, 5.83 (1.0). Values
        below 0.3 fail on F2, F7 and F9; values below 0.6 stall on F3 (error 28.7 vs 0.22).
    """

    b: float = 1.0
    p_alpha: float = 0.7


class WhaleState(NamedTuple):
    positions: jax.Array  # [N, D]
    fitness: jax.Array  # [N], NaN mapped to +inf
    best_position: jax.Array  # [D], best point found so far
    best_fitness: jax.Array  # [], its fitness
    num_evals: jax.Array  # [] int32, fitness evaluations so far
    iteration: jax.Array  # [] int32, the next step index t


class WhaleInfo(NamedTuple):
    """Per-step record (stacked over steps by ``run``)."""

    best_fitness: jax.Array  # best-so-far after the step
    mean_fitness: jax.Array  # mean of the finite fitness values of the new population
    diversity: jax.Array  # mean distance to the best, relative to the box diagonal
    convergence: jax.Array  # a (WOA) or alpha (IWOA) used in the step
    gamma: jax.Array  # inertia weight used in the step
    moves: pop_ops.MoveStats  # step sizes of exploration / exploitation moves (EDBI)


class WhaleBestInfo(NamedTuple):
    """Per-step record without the population diagnostics (``diagnostics=False``)."""

    best_fitness: jax.Array
    mean_fitness: jax.Array
    convergence: jax.Array
    gamma: jax.Array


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


def whale_move(positions, best_position, rand_index, A, C, l, spiral, gamma, b):
    """The synchronous whale update (sections 2.1-2.3; with gamma, section 3.4).

    For whale i with scalars A_i, C_i, l_i and coin p_i (``spiral`` = p_i >= 0.5)::

        encircle   (p < 0.5, |A| < 1):  X* - gamma A |C X* - X|                (2.2 / 3.4)
        spiral     (p >= 0.5):          gamma |X* - X| e^{b l} cos(2 pi l) + X* (2.3 / 3.4)
        search     (p < 0.5, |A| >= 1): X_rand - gamma A |C X_rand - X|         (2.1 / 3.4)

    computed as one expression ``target + k |c target - X|`` with ``target`` the best or the
    random whale, ``k = -gamma A`` or ``gamma e^{bl} cos(2 pi l)`` and ``c = C`` or 1.
    ``X*`` is the best position found so far (as in Mirjalili's reference code); all whales
    move from the positions of step t (the MATLAB code moves them one by one: a documented
    deviation). WOA is ``gamma = 1``. Clipping to the box is the caller's.

    With A of shape [N, D] (the vector reading, ``coefficients="vector"``) the products are
    elementwise and the branch is chosen per coordinate: coordinate d of a non-spiral whale
    uses X*_d where |A_id| < 1 and X_rand,d where |A_id| >= 1 (see :class:`WhaleConfig`).

    Args:
      positions: [N, D]; best_position: [D]; rand_index: int [N];
      A, C, l: [N] (C may be a scalar); or A [N, D] with C [N, D] or a scalar;
      spiral: bool [N]; gamma, b: scalars.
    Returns:
      new positions [N, D] (unclipped).
    """
    if A.ndim == 2:
        return _whale_move_vector(positions, best_position, rand_index, A, C, l, spiral, gamma,
                                  b)
    num_whales = positions.shape[0]
    use_best = spiral | (jnp.abs(A) < 1)
    # row num_whales of the extended population is X*: one gather picks every target
    target_index = jnp.where(use_best, num_whales, rand_index)
    C = jnp.broadcast_to(C, A.shape)
    k = jnp.where(spiral, gamma * jnp.exp(b * l) * jnp.cos(2.0 * jnp.pi * l), -gamma * A)
    c = jnp.where(spiral, jnp.ones_like(C), C)
    # per-whale numbers computed once, not once per coordinate (ops/random.py: materialize)
    target_index, k, c = materialize((target_index, k, c))
    target = jnp.concatenate([positions, best_position[None, :]], axis=0)[target_index]
    return target + k[:, None] * jnp.abs(c[:, None] * target - positions)


def _whale_move_vector(positions, best_position, rand_index, A, C, l, spiral, gamma, b):
    """``whale_move`` with per-coordinate A [N, D] (and C [N, D] or scalar)."""
    rand_index, l, spiral = materialize((rand_index, l, spiral))
    spiral = spiral[:, None]
    use_best = spiral | (jnp.abs(A) < 1)  # [N, D]: the branch per coordinate
    target = jnp.where(use_best, best_position[None, :], positions[rand_index])
    spiral_k = gamma * jnp.exp(b * l) * jnp.cos(2.0 * jnp.pi * l)  # [N]
    k = jnp.where(spiral, spiral_k[:, None], -gamma * A)
    c = jnp.where(spiral, jnp.ones((), A.dtype), C)
    return target + k * jnp.abs(c * target - positions)


def spiral_l(u, t, T, dtype):
    """Mirjalili's spiral parameter ``l = (a2 - 1) u + 1``, ``a2 = -1 - t / T``, u ~ U(0, 1)."""
    a2 = (-1.0 - jnp.asarray(t, dtype) / T).astype(dtype)
    return (a2 - 1.0) * u + 1.0


def whale_init(config: WhaleConfig, key, problem, params) -> WhaleState:
    """Initial population (uniform, or Tent chaotic for IWOA, section 3.1) and its best."""
    lower, upper = problem.lower, problem.upper
    if config.init == "tent":
        unit = chaos.tent(key, (config.population_size, problem.num_dims), lower.dtype)
        positions = pop_ops.scale_to_box(unit, lower, upper)  # section 3.1: map to the box
    else:
        positions = pop_ops.uniform_population(key, config.population_size, lower, upper)
    fitness = problem.evaluate(positions)
    i = jnp.argmin(fitness)
    return WhaleState(
        positions=positions,
        fitness=fitness,
        best_position=positions[i],
        best_fitness=fitness[i],
        num_evals=jnp.asarray(config.population_size, jnp.int32),
        iteration=jnp.asarray(0, jnp.int32),
    )


def whale_step(config: WhaleConfig, key, state: WhaleState, problem, params):
    """One synchronous step of every whale; returns ``(state, WhaleInfo)``."""
    N, T = config.population_size, config.num_steps
    t = state.iteration
    dtype = state.positions.dtype
    lower, upper = problem.lower, problem.upper
    cosine = config.convergence == "cosine"
    vector = config.coefficients == "vector"
    draws, extra_words = draw_whales(key, N, dtype, with_r2=config.coefficient == "random",
                                     extra=cosine,
                                     num_dims=problem.num_dims if vector else None)
    if cosine:
        # section 3.3: one (u, n) pair per step, from the extra row of words
        u, n = uniform_from_bits(extra_words, dtype)
        a = schedules.iwoa_alpha(t, T, u, n, params.p_alpha).astype(dtype)
    else:
        a = schedules.woa_a(t, T).astype(dtype)  # section 2.1
    A = 2.0 * a * draws.r1 - a  # section 2.1: A = 2 a r - a
    if config.coefficient == "random":
        C = 2.0 * draws.r2  # section 2.1: C = 2 r
    else:
        C = schedules.iwoa_c(t, T).astype(dtype)  # section 3.2
    gamma = schedules.gamma(config.weight, t, T).astype(dtype)  # section 3.4
    if config.spiral == "mirjalili":
        # u recovered exactly: l = 2u - 1 with u a multiple of 2**-23 (ops/random.py)
        l = spiral_l(0.5 * (draws.l + 1.0), t, T, dtype)
    else:
        l = draws.l  # section 2.3: l ~ U(-1, 1)

    moved = whale_move(state.positions, state.best_position, draws.rand_index, A, C, l,
                       draws.spiral, gamma, params.b)
    positions = pop_ops.clip_to_box(moved, lower, upper)
    fitness = problem.evaluate(positions)
    best_position, best_fitness = pop_ops.update_best(positions, fitness, state.best_position,
                                                      state.best_fitness)
    finite = jnp.isfinite(fitness)
    mean_fitness = jnp.sum(jnp.where(finite, fitness, 0)) / jnp.maximum(jnp.sum(finite), 1)
    if config.diagnostics:
        search = jnp.abs(A) >= 1
        if vector:  # a whale explores when at least half its coordinates search
            search = 2 * jnp.sum(search, axis=1) >= problem.num_dims
        explore = ~draws.spiral & search  # search-for-prey moves (4.1, EDBI)
        info = WhaleInfo(
            best_fitness=best_fitness,
            mean_fitness=mean_fitness,
            diversity=pop_ops.diversity(positions, best_position, lower, upper),
            convergence=a,
            gamma=gamma,
            moves=pop_ops.move_stats(state.positions, positions, explore, lower, upper),
        )
    else:
        info = WhaleBestInfo(best_fitness, mean_fitness, a, gamma)
    new_state = WhaleState(
        positions=positions,
        fitness=fitness,
        best_position=best_position,
        best_fitness=best_fitness,
        num_evals=state.num_evals + jnp.int32(N),
        iteration=t + 1,
    )
    return new_state, info
