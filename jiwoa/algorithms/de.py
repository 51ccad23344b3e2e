"""DE: classic differential evolution, DE/rand/1/bin (Storn & Price 1997).

R. Storn and K. Price, "Differential Evolution - A Simple and Efficient Heuristic for Global
Optimization over Continuous Spaces", Journal of Global Optimization 11 (1997) 341-359. Per
target vector x_i of the population (N members, D dimensions) and generation::

    v_i  = x_r1 + F (x_r2 - x_r3)                   mutation, r1, r2, r3, i mutually distinct
    u_ij = v_ij  if U_ij < CR or j = j_rand_i       binomial crossover, U_ij ~ U[0, 1),
           x_ij  otherwise                           j_rand_i uniform in {0 .. D-1}
    x_i <- u_i   if f(u_i) <= f(x_i)                 greedy one-to-one selection

Readings fixed here:

* Defaults F = 0.5 and CR = 0.9: Storn & Price's (1997) rules of thumb call F = 0.5 a good
  initial choice (F in [0.5, 1] is usually effective) and, since a large CR often speeds up
  convergence, suggest trying CR = 0.9 (or 1) first; F = 0.5, CR = 0.9 is the customary
  DE/rand/1/bin setting of the later literature. They also ask for NP between 5 D and 10 D;
  the population is the caller's choice here (``make`` defaults to 30, like every jiwoa
  algorithm), but it must be at least 4: r1, r2, r3 and i are four distinct members.
* The donors are uniform over the ordered triples of distinct members other than i, drawn
  without rejection: r1 is a uniform rank among the N - 1 members other than i, r2 among the
  N - 2 members other than i and r1, r3 among the N - 3 others (:func:`donor_indices`).
* ``U_ij < CR`` (the paper writes ``randb(j) <= CR`` with randb in [0, 1]): with U on the 2**-23
  grid of :func:`jiwoa.ops.random.uniform_from_bits`, a coordinate comes from the mutant with
  probability CR exactly (for CR on the grid), CR = 0 gives the mutant's coordinate j_rand
  only and CR = 1 the whole mutant.
* Box handling (the paper has none): a trial coordinate outside the box is put halfway between
  the violated bound and the target's coordinate, ``(lower_j + x_ij) / 2`` or ``(upper_j +
  x_ij) / 2`` (the rule of JADE and SHADE; Zhang & Sanderson 2009, Tanabe & Fukunaga 2013).
  It keeps the trial inside the box without piling members on the faces, as clipping would,
  and lets them approach a face geometrically when the optimum lies on it
  (:func:`midpoint_repair`).
* NaN fitness is +inf (``Problem.evaluate``): a trial at +inf replaces a target at +inf
  (``<=``), and never a finite one.

Budget: init evaluates the N members of the common uniform population; each step evaluates
exactly the N trials, so ``num_evals = N (T + 1)``.

This module also holds the pieces SHADE (:mod:`jiwoa.algorithms.shade`) reuses: the index
helpers, the crossover, the repair, and :class:`CheckedSpec` (an AlgorithmSpec whose ``make``
also checks the static config, e.g. N >= 4, before anything is traced or compiled).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp

from jiwoa.algorithms._spec import AlgorithmSpec, Range
from jiwoa.core import Optimizer
from jiwoa.ops import population as pop_ops
from jiwoa.ops.random import index_from_bits, threefry_words, uniform_from_bits

__all__ = ["Config", "Params", "State", "StepInfo", "Draws", "init", "step", "draw",
           "donor_indices", "mutant", "binomial_crossover", "midpoint_repair", "skip_excluded",
           "index_below", "split_words", "mean_finite", "CheckedSpec", "check_config", "SPEC",
           "make"]

MIN_POPULATION = 4  # DE/rand/1 needs the target and three other distinct members


# ----------------------------------------------------------------------------------------------
# Types


class Config(NamedTuple):
    """Static settings of DE (hashable; changing one recompiles).

    Attributes:
      population_size: number of members N (>= 4).
      num_steps: number of generations T.
    """

    population_size: int = 30
    num_steps: int = 500


class Params(NamedTuple):
    """Dynamic numbers of DE (a new value never recompiles).

    Attributes:
      F: the differential weight, in (0, 2] (Storn & Price 1997: F in [0, 2]; F = 0 would
        make the mutant a copy of x_r1). Default 0.5.
      CR: the crossover rate, in [0, 1]. Default 0.9.
    """

    F: float = 0.5
    CR: float = 0.9


class State(NamedTuple):
    positions: jax.Array  # [N, D] the population, always inside the box
    fitness: jax.Array  # [N], of positions, NaN mapped to +inf
    best_position: jax.Array  # [D], best point found so far
    best_fitness: jax.Array  # []
    num_evals: jax.Array  # [] int32
    iteration: jax.Array  # [] int32, the next step index t


class StepInfo(NamedTuple):
    """Per-step record (stacked over steps by ``run``)."""

    best_fitness: jax.Array  # best-so-far after the step
    mean_fitness: jax.Array  # mean of the finite fitness values of the population after selection
    success_rate: jax.Array  # fraction of trials strictly better than their targets


class Draws(NamedTuple):
    """The random numbers of one DE step (raw words for the index draws, so that a NumPy
    oracle can map them itself)."""

    donor_words: jax.Array  # [N, 3] uint32: the ranks of r1, r2, r3 (see donor_indices)
    j_rand_words: jax.Array  # [N] uint32: j_rand = index_from_bits(word, 32, D)
    crossover: jax.Array  # [N, D] U[0, 1) on the 2**-23 grid


# ----------------------------------------------------------------------------------------------
# Static checks and the spec


def check_config(config: Any) -> None:
    """Raise ValueError unless ``population_size >= 4`` (r1, r2, r3 and i distinct)."""
    if int(config.population_size) < MIN_POPULATION:
        raise ValueError(
            f"population_size of differential evolution must be >= {MIN_POPULATION} (the target "
            f"and three other distinct members); got {config.population_size!r}")


@dataclasses.dataclass(frozen=True)
class CheckedSpec(AlgorithmSpec):
    """An :class:`AlgorithmSpec` whose ``make`` also runs ``check_config`` on the static
    config it builds (ValueError naming the field, before anything is traced or compiled)."""

    check_config: Callable[[Any], None] | None = None

    def make(self, population_size: int = 30, num_steps: int = 500, **config: Any) -> Optimizer:
        optimizer = super().make(population_size, num_steps, **config)
        if self.check_config is not None:
            self.check_config(optimizer.config)
        return optimizer


# ----------------------------------------------------------------------------------------------
# Random numbers


def split_words(key, counts: Sequence[int]) -> list[jax.Array]:
    """Consecutive blocks of ``counts[k]`` uint32 words from ONE call of
    :func:`jiwoa.ops.random.threefry_words` (both halves of ``ceil(sum / 2)`` hashes: the first
    halves, then the second halves, cut in order)."""
    total = int(sum(counts))
    first, second = threefry_words(key, -(-total // 2))
    words = jnp.concatenate([first, second])[:total]
    out, start = [], 0
    for c in counts:
        out.append(words[start:start + c])
        start += c
    return out


def index_below(word: jax.Array, n: jax.Array) -> jax.Array:
    """``floor(word n / 2**32)``: a uniform index in ``[0, n)`` for a TRACED bound ``n``
    (1 <= n <= 2**16), the multiply-shift of :func:`jiwoa.ops.random.index_from_bits` with
    32-bit fields (relative bias <= n / 2**32), from 16-bit halves (exact in uint32)."""
    word = word.astype(jnp.uint32)
    nn = jnp.asarray(n).astype(jnp.uint32)
    hi = word >> jnp.uint32(16)
    lo = word & jnp.uint32(0xFFFF)
    partial = hi * nn + ((lo * nn) >> jnp.uint32(16))  # < 2**32 because n <= 2**16
    return (partial >> jnp.uint32(16)).astype(jnp.int32)


def skip_excluded(rank: jax.Array, excluded: Sequence[jax.Array]) -> jax.Array:
    """The member of rank ``rank`` among ``0, 1, ...`` once the (distinct) members
    ``excluded`` are taken out: with ``e_1 < e_2 < ...`` sorted, ``v <- v + [v >= e_k]`` in
    increasing k. A uniform rank in ``[0, n - len(excluded))`` gives a uniform member of
    ``{0..n-1}`` minus the excluded ones, in one draw."""
    if len(excluded) == 1:
        ordered = [excluded[0]]
    else:
        stacked = jnp.sort(jnp.stack(list(excluded), axis=-1), axis=-1)
        ordered = [stacked[..., k] for k in range(len(excluded))]
    v = rank
    for e in ordered:
        v = v + (v >= e).astype(v.dtype)
    return v


def draw(key, population_size: int, num_dims: int, dtype) -> Draws:
    """All random numbers of one DE step from ``ceil((N D + 4 N) / 2)`` Threefry hashes
    (:func:`split_words`): N D crossover uniforms, 3 N donor words, N j_rand words."""
    n, d = int(population_size), int(num_dims)
    cross, donors, j_rand = split_words(key, (n * d, 3 * n, n))
    return Draws(donor_words=donors.reshape(n, 3), j_rand_words=j_rand,
                 crossover=uniform_from_bits(cross, dtype).reshape(n, d))


def donor_indices(donor_words: jax.Array, population_size: int):
    """``(r1, r2, r3)``, each [N] int32, mutually distinct and distinct from i = 0..N-1.

    r1 has rank ``floor(w1 (N - 1) / 2**32)`` among the members other than i, r2 rank
    ``floor(w2 (N - 2) / 2**32)`` among those other than i and r1, r3 rank ``floor(w3 (N - 3)
    / 2**32)`` among those other than i, r1 and r2: uniform over the ordered triples.
    """
    n = int(population_size)
    i = jnp.arange(n, dtype=jnp.int32)
    r1 = skip_excluded(index_from_bits(donor_words[:, 0], 32, n - 1), [i])
    r2 = skip_excluded(index_from_bits(donor_words[:, 1], 32, n - 2), [i, r1])
    r3 = skip_excluded(index_from_bits(donor_words[:, 2], 32, n - 3), [i, r1, r2])
    return r1, r2, r3


# ----------------------------------------------------------------------------------------------
# Operators


def mutant(positions: jax.Array, r1: jax.Array, r2: jax.Array, r3: jax.Array, F) -> jax.Array:
    """DE/rand/1 mutant vectors ``v_i = x_r1 + F (x_r2 - x_r3)`` (Storn & Price 1997), [N, D]."""
    return positions[r1] + F * (positions[r2] - positions[r3])


def binomial_crossover(target: jax.Array, donor: jax.Array, crossover: jax.Array,
                       j_rand: jax.Array, CR) -> jax.Array:
    """Binomial crossover (Storn & Price 1997): ``u_ij = v_ij`` where ``U_ij < CR`` or ``j =
    j_rand_i``, else ``x_ij``.

    Args:
      target, donor, crossover: [N, D]; j_rand: [N] int32; CR: a scalar or [N, 1].
    """
    forced = jnp.arange(target.shape[1], dtype=jnp.int32)[None, :] == j_rand[:, None]
    return jnp.where((crossover < CR) | forced, donor, target)


def midpoint_repair(trial: jax.Array, parent: jax.Array, lower: jax.Array,
                    upper: jax.Array) -> jax.Array:
    """A coordinate below ``lower_j`` becomes ``(lower_j + x_ij) / 2``, one above ``upper_j``
    becomes ``(upper_j + x_ij) / 2``, with x the parent (target); others are kept (JADE, Zhang
    & Sanderson 2009; SHADE, Tanabe & Fukunaga 2013). The parent is inside the box, so the
    result is too (the final clip only guards against rounding of huge boxes)."""
    lo, hi = lower[None, :], upper[None, :]
    out = jnp.where(trial < lo, 0.5 * (lo + parent), jnp.where(trial > hi, 0.5 * (hi + parent),
                                                                trial))
    return pop_ops.clip_to_box(out, lower, upper)


def mean_finite(values: jax.Array) -> jax.Array:
    """Mean of the finite entries of ``values`` (0 when none is finite)."""
    finite = jnp.isfinite(values)
    return jnp.sum(jnp.where(finite, values, 0)) / jnp.maximum(
        jnp.sum(finite), 1).astype(values.dtype)


# ----------------------------------------------------------------------------------------------
# init / step


def init(config: Config, key, problem, params: Params) -> State:
    """The common uniform initial population (N evaluations)."""
    check_config(config)
    positions, fitness, i = pop_ops.initial_population(key, config.population_size, problem)
    return State(positions=positions, fitness=fitness, best_position=positions[i],
                 best_fitness=fitness[i],
                 num_evals=jnp.asarray(config.population_size, jnp.int32),
                 iteration=jnp.asarray(0, jnp.int32))


def step(config: Config, key, state: State, problem, params: Params):
    """One generation of DE/rand/1/bin: N trials evaluated, greedy selection."""
    check_config(config)
    n = config.population_size
    x, fx = state.positions, state.fitness
    draws = draw(key, n, problem.num_dims, x.dtype)
    r1, r2, r3 = donor_indices(draws.donor_words, n)
    v = mutant(x, r1, r2, r3, params.F)
    j_rand = index_from_bits(draws.j_rand_words, 32, problem.num_dims)
    u = binomial_crossover(x, v, draws.crossover, j_rand, params.CR)
    u = midpoint_repair(u, x, problem.lower, problem.upper)
    fu = problem.evaluate(u)
    accept = fu <= fx
    positions = jnp.where(accept[:, None], u, x)
    fitness = jnp.where(accept, fu, fx)
    best_position, best_fitness = pop_ops.update_best(u, fu, state.best_position,
                                                      state.best_fitness)
    success = jnp.mean((fu < fx).astype(x.dtype))
    new_state = State(positions=positions, fitness=fitness, best_position=best_position,
                      best_fitness=best_fitness,
                      num_evals=state.num_evals + jnp.int32(n), iteration=state.iteration + 1)
    return new_state, StepInfo(best_fitness=best_fitness, mean_fitness=mean_finite(fitness),
                               success_rate=success)


SPEC = CheckedSpec(
    name="de",
    label="DE",
    config_type=Config,
    params_type=Params,
    init=init,
    step=step,
    choices={},
    ranges={"F": Range(0.0, 2.0, low_open=True, note="the differential weight"),
            "CR": Range(0.0, 1.0, note="the crossover rate")},
    description="differential evolution DE/rand/1/bin (Storn & Price 1997)",
    defaults=("F = 0.5, CR = 0.9 (Storn & Price 1997's rules of thumb); out-of-box "
              "coordinates halfway between the bound and the parent (as in JADE/SHADE)."),
    check_config=check_config,
)
make = SPEC.make
