"""SHADE: success-history based parameter adaptation for differential evolution.

R. Tanabe and A. Fukunaga, "Success-History Based Parameter Adaptation for Differential
Evolution", IEEE Congress on Evolutionary Computation (CEC) 2013, 71-78. SHADE is JADE (Zhang &
Sanderson 2009: current-to-pbest/1/bin with an external archive) whose CR and F are drawn around
entries of two memories of H successful means. Per generation, for each member i of N::

    r_i  uniform in {0 .. H-1}
    CR_i = clip(Normal(M_CR[r_i], 0.1), 0, 1)
    F_i  = min(Cauchy(M_F[r_i], 0.1), 1), redrawn while <= 0
    p_i  uniform in [p_min, 0.2],  p_min = 2 / N
    v_i  = x_i + F_i (x_pbest - x_i) + F_i (x_r1 - x~_r2)         current-to-pbest/1
    u_i  = binomial crossover of x_i and v_i with CR_i and a forced j_rand_i
    x_i <- u_i if f(u_i) <= f(x_i)

x_pbest is a uniform member of the round(N p_i) best of the population (at least 2), x_r1 a
uniform member other than i, x~_r2 a uniform member of the population united with the archive A,
other than i and r1. When f(u_i) < f(x_i) (strictly), x_i enters A, and CR_i, F_i and
``Delta_i = |f(x_i) - f(u_i)|`` are recorded. At the end of the generation, if any trial
succeeded, memory slot k (cycling 0 .. H-1) is overwritten::

    M_CR[k] = sum_i w_i CR_i,     M_F[k] = sum_i w_i F_i^2 / sum_i w_i F_i,   w_i ∝ Delta_i

(the weighted arithmetic and weighted Lehmer means of the paper), and k advances.
The memories start at 0.5. |A| <= N: when the archive overflows, randomly chosen members are
deleted until N remain (the paper, after JADE).

Readings fixed here:

* N >= 4, and H = N unless ``Config.memory_size`` says otherwise: the paper's experiments
  use N = H = 100 (``make`` defaults to N = 30, like every jiwoa algorithm; the memory then has
  30 entries). L-SHADE (Tanabe & Fukunaga 2014) uses H = 6; pass ``memory_size=6`` for that.
* p_i is drawn per individual in [2/N, 0.2] as in the paper (``Params.p_max`` = 0.2; for N < 10,
  where 2/N > 0.2, p_i = 2/N). The number of pbest candidates is ``max(2, floor(N p_i +
  1/2))``, at most N.
* F: up to ``F_ATTEMPTS`` = 4 Cauchy draws (the first and 3 redraws), the first positive one
  kept; if all four are <= 0 (probability P(F <= 0)^4: 2e-5 at M_F = 0.5, 0.004 at M_F = 0.1),
  F is drawn from the Cauchy(M_F[r], 0.1) distribution conditioned on F > 0 by inversion of its
  distribution function (:func:`cauchy_f`). That conditional law is exactly the law of the
  value an unbounded "redraw while <= 0" loop would return, so the fixed number of redraws
  changes nothing in distribution; F is then truncated at 1 as in the paper.
* CR: ``Normal(M_CR, 0.1)`` by inversion (``ndtri`` of a uniform in (0, 1)), clipped to [0, 1]
  (the paper's "truncated to [0, 1]"); crossover takes the mutant's coordinate where ``U_ij <
  CR_i`` (as in :mod:`jiwoa.algorithms.de`).
* The mutant is computed as ``x_i + F_i ((x_pbest - x_i) + (x_r1 - x~_r2))``: one product, so
  the compiler has no choice of fused multiply-add to make, and a trial's numbers are the same
  in every program that computes them (the scan, ask/tell, any batch size).
* Bounds: a trial coordinate outside the box becomes ``(x_ij + bound_j) / 2`` with x_i the
  parent (the paper's rule, after JADE; :func:`jiwoa.algorithms.de.midpoint_repair`).
* Archive, fixed-size: an [N, D] array whose first ``archive_size`` rows are the members, in
  the order they entered. The parents replaced this generation are appended in index order;
  if that gives more than N, every candidate (old member or new parent) holds a random 32-bit
  key and the ones with the largest keys are deleted (ties: the later one) until N remain: a
  uniformly random deletion, as the paper's. The survivors keep their order.
* Weights: ``w_i = Delta_i / sum Delta``. A success from a target at +inf (a NaN region) has
  Delta = inf: then the infinite Deltas share the weight equally and finite ones get none (the
  limit of the formula); if every Delta underflows to 0, the successes weigh equally.
* The paper's M_CR "terminal value" is L-SHADE's (2014), not SHADE's, and is not used.

Optional: L-SHADE's linear population size reduction (``Config.population_reduction = True``;
off by default). R. Tanabe and A. Fukunaga, "Improving the Search Performance of SHADE Using
Linear Population Size Reduction", CEC 2014: after each generation the population shrinks to
``round(N + (4 - N) NFE / MAX_NFE)`` members by deleting the worst (ties: the later row), and the
archive's capacity follows the population size. Under jiwoa's fixed arrays the population is the
first ``State.active_size`` rows (the survivors keep their order; the deleted rows follow and
are never used again). Honest limits of this form:

* the framework evaluates N points per step, so the masked rows' trials ARE evaluated (and
  ignored: they neither enter the population nor the best-so-far): the run costs N (T + 1)
  evaluations like plain SHADE, where L-SHADE would stop its evaluation count growing with the
  population. NFE in the schedule is jiwoa's count (N per step), so the population reaches 4
  after the last step: the schedule is linear in the steps, not in L-SHADE's evaluations;
* only the reduction is L-SHADE's: SHADE's archive rate 1 (L-SHADE: 2.6), H, p, the arithmetic
  mean of CR and no terminal value are kept; pass ``memory_size=6`` for L-SHADE's H;
* the schedule is computed in float32 (a size exactly halfway between two integers may round
  either way).

Budget: init evaluates the N members of the common uniform population; each step evaluates
exactly the N trials, so ``num_evals = N (T + 1)``.

Longer than 450 lines: the readings above, the fixed-size archive, the success-history
memories and the optional population reduction belong to one algorithm and are read together.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.special import ndtri

from jiwoa.algorithms._spec import Range
from jiwoa.algorithms.de import (MIN_POPULATION, CheckedSpec, binomial_crossover, index_below,
                                 mean_finite, midpoint_repair, skip_excluded, split_words)
from jiwoa.keys import is_int
from jiwoa.ops import population as pop_ops
from jiwoa.ops.random import index_from_bits, uniform_from_bits

__all__ = ["Config", "Params", "State", "StepInfo", "Draws", "init", "step", "draw", "cauchy_f",
           "normal_cr", "pbest_counts", "archive_update", "memory_update", "memory_size",
           "check_config", "reduced_size", "F_ATTEMPTS", "SPEC", "make"]

F_ATTEMPTS = 4  # Cauchy draws of F per member and step before the exact conditional fallback


# ----------------------------------------------------------------------------------------------
# Types


class Config(NamedTuple):
    """Static settings of SHADE (hashable; changing one recompiles).

    Attributes:
      population_size: number of members N (>= 4); also the archive's capacity.
      num_steps: number of generations T.
      memory_size: H, the number of entries of M_CR and M_F; None (default) gives H = N (the
        paper's N = H = 100). L-SHADE's setting is 6.
      population_reduction: L-SHADE's linear population size reduction from N to 4 over the
        run (Tanabe & Fukunaga 2014), under a mask (see the module docstring); off by default.
    """

    population_size: int = 30
    num_steps: int = 500
    memory_size: int | None = None
    population_reduction: bool = False


class Params(NamedTuple):
    """Dynamic numbers of SHADE (a new value never recompiles). Defaults: the paper's.

    Attributes:
      p_max: p_i is uniform in [2/N, p_max]; 0.2, in (0, 1].
      scale_f: scale of the Cauchy distribution of F_i; 0.1, > 0.
      scale_cr: standard deviation of the normal distribution of CR_i; 0.1, >= 0.
      memory_f_init: initial value of every M_F entry; 0.5, in (0, 1].
      memory_cr_init: initial value of every M_CR entry; 0.5, in [0, 1].
    """

    p_max: float = 0.2
    scale_f: float = 0.1
    scale_cr: float = 0.1
    memory_f_init: float = 0.5
    memory_cr_init: float = 0.5


class State(NamedTuple):
    positions: jax.Array  # [N, D] the population, always inside the box
    fitness: jax.Array  # [N], of positions, NaN mapped to +inf
    archive: jax.Array  # [N, D]: rows 0 .. archive_size-1 are the archive, in entry order
    archive_size: jax.Array  # [] int32 in [0, N]
    memory_f: jax.Array  # [H] M_F
    memory_cr: jax.Array  # [H] M_CR
    memory_index: jax.Array  # [] int32: the slot k the next successful generation overwrites
    active_size: jax.Array  # [] int32: rows 0 .. active_size-1 are the population (N unless
    #                         population_reduction)
    best_position: jax.Array  # [D], best point found so far
    best_fitness: jax.Array  # []
    num_evals: jax.Array  # [] int32
    iteration: jax.Array  # [] int32, the next step index t


class StepInfo(NamedTuple):
    """Per-step record (stacked over steps by ``run``)."""

    best_fitness: jax.Array  # best-so-far after the step
    mean_fitness: jax.Array  # mean of the finite fitness values after selection
    success_rate: jax.Array  # fraction of trials strictly better than their targets
    mean_f: jax.Array  # mean of the F_i used in the step
    mean_cr: jax.Array  # mean of the CR_i used in the step
    archive_size: jax.Array  # int32, after the step
    active_size: jax.Array  # int32, the population size after the step (N unless reduced)


class Draws(NamedTuple):
    """The random numbers of one SHADE step (raw words for the index draws)."""

    memory_words: jax.Array  # [N] uint32: r_i = index_from_bits(word, 32, H)
    cr_unit: jax.Array  # [N] U[0, 1): CR_i's normal deviate is ndtri(cr_unit + 2**-24)
    f_units: jax.Array  # [N, F_ATTEMPTS] U[0, 1): Cauchy deviates tan(pi (u + 2**-24 - 1/2))
    f_fallback: jax.Array  # [N] U[0, 1): the conditional draw when every attempt is <= 0
    p_unit: jax.Array  # [N] U[0, 1): p_i = p_min + p_unit (p_max - p_min)
    pbest_words: jax.Array  # [N] uint32: rank of x_pbest among the best count_i
    r1_words: jax.Array  # [N] uint32: rank of r1 among the N - 1 members other than i
    r2_words: jax.Array  # [N] uint32: rank of r2 among the N + |A| - 2 others than i, r1
    j_rand_words: jax.Array  # [N] uint32: j_rand = index_from_bits(word, 32, D)
    crossover: jax.Array  # [N, D] U[0, 1)
    archive_keys: jax.Array  # [2 N] uint32: deletion keys of the archive's N slots, then of
    #                          the N parents (larger key: deleted first)


# ----------------------------------------------------------------------------------------------
# Static checks


def memory_size(config: Config) -> int:
    """H: ``config.memory_size``, or N when it is None."""
    return int(config.population_size if config.memory_size is None else config.memory_size)


def check_config(config: Config) -> None:
    """Raise ValueError unless N >= 4 and the memory size H is an integer >= 1."""
    if int(config.population_size) < MIN_POPULATION:
        raise ValueError(
            f"population_size of SHADE must be >= {MIN_POPULATION} (the target, r1, r2 and at "
            f"least two pbest candidates); got {config.population_size!r}")
    h = config.memory_size
    if h is not None and (not is_int(h) or not 1 <= int(h) <= 65536):
        raise ValueError(f"memory_size of SHADE must be None (H = N) or an integer in [1, 65536]"
                         f"; got {h!r}")


# ----------------------------------------------------------------------------------------------
# Random numbers and parameter draws


def draw(key, population_size: int, num_dims: int, dtype) -> Draws:
    """All random numbers of one step from ONE block of Threefry words
    (:func:`jiwoa.algorithms.de.split_words`): ``N (D + F_ATTEMPTS + 10)`` words."""
    n, d, k = int(population_size), int(num_dims), F_ATTEMPTS
    (mem, cr, f, fb, p, pb, r1, r2, jr, cross, keys) = split_words(
        key, (n, n, n * k, n, n, n, n, n, n, n * d, 2 * n))
    u = lambda w: uniform_from_bits(w, dtype)  # noqa: E731
    return Draws(memory_words=mem, cr_unit=u(cr), f_units=u(f).reshape(n, k),
                 f_fallback=u(fb), p_unit=u(p), pbest_words=pb, r1_words=r1, r2_words=r2,
                 j_rand_words=jr, crossover=u(cross).reshape(n, d), archive_keys=keys)


def normal_cr(location: jax.Array, scale, unit: jax.Array) -> jax.Array:
    """``clip(location + scale Phi^-1(unit + 2**-24), 0, 1)``: CR_i ~ Normal(M_CR[r_i], 0.1)
    truncated to [0, 1] (Tanabe & Fukunaga 2013); ``unit + 2**-24`` lies in (0, 1)."""
    z = ndtri(unit + jnp.asarray(2.0**-24, unit.dtype))
    return jnp.clip(location + scale * z, 0.0, 1.0)


def cauchy_f(location: jax.Array, scale, units: jax.Array, fallback: jax.Array) -> jax.Array:
    """F_i ~ Cauchy(location_i, scale) redrawn while <= 0, then truncated at 1 (Tanabe &
    Fukunaga 2013), in a fixed number of draws.

    Attempt k is ``location + scale tan(pi (units[:, k] + 2**-24 - 1/2))`` (the offset
    centres the 2**-23 grid in (0, 1), so no attempt sits on the pole); the first positive
    attempt is kept. If none is positive, F is the Cauchy conditioned on F > 0, by inversion: with
    ``theta_0 = -atan(location / scale)`` (where the distribution function is at F = 0) and
    ``delta = (pi/2 - theta_0) w``, ``w = 1 - fallback`` in (0, 1],
    ``F = location + scale tan(theta_0 + delta) = scale sin(delta) / (cos(theta_0 + delta)
    cos(theta_0))``, the second form free of the cancellation of the first (and > 0).

    Args:
      location: [N] M_F[r_i] (> 0); scale: > 0; units: [N, K]; fallback: [N].
    Returns:
      [N] F_i in (0, 1].
    """
    loc = location[:, None]
    attempts = loc + scale * jnp.tan(jnp.pi * (units + jnp.asarray(2.0**-24, units.dtype)
                                              - 0.5))
    positive = attempts > 0
    first = jnp.argmax(positive, axis=1)
    chosen = jnp.take_along_axis(attempts, first[:, None], axis=1)[:, 0]
    theta0 = -jnp.arctan(location / scale)
    delta = (0.5 * jnp.pi - theta0) * (1.0 - fallback)
    cos_end = jnp.cos(theta0 + delta)
    conditional = jnp.where(cos_end > 0,
                            scale * jnp.sin(delta) / (jnp.where(cos_end > 0, cos_end, 1.0)
                                                      * jnp.cos(theta0)),
                            1.0)
    f = jnp.where(jnp.any(positive, axis=1), chosen, conditional)
    return jnp.minimum(f, 1.0)


def pbest_counts(p_unit: jax.Array, p_max, population_size) -> jax.Array:
    """The number of pbest candidates of each member, int32 [N]: ``p_i = p_min + p_unit
    (max(p_max, p_min) - p_min)`` with ``p_min = 2 / n``, then ``clip(floor(n p_i + 1/2), 2,
    n)`` (the round(n p_i) best, Tanabe & Fukunaga 2013); ``population_size`` n may be traced
    (the active members under population reduction)."""
    n = jnp.asarray(population_size).astype(p_unit.dtype)
    p_min = 2.0 / n
    p = p_min + p_unit * (jnp.maximum(p_max, p_min) - p_min)
    return jnp.clip(jnp.floor(n * p + 0.5), 2, n).astype(jnp.int32)


# ----------------------------------------------------------------------------------------------
# Archive and memories


def archive_update(archive: jax.Array, archive_size: jax.Array, parents: jax.Array,
                   success: jax.Array, keys: jax.Array, capacity=None):
    """The archive after appending the replaced ``parents`` (rows where ``success``).

    Candidates are the archive's N slots (the first ``archive_size`` valid) then the N
    parents; if more than ``capacity`` (default N; may be traced, <= N) are valid, the valid
    ones with the ``capacity`` smallest ``(key, position)`` stay (a uniform random deletion of
    the rest); the survivors are packed at the front in candidate order. Returns ``(archive
    [N, D], archive_size [] int32)``.
    """
    n = archive.shape[0]
    capacity = n if capacity is None else capacity
    candidates = jnp.concatenate([archive, parents])
    valid = jnp.concatenate([jnp.arange(n, dtype=jnp.int32) < archive_size, success])
    where = jnp.arange(2 * n, dtype=jnp.int32)
    # rank of each candidate in the order (invalid last, key, position)
    _, _, by_key = jax.lax.sort((jnp.logical_not(valid).astype(jnp.uint32),
                                 keys.astype(jnp.uint32), where), num_keys=3)
    rank = jnp.zeros(2 * n, jnp.int32).at[by_key].set(where)
    kept = valid & (rank < capacity)
    # kept candidates first, in candidate order
    _, packed = jax.lax.sort((jnp.logical_not(kept).astype(jnp.int32), where), num_keys=2)
    new_size = jnp.minimum(jnp.sum(valid, dtype=jnp.int32), capacity).astype(jnp.int32)
    return candidates[packed[:n]], new_size


def memory_update(memory_f: jax.Array, memory_cr: jax.Array, memory_index: jax.Array,
                  success: jax.Array, f: jax.Array, cr: jax.Array, improvement: jax.Array):
    """Overwrite slot ``memory_index`` with the weighted Lehmer mean of the successful F and the
    weighted arithmetic mean of the successful CR (Tanabe & Fukunaga 2013), weights
    proportional to the improvements, and advance the slot; nothing changes when no trial
    succeeded. Returns ``(memory_f, memory_cr, memory_index)``."""
    h = memory_f.shape[0]
    dtype = memory_f.dtype
    delta = jnp.where(success, improvement, 0.0)
    infinite = success & jnp.isinf(delta)
    largest = jnp.max(jnp.where(infinite, 0.0, delta))
    w = jnp.where(jnp.any(infinite), infinite.astype(dtype),
                  delta / jnp.where(largest > 0, largest, 1.0))
    # fixed-order sums (pop_ops.ordered_sum): a trial's memories do not depend on its batch
    total = pop_ops.ordered_sum
    w = jnp.where(total(w) > 0, w, success.astype(dtype))
    w = w / jnp.maximum(total(w), jnp.asarray(1e-30, dtype))
    mean_cr = total(w * cr)
    mean_f = total(w * f * f) / jnp.maximum(total(w * f), jnp.finfo(dtype).tiny)
    any_success = jnp.any(success)
    new_f = jnp.where(any_success, memory_f.at[memory_index].set(mean_f), memory_f)
    new_cr = jnp.where(any_success, memory_cr.at[memory_index].set(mean_cr), memory_cr)
    new_index = jnp.where(any_success, (memory_index + 1) % h, memory_index)
    return new_f, new_cr, new_index.astype(jnp.int32)


# ----------------------------------------------------------------------------------------------
# init / step


def init(config: Config, key, problem, params: Params) -> State:
    """The common uniform initial population (N evaluations), an empty archive, memories at
    ``memory_f_init`` and ``memory_cr_init``."""
    check_config(config)
    n, h = config.population_size, memory_size(config)
    positions, fitness, i = pop_ops.initial_population(key, n, problem)
    dtype = positions.dtype
    return State(positions=positions, fitness=fitness, archive=jnp.zeros_like(positions),
                 archive_size=jnp.asarray(0, jnp.int32),
                 memory_f=jnp.full((h,), params.memory_f_init, dtype),
                 memory_cr=jnp.full((h,), params.memory_cr_init, dtype),
                 memory_index=jnp.asarray(0, jnp.int32),
                 active_size=jnp.asarray(n, jnp.int32), best_position=positions[i],
                 best_fitness=fitness[i], num_evals=jnp.asarray(n, jnp.int32),
                 iteration=jnp.asarray(0, jnp.int32))


def reduced_size(config: Config, num_evals: jax.Array) -> jax.Array:
    """L-SHADE's linear population size reduction (Tanabe & Fukunaga 2014),
    ``round(N + (N_min - N) NFE / MAX_NFE)`` with N_min = 4, ``MAX_NFE = N (T + 1)`` and NFE
    jiwoa's evaluation count (which counts the masked members: N per step). int32."""
    n, total = config.population_size, config.population_size * (config.num_steps + 1)
    frac = num_evals.astype(jnp.float32) / jnp.float32(total)
    size = jnp.floor(n + (MIN_POPULATION - n) * frac + 0.5).astype(jnp.int32)
    return jnp.clip(size, MIN_POPULATION, n)


def step(config: Config, key, state: State, problem, params: Params):
    """One SHADE generation: N trials evaluated, greedy selection, archive and memory update;
    with ``population_reduction``, the worst members are then masked out (L-SHADE)."""
    check_config(config)
    n, h, d = config.population_size, memory_size(config), problem.num_dims
    x, fx = state.positions, state.fitness
    dtype = x.dtype
    m = state.active_size  # the first m rows are the population (m = N without reduction)
    i = jnp.arange(n, dtype=jnp.int32)
    active = i < m
    draws = draw(key, n, d, dtype)
    r = index_from_bits(draws.memory_words, 32, h)
    cr = normal_cr(state.memory_cr[r], params.scale_cr, draws.cr_unit)
    f = cauchy_f(state.memory_f[r], params.scale_f, draws.f_units, draws.f_fallback)
    # donors: pbest among the count_i best, r1 != i, r2 in P u A other than i and r1
    order = jnp.argsort(jnp.where(active, fx, jnp.inf), stable=True)
    pbest = order[index_below(draws.pbest_words, pbest_counts(draws.p_unit, params.p_max, m))]
    r1 = skip_excluded(index_below(draws.r1_words, m - 1), [i])
    r2 = skip_excluded(index_below(draws.r2_words, m + state.archive_size - 2), [i, r1])
    r2 = jnp.where(r2 < m, r2, r2 + (n - m))  # ranks >= m are archive rows (after N rows)
    union = jnp.concatenate([x, state.archive])
    fcol = f[:, None]
    v = x + fcol * ((x[pbest] - x) + (x[r1] - union[r2]))  # one product: no fma to choose
    j_rand = index_from_bits(draws.j_rand_words, 32, d)
    u = binomial_crossover(x, v, draws.crossover, j_rand, cr[:, None])
    u = midpoint_repair(u, x, problem.lower, problem.upper)
    fu = problem.evaluate(u)  # all N rows: a masked row's trial is evaluated, then ignored
    fu_active = jnp.where(active, fu, jnp.inf)
    accept = active & (fu <= fx)
    success = active & (fu < fx)
    num_evals = state.num_evals + jnp.int32(n)
    next_size = reduced_size(config, num_evals) if config.population_reduction else m
    archive, archive_size = archive_update(state.archive, state.archive_size, x, success,
                                           draws.archive_keys, capacity=next_size)
    memory_f, memory_cr, memory_index = memory_update(
        state.memory_f, state.memory_cr, state.memory_index, success, f, cr,
        jnp.where(success, fx - fu, 0.0))
    positions = jnp.where(accept[:, None], u, x)
    fitness = jnp.where(accept, fu, fx)
    if config.population_reduction:
        positions, fitness = _drop_worst(positions, fitness, m, next_size)
    best_position, best_fitness = pop_ops.update_best(u, fu_active, state.best_position,
                                                      state.best_fitness)
    new_state = State(positions=positions, fitness=fitness, archive=archive,
                      archive_size=archive_size, memory_f=memory_f, memory_cr=memory_cr,
                      memory_index=memory_index, active_size=jnp.asarray(next_size, jnp.int32),
                      best_position=best_position, best_fitness=best_fitness,
                      num_evals=num_evals, iteration=state.iteration + 1)
    m_float = m.astype(dtype)
    info = StepInfo(best_fitness=best_fitness,
                    mean_fitness=mean_finite(jnp.where(i < next_size, fitness, jnp.inf)),
                    success_rate=jnp.sum(success.astype(dtype)) / m_float,
                    mean_f=jnp.sum(jnp.where(active, f, 0.0)) / m_float,
                    mean_cr=jnp.sum(jnp.where(active, cr, 0.0)) / m_float,
                    archive_size=archive_size, active_size=new_state.active_size)
    return new_state, info


def _drop_worst(positions: jax.Array, fitness: jax.Array, size: jax.Array, next_size):
    """Keep the ``next_size`` best of the first ``size`` rows (ties: the earlier row), packed
    at the front in their row order; the dropped and masked rows follow (L-SHADE deletes the
    worst members)."""
    n = fitness.shape[0]
    where = jnp.arange(n, dtype=jnp.int32)
    masked = where >= size
    _, _, by_fitness = jax.lax.sort((masked.astype(jnp.int32), fitness, where), num_keys=3)
    rank = jnp.zeros(n, jnp.int32).at[by_fitness].set(where)
    kept = rank < next_size
    _, packed = jax.lax.sort((jnp.logical_not(kept).astype(jnp.int32), where), num_keys=2)
    return positions[packed], fitness[packed]


SPEC = CheckedSpec(
    name="shade",
    label="SHADE",
    config_type=Config,
    params_type=Params,
    init=init,
    step=step,
    choices={"population_reduction": (False, True)},
    ranges={"p_max": Range(0.0, 1.0, low_open=True, note="p_i is uniform in [2/N, p_max]"),
            "scale_f": Range(0.0, low_open=True, note="the Cauchy scale of F"),
            "scale_cr": Range(0.0, note="the normal deviation of CR"),
            "memory_f_init": Range(0.0, 1.0, low_open=True),
            "memory_cr_init": Range(0.0, 1.0)},
    description="SHADE: success-history adaptive DE, current-to-pbest/1 (Tanabe & Fukunaga 2013)",
    defaults=("p in [2/N, 0.2], Cauchy/normal scales 0.1, memories start at 0.5, |A| = N, "
              "H = N (Tanabe & Fukunaga 2013)."),
    check_config=check_config,
)
make = SPEC.make
