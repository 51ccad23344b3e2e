"""The artificial bee colony shared by ABC (Karaboga 2005) and IABC (Zhu & Kwong 2010, GABC).

ABC and its gbest-guided variant differ only in the neighbour move: ABC's
``v_ij = x_ij + phi_ij (x_ij - x_kj)`` gains the term ``psi_ij (y_j - x_ij)`` towards the best
point found so far ``y`` (Zhu & Kwong 2010, eq. 5). Everything else (employed, onlooker and
scout phases, greedy selection, trial counters) is this module.

The colony and the budget
-------------------------
A population of N bees tends ``SN = ceil(N / 2)`` food sources: SN employed bees (one per
source) and ``M = N - SN`` onlookers (Karaboga 2005: half employed, half onlookers, SN = N / 2;
for an odd N the extra bee is employed). Each step is one of Karaboga's cycles and evaluates
exactly N points: SN employed candidates, then M onlooker candidates.

Scout phase and the budget: Karaboga's code ends a cycle by replacing the most-tried source
(trial counter > limit) with a uniform random point and evaluating it there, one evaluation
outside the 2 SN of the cycle. Here the scout decision is taken at the start of the next step,
from the same trial counters (nothing happens between the end of one cycle and the start of
the next, so the decision is the same), and the random point takes the place of that source's
employed candidate: it is evaluated in the employed phase and replaces the source
unconditionally, with its trial counter reset to 0. So the budget stays N per step; the price
is that an abandoned source gets no employed neighbour move in the step in which it is
re-seeded (its onlookers still search around it). The best-so-far is kept separately, so
abandoning the best source loses nothing (Karaboga memorises the best before the scout phase).

``State.positions`` is the colony, ``[N, D]``: rows ``0..SN-1`` are the food sources (where the
employed bees are), rows ``SN..N-1`` the candidate each onlooker evaluated last; ``fitness``
holds their values. At initialisation the N uniform points of
``jiwoa.ops.population.uniform_population`` are all evaluated; the first SN become the food
sources and the remaining M are the onlookers' first points (they count for the best-so-far).
Every row is clipped to the box.

Deviations from Karaboga's published code, each documented where it is implemented:
greedy selection compares objective values instead of the quality ``1 / (1 + f)`` (equal in
exact arithmetic; the quality rounds to 1 for f < 1e-16 and would stop progress there);
onlookers choose sources with the paper's probability ``fit_i / sum fit`` (the code uses
``0.9 fit_i / max fit + 0.1``), all M at once and with replacement, and move from the sources
as they are after the employed phase (the code's onlookers visit the sources one by one and see
each other's improvements); when several onlookers pick
the same source, the best of their candidates is compared with the source (ties: the first
onlooker), and the source's trial counter is reset if it improved, else raised by the number
of onlookers that picked it (one failed trial each, as in the sequential code).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa.ops import population as pop_ops
from jiwoa.ops.random import (index_from_bits, low_bits, materialize, threefry_words,
                              uniform_from_bits)

__all__ = [
    "BeeConfig",
    "BeeState",
    "BeeInfo",
    "BeeDraws",
    "num_sources",
    "draw_bees",
    "partner_index",
    "neighbour_move",
    "fitness_quality",
    "onlooker_weights",
    "roulette",
    "greedy_select",
    "best_per_source",
    "scout_index",
    "bee_init",
    "bee_step",
]

# Onlooker conflicts are resolved with a dense [M, SN] comparison up to this many entries
# (cheapest for the usual colonies of tens of bees) and with segment reductions (scatter) above
# it, so that a colony of 65536 bees does not build a 2**30-entry matrix. Both give the same
# result (tested).
_DENSE_CONFLICT_MAX_ENTRIES = 1 << 16


class BeeConfig(NamedTuple):
    """Static settings of a bee colony (ABC and IABC).

    Attributes:
      population_size: colony size N (>= 3): SN = ceil(N / 2) employed bees, N - SN onlookers.
      num_steps: number of cycles T; each evaluates N points.
    """

    population_size: int = 30
    num_steps: int = 500


class BeeState(NamedTuple):
    positions: jax.Array  # [N, D]: SN food sources, then the M onlookers' last candidates
    fitness: jax.Array  # [N], NaN mapped to +inf
    trials: jax.Array  # [SN] int32: cycles since the source last improved (Karaboga's trial)
    best_position: jax.Array  # [D], best point found so far
    best_fitness: jax.Array  # [], its fitness
    num_evals: jax.Array  # [] int32, fitness evaluations so far
    iteration: jax.Array  # [] int32, the next step index t


class BeeInfo(NamedTuple):
    """Per-step record (stacked over steps by ``run``)."""

    best_fitness: jax.Array  # best-so-far after the step
    mean_fitness: jax.Array  # mean of the finite fitness values of the food sources
    employed_success: jax.Array  # fraction of employed candidates that replaced their source
    onlooker_success: jax.Array  # fraction of onlookers whose source was improved this step
    scouted: jax.Array  # int32 0/1: a source was abandoned and re-seeded in this step
    max_trials: jax.Array  # int32: the largest trial counter after the step


class BeeDraws(NamedTuple):
    """The random numbers of one step; bees ``0..SN-1`` are employed, ``SN..N-1`` onlookers."""

    phi: jax.Array  # [N] U(-1, 1): the step along x_i - x_k
    psi_unit: jax.Array  # [N] U(0, 1): psi = c * psi_unit (IABC only)
    choice_unit: jax.Array  # [N] U(0, 1): the onlooker's roulette number (onlookers only)
    dim: jax.Array  # [N] int32 in [0, D): the one coordinate j that the move changes
    partner_offset: jax.Array  # [N] int32 in [0, SN - 1): partner k = (i + 1 + offset) mod SN
    scout_unit: jax.Array  # [D] U(0, 1): the scout's random point, in unit coordinates


def num_sources(population_size: int) -> tuple[int, int]:
    """``(SN, M)``: food sources (employed bees) and onlookers of a colony of N bees.

    ``SN = ceil(N / 2)``, ``M = N - SN`` (Karaboga 2005: SN = N / 2 for an even colony).
    Raises ValueError for N < 3: a neighbour move needs a partner source k != i.
    """
    n = int(population_size)
    if n < 3:
        raise ValueError(
            f"population_size of a bee colony must be >= 3 (at least two food sources, so that "
            f"a neighbour move has a partner k != i); got {population_size!r}")
    sn = (n + 1) // 2
    return sn, n - sn


def draw_bees(key: jax.Array, population_size: int, num_dims: int, dtype) -> BeeDraws:
    """All random numbers of one step from ``2 N + ceil(D / 2)`` Threefry-2x32 hashes.

    One call of :func:`jiwoa.ops.random.threefry_words` gives two word arrays ``first`` and
    ``second``. For bee ``b``: ``w0 = first[b]``, ``w1 = second[b]``, ``w2 = first[N + b]``,
    ``w3 = second[N + b]``. The top 23 bits of w0, w1 and w2 give phi = 2 u - 1, psi_unit and
    choice_unit; all 32 bits of w3 give the dimension j (bias <= D / 2**32); the low 9 bits of
    w0, w1 and w2 (which the uniforms ignore) form a 27-bit field for the partner offset
    (relative bias <= SN / 2**27). The remaining words give the scout's D unit coordinates.
    """
    n = int(population_size)
    sn, _ = num_sources(n)
    scout_pairs = (num_dims + 1) // 2
    first, second = threefry_words(key, 2 * n + scout_pairs)
    w0, w1, w2, w3 = first[:n], second[:n], first[n:2 * n], second[n:2 * n]
    field = ((low_bits(w0, 9) << jnp.uint32(18)) | (low_bits(w1, 9) << jnp.uint32(9))
             | low_bits(w2, 9))
    scout_words = jnp.concatenate([first[2 * n:], second[2 * n:]])[:num_dims]
    phi, psi_unit, choice_unit, dim, offset = materialize((
        2.0 * uniform_from_bits(w0, dtype) - 1.0,  # phi ~ U(-1, 1) (Karaboga 2005)
        uniform_from_bits(w1, dtype),
        uniform_from_bits(w2, dtype),
        index_from_bits(w3, 32, num_dims),
        index_from_bits(field, 27, sn - 1),
    ))
    return BeeDraws(phi=phi, psi_unit=psi_unit, choice_unit=choice_unit, dim=dim,
                    partner_offset=offset, scout_unit=uniform_from_bits(scout_words, dtype))


def partner_index(source_index: jax.Array, partner_offset: jax.Array, num_sources_: int):
    """Partner ``k = (i + 1 + offset) mod SN``: uniform over the SN - 1 sources other than i.

    Karaboga's code redraws k until k != i; shifting a uniform offset in [0, SN - 1) past i
    gives the same distribution with one draw.
    """
    return (source_index + 1 + partner_offset) % num_sources_


def neighbour_move(x, partner, gbest, dim, phi, psi, lower, upper):
    """The neighbour food source, changed in ONE coordinate j per bee, clipped to the box.

    ABC (Karaboga 2005, Karaboga & Basturk 2007 eq. 2.2):
        v_ij = x_ij + phi_ij (x_ij - x_kj),                     phi ~ U(-1, 1)
    IABC / GABC (Zhu & Kwong 2010, eq. 5):
        v_ij = x_ij + phi_ij (x_ij - x_kj) + psi_ij (y_j - x_ij),  psi ~ U(0, C)
    with y the best point found so far; v_il = x_il for l != j. v_ij is clipped to
    [lower_j, upper_j] as in Karaboga's code.

    Args:
      x: [B, D] the bees' sources; partner: [B, D] the partner sources x_k; gbest: [D] or
        None (ABC); dim: int [B]; phi: [B]; psi: [B] or None (ABC); lower, upper: [D].
    Returns:
      [B, D] candidates.
    """
    # computed on whole rows and selected by a one-hot mask (no gathers: a smaller program);
    # the other coordinates of x are already inside the box, so clipping the row clips v_ij.
    # Gathering x_ij, x_kj, y_j and the bounds and computing and clipping v_ij alone was
    # measured 0.6-0.8x the step time (benchmarks/ga_abc_steps.py), with the same candidates
    # bit for bit, but XLA fuses the objective's reduction with this expression and then
    # vectorises it differently: fitness values changed in the last bit in seeded runs (the
    # pinned digests of tests/test_abc.py), so the row form stays.
    mask = jnp.arange(x.shape[1], dtype=dim.dtype)[None, :] == dim[:, None]
    v = x + phi[:, None] * (x - partner)
    if psi is not None:
        v = v + psi[:, None] * (gbest[None, :] - x)
    return pop_ops.clip_to_box(jnp.where(mask, v, x), lower, upper)


def fitness_quality(fitness: jax.Array) -> jax.Array:
    """Karaboga's fitness quality: ``1 / (1 + f)`` for f >= 0, ``1 + |f|`` for f < 0.

    +inf (and NaN, already mapped to +inf) gets quality 0, so it is never chosen while a
    finite source exists.
    """
    return jnp.where(fitness >= 0, 1.0 / (1.0 + jnp.abs(fitness)), 1.0 + jnp.abs(fitness))


def onlooker_weights(fitness: jax.Array) -> jax.Array:
    """Unnormalised onlooker probabilities ``p_i ∝ fit_i`` (Karaboga & Basturk 2007, eq. 2.1).

    The quality is capped at ``finfo.max / SN`` so that the sum stays finite for f = -inf or
    huge negative f; when every source has quality 0 (all +inf) the choice is uniform.
    """
    sn = fitness.shape[0]
    cap = jnp.asarray(np.finfo(fitness.dtype).max / (sn + 1), fitness.dtype)
    fit = jnp.minimum(fitness_quality(fitness), cap)
    return jnp.where(jnp.sum(fit) > 0, fit, jnp.ones_like(fit))


def roulette(weights: jax.Array, unit: jax.Array) -> jax.Array:
    """Roulette-wheel choice: index i with ``cdf[i-1] <= u * cdf[-1] < cdf[i]``.

    ``weights``: [SN] >= 0 with a positive sum; ``unit``: [M] in [0, 1). A source of weight 0
    is never chosen. Returns int32 [M].
    """
    cdf = jnp.cumsum(weights)
    target = unit * cdf[-1]
    if weights.shape[0] * unit.shape[0] <= _DENSE_CONFLICT_MAX_ENTRIES:
        index = jnp.sum(cdf[None, :] <= target[:, None], axis=1, dtype=jnp.int32)
    else:
        index = jnp.searchsorted(cdf, target, side="right", method="scan_unrolled")
    return jnp.minimum(index.astype(jnp.int32), weights.shape[0] - 1)


def greedy_select(x, fitness, candidate, candidate_fitness, trials, forced=None):
    """Karaboga's greedy selection of an employed bee: keep the better of source and candidate.

    The candidate replaces the source when strictly better (or when ``forced``: the scout's
    random point); the trial counter is reset to 0 on replacement, else raised by 1.
    Objective values are compared directly (Karaboga's code compares the quality
    ``1 / (1 + f)``: the same order in exact arithmetic, but it rounds to 1 for f < 1e-16).

    Returns ``(x, fitness, trials, replaced)``.
    """
    replaced = candidate_fitness < fitness
    if forced is not None:
        replaced = replaced | forced
    return (jnp.where(replaced[:, None], candidate, x),
            jnp.where(replaced, candidate_fitness, fitness),
            jnp.where(replaced, 0, trials + 1).astype(trials.dtype),
            replaced)


def best_per_source(choice, candidate_fitness, num_sources_: int, dense: bool | None = None):
    """For each source, the best onlooker candidate among the onlookers that chose it.

    Returns ``(best_fitness [SN], winner [SN] int32, count [SN] int32)``: the lowest candidate
    fitness (+inf when no onlooker chose the source), the onlooker that found it (the first
    one on ties; M - 1 when none chose it), and how many onlookers chose the source.
    ``dense`` picks the [M, SN] comparison or segment reductions (default: by size).
    """
    m = choice.shape[0]
    if dense is None:
        dense = m * num_sources_ <= _DENSE_CONFLICT_MAX_ENTRIES
    inf = jnp.asarray(jnp.inf, candidate_fitness.dtype)
    if dense:
        chose = choice[:, None] == jnp.arange(num_sources_, dtype=choice.dtype)[None, :]
        masked = jnp.where(chose, candidate_fitness[:, None], inf)
        best = jnp.min(masked, axis=0)
        # the first chooser whose candidate equals the best (argmin alone could pick a
        # non-chooser when every candidate of the source is +inf)
        winner = jnp.argmax(chose & (masked == best[None, :]), axis=0).astype(jnp.int32)
        count = jnp.sum(chose, axis=0, dtype=jnp.int32)
        winner = jnp.where(count > 0, winner, m - 1)
        return best, winner, count
    best = jax.ops.segment_min(candidate_fitness, choice, num_segments=num_sources_)
    best = jnp.where(jnp.isnan(best), inf, best)
    count = jax.ops.segment_sum(jnp.ones_like(choice), choice, num_segments=num_sources_)
    is_best = candidate_fitness == best[choice]
    winner = jax.ops.segment_min(jnp.where(is_best, jnp.arange(m, dtype=jnp.int32), m - 1),
                                 choice, num_segments=num_sources_)
    best = jnp.where(count > 0, best, inf)
    winner = jnp.where(count > 0, winner, m - 1).astype(jnp.int32)
    return best, winner, count.astype(jnp.int32)


def scout_index(trials: jax.Array, limit: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Karaboga's scout rule: the source with the most trials is abandoned if trials > limit.

    At most one scout per cycle and the strict ``trial > limit``, as in Karaboga's MATLAB code;
    ties go to the lowest index (the MATLAB code takes the last: the order of equal counters
    carries no information). ``limit`` is a float; returns ``(index, fire)``.
    """
    i = jnp.argmax(trials).astype(jnp.int32)
    return i, trials[i].astype(limit.dtype) > limit


