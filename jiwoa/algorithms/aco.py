"""ACO_R: ant colony optimisation for continuous domains (Socha & Dorigo 2008).

K. Socha and M. Dorigo, "Ant colony optimization for continuous domains", European Journal of
Operational Research 185 (2008) 1155-1173 ("ACO_R"). The pheromone is a solution
archive of k solutions sorted by fitness; each ant builds a solution by picking one archive
member as its guide and sampling every coordinate from a Gaussian centred on the guide:

* rank weights (the weight of the l-th best archive solution, rank l = 1 the best)::

      w_l = 1 / (q k sqrt(2 pi)) * exp(-(l - 1)^2 / (2 q^2 k^2))

  and guide l is chosen with probability p_l = w_l / sum_r w_r;
* coordinate i of the new solution ~ N(s_l^i, sigma_l^i) with the kernel's standard
  deviation (the average distance from the guide to the other archive solutions)::

      sigma_l^i = xi * sum_{e=1..k} |s_e^i - s_l^i| / (k - 1);

* the archive keeps the best k of the k old and m new solutions (the m new solutions are
  added and the m worst removed: the pheromone update of ACO_R).

Settings fixed here:

* k = N (``population_size``): the archive is the population; init evaluates the N uniform
  points that become the first archive, and every step evaluates exactly N new solutions.
  Total: N (T + 1) evaluations, as for every algorithm of the comparison. By default
  (``ants_per_step=0``) the N solutions of a step are m = N ants of one iteration. Socha &
  Dorigo use k = 50 and m = 2 ants per iteration (the archive is updated after every 2
  solutions); ``ants_per_step=2`` gives that at the same budget: one step is N / 2
  iterations of 2 ants (a ``lax.scan`` inside the step), each sampling from the archive
  left by the previous one. Implemented inside the step rather than as N/2 times more
  steps so that ``num_steps``, ``num_evals`` per step and the curves keep their meaning
  across algorithms. The random numbers are the same block as for m = N (N guide uniforms
  and N x D normals per step), split into N / m consecutive rows of m ants.
  Measured (20 trials x 500 steps, N = 30, q = 0.1, xi = 0.85, float64, seed 0; median
  final error f - f*), m = N = 30 / m = 2: F1 (sphere, 30-D) 5.2e-9 / 9.9e-15, F6
  (Griewank, 30-D) 2.8e-8 / 7.4e-3, F9 (Shekel-10, 4-D) 7.47 / 5.10; run time about 2x for
  m = 2 (30 sequential archive updates of 2 points per step instead of one of 30). Neither
  is better everywhere: m = 2 updates the archive greedily after every pair, which helps the
  unimodal F1 and F9 but converges prematurely on the multimodal F6. The default stays
  m = N, the setting the other parameters (q = 0.1, see Params) were chosen for.
* Each ant picks its own guide (Socha & Dorigo's ants pick a guide per solution, which is the
  same thing) and all N ants of a step sample from the same archive, synchronously.
* Coordinates are sampled independently, in the original axes (Socha & Dorigo also describe a
  rotation of the coordinate system for correlated variables, an O(k D^2) Gram-Schmidt step
  per ant: left out).
* A coordinate sampled outside the box is clipped onto its face (a deviation: the paper does
  not treat bounds; resampling would need a data-dependent number of draws).
* ``state.positions`` is the archive. After every step it is sorted by fitness (best first);
  after ``init`` it is the uniform initial population in the order drawn (so every algorithm
  starts from the same array), and the step ranks it by its k fitness values.

Random numbers: one block of Threefry words per step (``_draw``): N x D normals by inversion of
23-bit uniforms and one 23-bit uniform per ant for its guide.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jiwoa.algorithms._spec import AlgorithmSpec, Range
from jiwoa.ops import population as pop_ops
from jiwoa.ops.random import materialize, threefry_words, uniform_from_bits
from jiwoa.ops.sorting import sum_abs_deviation_sorted

__all__ = ["Config", "Params", "State", "StepInfo", "init", "step", "SPEC",
           "make", "rank_weights", "guide_probabilities", "select_guides", "sample_solutions",
           "update_archive", "stable_ranks", "stable_order", "ants_per_iteration"]


class Config(NamedTuple):
    """Static settings.

    Attributes:
      population_size: archive size k = N; also the evaluations per step.
      num_steps: number of steps T.
      ants_per_step: ants m of one ACO_R iteration (archive update). 0 (default) means
        m = N, one iteration per step. Any m dividing N runs N / m iterations of m ants
        within one step (m = 2 is Socha & Dorigo's setting): every step still evaluates N
        solutions, so runs of the same ``num_steps`` have the same budget and their curves
        line up with the other algorithms' (see the module docstring).
    """

    population_size: int = 30
    num_steps: int = 500
    ants_per_step: int = 0


class Params(NamedTuple):
    """Dynamic numbers of ACO_R.

    Attributes:
      q: locality of the search, q > 0 (in the rank weight w_l). Small q concentrates the
        guides on the best archive members. Socha & Dorigo (2008) use q = 1e-4 with k = 50
        and two ants on their unimodal test functions; with k = 30 a q of 1e-4 puts all the
        weight on the best solution (w_2 / w_1 = exp(-1 / (2 q^2 k^2)) = 0 in floating
        point), turning ACO_R into a single-point Gaussian search that collapses early. The
        default 0.1 spreads the guides over about the best q k = 3 ranks (the standard
        deviation of the rank weight, in ranks). Median final best over 20 trials (500 steps,
        N = 30, float64, seed 0) for q = 1e-4 / 0.05 / 0.1 / 0.2: F1 57 / 1.5e-12 / 5.2e-9 /
        2.1e-5, F4 166 / 69 / 130 / 230, F5 12 / 1.3 / 2.0e-5 / 1.7e-3, F6 1.3 / 0.011 /
        2.8e-8 / 1.1e-4, F7 3.5 / 3.0 / 1.5 / 1.0. No value is best everywhere; 0.1 is best on
        F5 and F6 and second on F1, F4 and F7.
      xi: speed of convergence, xi > 0 (in sigma); 0.85 as in Socha & Dorigo (2008).
    """

    q: float = 0.1
    xi: float = 0.85


class State(NamedTuple):
    positions: jax.Array  # [k, D] the solution archive (sorted by fitness after a step)
    fitness: jax.Array  # [k] fitness of the archive, NaN mapped to +inf
    best_position: jax.Array  # [D]
    best_fitness: jax.Array  # []
    num_evals: jax.Array  # [] int32
    iteration: jax.Array  # [] int32, next step index t


class StepInfo(NamedTuple):
    best_fitness: jax.Array  # best-so-far after the step
    mean_fitness: jax.Array  # mean of the finite fitness values of the N new solutions
    mean_sigma: jax.Array  # mean sampling sigma of the step, relative to the box width


# ----------------------------------------------------------------------------------------------
# The deterministic rules (random numbers are arguments)


def rank_weights(k: int, q, dtype) -> jax.Array:
    """``w_l`` of rank ``l = 1..k`` (Socha & Dorigo 2008), as array ``[k]``.

    ``w_l = exp(-(l - 1)^2 / (2 q^2 k^2)) / (q k sqrt(2 pi))``: a Gaussian of the rank with
    mean 1 and standard deviation q k.
    """
    q = jnp.asarray(q, dtype)
    rank = jnp.arange(k, dtype=dtype)  # l - 1
    qk = q * k
    return jnp.exp(-(rank * rank) / (2.0 * qk * qk)) / (qk * math.sqrt(2.0 * math.pi))


def guide_probabilities(k: int, q, dtype) -> jax.Array:
    """``p_l = w_l / sum_r w_r`` (Socha & Dorigo 2008: probability of choosing guide l)."""
    w = rank_weights(k, q, dtype)
    return w / jnp.sum(w)


def select_guides(probabilities: jax.Array, u: jax.Array) -> jax.Array:
    """Inverse-CDF choice of a guide rank in ``[0, k)`` for each uniform ``u`` in ``[0, 1)``.

    Rank ``l`` is the first with ``u * total < cdf_l`` (``total`` = the last cdf entry, so a
    rounding shortfall of the cdf below 1 cannot select past the end); ranks of zero weight
    are never chosen.

    The rank is the count ``#{l : cdf_l <= u * total}``: one ``[m, k]`` comparison while
    ``m k`` is at most ``_DENSE_GUIDE_MAX_ENTRIES``. Above that the same count is a binary search
    (``searchsorted``) in a sorted copy of the cdf. The copy is needed because XLA computes a
    cumulative sum by a parallel prefix scan, which need not be monotone to the last ulp
    (k = 4,096 with q = 0.1 gives a cdf that decreases somewhere in its flat tail), and a search
    in the cdf itself would then not count the same entries.
    """
    cdf = jnp.cumsum(probabilities)
    target = u * cdf[-1]
    k = probabilities.shape[0]
    if k * target.shape[0] <= _DENSE_GUIDE_MAX_ENTRIES:
        rank = jnp.sum(cdf[None, :] <= target[:, None], axis=1, dtype=jnp.int32)
    else:
        rank = jnp.searchsorted(jnp.sort(cdf), target, side="right").astype(jnp.int32)
    return jnp.minimum(rank, k - 1)


# ``select_guides`` compares densely up to this many [m, k] entries (the k = m = 30 of the
# paper's runs: 900), by a binary search above. At k = m = 4,096 on this 2-core CPU the dense
# count took 56 ms, the sort and search under 1 ms.
_DENSE_GUIDE_MAX_ENTRIES = 1 << 16


def sample_solutions(archive: jax.Array, guides: jax.Array, z: jax.Array, xi, lower: jax.Array,
                     upper: jax.Array) -> tuple[jax.Array, jax.Array]:
    """New solutions from guides ``archive[guides]`` and standard normals ``z`` ``[m, D]``.

    ``x^i = s_l^i + sigma_l^i z^i`` with ``sigma_l^i = xi sum_e |s_e^i - s_l^i| / (k - 1)``
    (Socha & Dorigo 2008), clipped to the box. Returns ``(solutions, sigma)``, both ``[m, D]``.
    """
    k = archive.shape[0]
    mean = archive[guides]  # [m, D]
    sigma = xi * _sum_abs_deviation(archive, mean) / (k - 1)
    return pop_ops.clip_to_box(mean + sigma * z, lower, upper), sigma


# Archives up to this size sum |s_e - s_l| over e as one unrolled elementwise expression; larger
# ones use the archive sorted per coordinate (jiwoa.ops.sorting.sum_abs_deviation_sorted). On
# this 2-core CPU (50 trials x 500 steps, k = m = D = 30, float64) the sum alone takes 0.08 s
# unrolled, 0.25 s by pairwise halving of a [m, k, D] block and a plain jnp.sum(..., axis=1)
# over that block 0.5 s: XLA's CPU reduction over a short middle axis is slow, an elementwise
# fusion with k inputs is not. 64 keeps the unrolled program small. Above it every O(m k D) form
# is the wrong order: at k = m = 4,096 in 100-D the [m, k, D] block has 1.7e9 elements (6.7 GB
# in float32) and took 92% of a 4.1 s step; the sorted form is O(k D log k + m D log k).
_UNROLL_MAX_ARCHIVE = 64


def _sum_abs_deviation(archive: jax.Array, centres: jax.Array) -> jax.Array:
    """``sum_e |archive[e] - centres[j]|`` per coordinate: ``[k, D], [m, D] -> [m, D]``."""
    k = archive.shape[0]
    if k > _UNROLL_MAX_ARCHIVE:
        return sum_abs_deviation_sorted(archive, centres)
    total = jnp.abs(archive[0][None, :] - centres)
    for e in range(1, k):  # static unroll over the archive rows (k <= 64)
        total = total + jnp.abs(archive[e][None, :] - centres)
    return total


def stable_ranks(fitness: jax.Array) -> jax.Array:
    """Rank of each entry in a stable ascending sort (ties: lower index first), int32.

    ``rank_i = #{j : f_j < f_i or (f_j = f_i and j < i)}``: one ``[n, n]`` comparison. For the
    small n here this is about 2x faster than ``jnp.argsort`` on XLA's CPU backend, whose sort
    calls a comparator per pair (measured: 50 trials x 500 steps, n = 60).
    """
    n = fitness.shape[0]
    index = jnp.arange(n)
    before = (fitness[None, :] < fitness[:, None]) | (
        (fitness[None, :] == fitness[:, None]) & (index[None, :] < index[:, None]))
    return jnp.sum(before, axis=1, dtype=jnp.int32)


def _order(ranks: jax.Array, count: int) -> jax.Array:
    """Indices of the entries of ranks ``0 .. count - 1`` (ranks are a permutation)."""
    hit = ranks[None, :] == jnp.arange(count, dtype=jnp.int32)[:, None]  # [count, n]
    return jnp.sum(jnp.where(hit, jnp.arange(ranks.shape[0], dtype=jnp.int32)[None, :], 0),
                   axis=1, dtype=jnp.int32)


# Up to this many values ``stable_order`` ranks by one dense comparison; above it by a stable
# sort. Measured on this 2-core CPU (vmapped, 2,000 / 1,200 / 1 trials): n = 64 dense 20.8 ms,
# sort 19.2; n = 96 dense 43.7, sort 16.4; n = 8,192 dense 174 ms, sort 1.4. So the k = 30
# archives of the paper's runs (2k = 60) keep the dense program.
_DENSE_RANK_MAX = 64


def stable_order(fitness: jax.Array, count: int) -> jax.Array:
    """Indices of the ``count`` smallest entries in stable ascending order (ties: lower index).

    Equal to ``_order(stable_ranks(fitness), count)``, integer for integer: above
    ``_DENSE_RANK_MAX`` entries it is a stable ``argsort``, whose comparator treats -0.0 and
    0.0 as equal, as ``<`` and ``==`` do (tested); fitness holds no NaN (mapped to +inf).
    """
    if fitness.shape[0] <= _DENSE_RANK_MAX:
        return _order(stable_ranks(fitness), count)
    return jnp.argsort(fitness, stable=True)[:count].astype(jnp.int32)


def update_archive(archive: jax.Array, fitness: jax.Array, new: jax.Array,
                   new_fitness: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The best ``k`` of archive + new, sorted by fitness (Socha & Dorigo 2008).

    A stable sort of the k + m values: among equal fitness the archive member (listed first)
    survives, then the lower index. (Ranking archive + new by merging with the archive's own
    ranks, about half the comparisons, was measured no faster at k = m = 30: 0.96x.)
    """
    k = archive.shape[0]
    both = jnp.concatenate([archive, new], axis=0)
    both_fitness = jnp.concatenate([fitness, new_fitness])
    keep = stable_order(both_fitness, k)
    return both[keep], both_fitness[keep]


# ----------------------------------------------------------------------------------------------
# Random numbers


def _normal_from_bits(words: jax.Array) -> jax.Array:
    """Standard normals by inversion, ``z = sqrt(2) erfinv(2 v - 1)``, one per word, float32.

    ``v = u + 2**-24`` is the midpoint of the 23-bit uniform's cell, so ``v`` lies in
    ``(0, 1)`` and ``|z| <= 5.3`` (the tail beyond has probability 1.2e-7 and is lost).
    Inversion is what ``jax.random.normal`` does. Computed in float32 whatever the run dtype:
    the words carry 23 random bits, which float32 keeps, and the normals are then the same
    numbers in float32 and float64 runs. (Box-Muller's cosine costs more than this erfinv on
    XLA's CPU backend, and float64 more still: measured on 50 trials x 500 steps.)
    """
    v = uniform_from_bits(words, jnp.float32) + jnp.float32(2.0**-24)
    return jnp.float32(math.sqrt(2.0)) * jax.scipy.special.erfinv(2.0 * v - 1.0)


def _draw(key: jax.Array, num_ants: int, num_dims: int, dtype) -> tuple[jax.Array, jax.Array]:
    """The random numbers of one step: guide uniforms ``u [m]`` and normals ``z [m, D]``.

    One Threefry call (``jiwoa.ops.random.threefry_words``, both halves of each hash):
    words ``0 .. m D - 1`` give the normals (``_normal_from_bits``), the next ``m`` words one
    23-bit uniform per ant for its guide.
    """
    num_normals = num_ants * num_dims
    w0, w1 = threefry_words(key, -(-(num_normals + num_ants) // 2))
    words = jnp.concatenate([w0, w1])
    z = _normal_from_bits(words[:num_normals]).reshape(num_ants, num_dims).astype(dtype)
    u = uniform_from_bits(words[num_normals:num_normals + num_ants], dtype)
    u, z = materialize((u, z))
    return u, z


# ----------------------------------------------------------------------------------------------
# The algorithm


def init(config: Config, key, problem, params) -> State:
    """The archive: the N uniform initial points (evaluated: N evaluations)."""
    ants_per_iteration(config)  # a bad ants_per_step is reported before anything compiles
    positions, fitness, i = pop_ops.initial_population(key, config.population_size, problem)
    return State(positions=positions, fitness=fitness, best_position=positions[i],
                 best_fitness=fitness[i],
                 num_evals=jnp.asarray(config.population_size, jnp.int32),
                 iteration=jnp.asarray(0, jnp.int32))


def ants_per_iteration(config: Config) -> int:
    """The m of ``config`` (0 means N); a ValueError unless 1 <= m <= N and m divides N."""
    n, m = config.population_size, config.ants_per_step
    if not isinstance(m, int) or isinstance(m, bool) or m < 0:
        raise ValueError(f"ants_per_step must be an int >= 0 (0: population_size); got {m!r}")
    m = m or n
    if m > n or n % m:
        raise ValueError(f"ants_per_step must divide population_size = {n} (1 <= m <= {n}); "
                         f"got {config.ants_per_step}")
    return m


def _iteration(archive, fitness, best_position, best_fitness, u, z, problem, params):
    """One ACO_R iteration: m ants (``u [m]``, ``z [m, D]``) sample, the archive keeps the best k."""
    k = archive.shape[0]
    dtype = archive.dtype
    lower, upper = problem.lower, problem.upper
    # rank the archive (it is sorted already after the first step; init keeps the drawn order)
    order = stable_order(fitness, k)
    ranks = select_guides(guide_probabilities(k, params.q, dtype), u)
    new, sigma = sample_solutions(archive, order[ranks], z, params.xi, lower, upper)
    new_fitness = problem.evaluate(new)
    best_position, best_fitness = pop_ops.update_best(new, new_fitness, best_position,
                                                      best_fitness)
    archive, fitness = update_archive(archive, fitness, new, new_fitness)
    return archive, fitness, best_position, best_fitness, new_fitness, sigma


def step(config: Config, key, state: State, problem, params):
    """N ants sample N new solutions (N evaluations), in N / m archive updates of m ants."""
    k = config.population_size
    m = ants_per_iteration(config)
    dtype = state.positions.dtype
    lower, upper = problem.lower, problem.upper
    u, z = _draw(key, k, problem.num_dims, dtype)
    if m == k:
        archive, fitness, best_position, best_fitness, new_fitness, sigma = _iteration(
            state.positions, state.fitness, state.best_position, state.best_fitness, u, z,
            problem, params)
    else:
        def body(carry, uz):
            *out, new_f, sig = _iteration(*carry, *uz, problem, params)
            return tuple(out), (new_f, sig)

        carry = (state.positions, state.fitness, state.best_position, state.best_fitness)
        rows = (u.reshape(k // m, m), z.reshape(k // m, m, problem.num_dims))
        (archive, fitness, best_position, best_fitness), (new_fitness, sigma) = jax.lax.scan(
            body, carry, rows)
        new_fitness, sigma = new_fitness.reshape(k), sigma.reshape(k, problem.num_dims)
    finite = jnp.isfinite(new_fitness)
    mean_fitness = (jnp.sum(jnp.where(finite, new_fitness, 0), dtype=dtype)
                    / jnp.maximum(jnp.sum(finite), 1).astype(dtype))
    info = StepInfo(best_fitness=best_fitness, mean_fitness=mean_fitness,
                    mean_sigma=jnp.mean(sigma / (upper - lower)[None, :]))
    new_state = State(positions=archive, fitness=fitness, best_position=best_position,
                      best_fitness=best_fitness, num_evals=state.num_evals + jnp.int32(k),
                      iteration=state.iteration + 1)
    return new_state, info


SPEC = AlgorithmSpec(
    name="aco",
    label="ACO",
    config_type=Config,
    params_type=Params,
    init=init,
    step=step,
    choices={},
    ranges={"q": Range(0.0, low_open=True), "xi": Range(0.0, low_open=True)},
    description="ACO_R, ant colony optimisation for continuous domains (Socha & Dorigo 2008)",
    defaults=("xi = 0.85 (Socha & Dorigo 2008); m = N ants per step (theirs: 2; "
              "`ants_per_step`)."),
    tuned={"q": "0.1 (Socha & Dorigo: 1e-4, which collapses with k = 30) from q in 1e-4, "
                "0.05, 0.1, 0.2 on F1, F4-F7 (20 trials x 500 steps; the parameter's "
                "docstring)"},
)
make = SPEC.make
