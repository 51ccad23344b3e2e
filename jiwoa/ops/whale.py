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
    """

    population_size: int = 30
    num_steps: int = 500
    init: str = "tent"
    coefficient: str = "nonlinear"
    convergence: str = "cosine"
    weight: str = "adaptive"
    diagnostics: bool = True


CONFIG_CHOICES = {
    "init": ("uniform", "tent"),
    "coefficient": ("random", "nonlinear"),
    "convergence": ("linear", "cosine"),
    "weight": schedules.WEIGHT_STRATEGIES,
    "diagnostics": (True, False),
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
    """The random numbers of one step, one entry per whale."""

    r1: jax.Array  # U(0,1) for A = 2 a r1 - a (used by non-spiral whales)
    r2: jax.Array | None  # U(0,1) for C = 2 r2 (WOA only)
    l: jax.Array  # U(-1,1) for the spiral (used by spiral whales)
    spiral: jax.Array  # bool: p >= 0.5, probability 1/2
    rand_index: jax.Array  # int32 in [0, N): X_rand for search moves


def draw_whales(key: jax.Array, population_size: int, dtype, with_r2: bool,
                extra: bool = False) -> tuple[WhaleDraws, jax.Array | None]:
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
    """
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

    Args:
      positions: [N, D]; best_position: [D]; rand_index: int [N];
      A, C, l: [N] (C may be a scalar); spiral: bool [N]; gamma, b: scalars.
    Returns:
      new positions [N, D] (unclipped).
    """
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
    draws, extra_words = draw_whales(key, N, dtype, with_r2=config.coefficient == "random",
                                     extra=cosine)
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

    moved = whale_move(state.positions, state.best_position, draws.rand_index, A, C, draws.l,
                       draws.spiral, gamma, params.b)
    positions = pop_ops.clip_to_box(moved, lower, upper)
    fitness = problem.evaluate(positions)
    best_position, best_fitness = pop_ops.update_best(positions, fitness, state.best_position,
                                                      state.best_fitness)
    finite = jnp.isfinite(fitness)
    mean_fitness = jnp.sum(jnp.where(finite, fitness, 0)) / jnp.maximum(jnp.sum(finite), 1)
    if config.diagnostics:
        explore = ~draws.spiral & (jnp.abs(A) >= 1)  # search-for-prey moves (4.1, EDBI)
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