def bee_init(config, key, problem) -> BeeState:
    """N uniform points, all evaluated: the first SN are the food sources (module docstring)."""
    n = config.population_size
    sn, _ = num_sources(n)
    positions = pop_ops.uniform_population(key, n, problem.lower, problem.upper)
    fitness = problem.evaluate(positions)
    i = jnp.argmin(fitness)
    return BeeState(
        positions=positions,
        fitness=fitness,
        trials=jnp.zeros((sn,), jnp.int32),
        best_position=positions[i],
        best_fitness=fitness[i],
        num_evals=jnp.asarray(n, jnp.int32),
        iteration=jnp.asarray(0, jnp.int32),
    )


def bee_step(config, key, state: BeeState, problem, limit_factor, c=None):
    """One ABC cycle (scout decision, employed phase, onlooker phase); ``(state, BeeInfo)``.

    ``limit = limit_factor * SN * D`` (Karaboga & Basturk 2008 and Karaboga & Akay 2009 use
    limit = SN * D; Karaboga's reference code hard-codes limit = 100). ``c`` is None for ABC
    and GABC's C for IABC (psi ~ U(0, C)).
    """
    n = config.population_size
    sn, m = num_sources(n)
    dtype = state.positions.dtype
    lower, upper = problem.lower, problem.upper
    num_dims = problem.num_dims
    draws = draw_bees(key, n, num_dims, dtype)
    guided = c is not None
    psi = c * draws.psi_unit if guided else None
    sources, source_fitness = state.positions[:sn], state.fitness[:sn]
    limit = jnp.asarray(limit_factor, dtype) * jnp.asarray(sn * num_dims, dtype)

    # scout phase of the previous cycle (module docstring): its random point is this step's
    # employed candidate of the abandoned source
    scout, fire = scout_index(state.trials, limit)
    scout_point = pop_ops.scale_to_box(draws.scout_unit[None, :], lower, upper)
    is_scout = fire & (jnp.arange(sn, dtype=jnp.int32) == scout)

    # employed phase: one neighbour move per source, greedy selection
    own = jnp.arange(sn, dtype=jnp.int32)
    partner = partner_index(own, draws.partner_offset[:sn], sn)
    candidates = neighbour_move(sources, sources[partner], state.best_position,
                                draws.dim[:sn], draws.phi[:sn],
                                None if psi is None else psi[:sn], lower, upper)
    candidates = jnp.where(is_scout[:, None], scout_point, candidates)
    candidate_fitness = problem.evaluate(candidates)
    sources, source_fitness, trials, employed_ok = greedy_select(
        sources, source_fitness, candidates, candidate_fitness, state.trials, forced=is_scout)
    best_position, best_fitness = pop_ops.update_best(candidates, candidate_fitness,
                                                      state.best_position, state.best_fitness)

    # onlooker phase: M onlookers choose sources by roulette on the quality, move, and the best
    # candidate per source competes with it (module docstring)
    choice = roulette(onlooker_weights(source_fitness), draws.choice_unit[sn:])
    partner = partner_index(choice, draws.partner_offset[sn:], sn)
    looks = neighbour_move(sources[choice], sources[partner], best_position, draws.dim[sn:],
                           draws.phi[sn:], None if psi is None else psi[sn:], lower, upper)
    look_fitness = problem.evaluate(looks)
    found, winner, count = best_per_source(choice, look_fitness, sn)
    improved = (count > 0) & (found < source_fitness)
    sources = jnp.where(improved[:, None], looks[winner], sources)
    source_fitness = jnp.where(improved, found, source_fitness)
    trials = jnp.where(improved, 0, trials + count).astype(jnp.int32)
    best_position, best_fitness = pop_ops.update_best(looks, look_fitness, best_position,
                                                      best_fitness)

    finite = jnp.isfinite(source_fitness)
    mean_fitness = jnp.sum(jnp.where(finite, source_fitness, 0)) / jnp.maximum(jnp.sum(finite), 1)
    info = BeeInfo(
        best_fitness=best_fitness,
        mean_fitness=mean_fitness,
        employed_success=jnp.mean(employed_ok & ~is_scout, dtype=dtype),
        onlooker_success=jnp.mean(improved[choice], dtype=dtype),
        scouted=fire.astype(jnp.int32),
        max_trials=jnp.max(trials),
    )
    new_state = BeeState(
        positions=jnp.concatenate([sources, looks], axis=0),
        fitness=jnp.concatenate([source_fitness, look_fitness]),
        trials=trials,
        best_position=best_position,
        best_fitness=best_fitness,
        num_evals=state.num_evals + jnp.int32(n),
        iteration=state.iteration + 1,
    )
    return new_state, info
