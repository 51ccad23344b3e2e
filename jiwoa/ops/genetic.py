"""Real-coded genetic operators shared by GA and IGA: tournament, SBX, polynomial mutation, elitism.

Each operator is a pure function of the population and of the random numbers it needs, passed in
as arrays, so the tests compare it with a NumPy transcription (tests/reference/ga_np.py).
:func:`draw_generation` turns ONE block of Threefry words into every random number of a
generation; :func:`mutation_mask` turns a uniform and a probability into a mutation mask and the
mutation's own uniform. :func:`generation` assembles one generation from the operators, with the
crossover probability of every pair and the mutation probability of every child given by the
algorithm (constants for GA, Srinivas & Patnaik's adaptive values for IGA).

One generation (``population_size`` = N, ``num_pairs`` = P = ceil(N / 2), M = 2 P children):

1. binary tournament selection of M parents, parents ``2k`` and ``2k + 1`` form pair k;
2. simulated binary crossover of pair k with probability ``pc_k`` (else the children are copies);
3. polynomial mutation of every gene of child j with probability ``pm_j``;
4. the children are clipped to the box; for odd N the last child (second child of the last pair)
   is dropped, so exactly N children are evaluated per generation;
5. elitism: the ``num_elites`` best parents replace the ``num_elites`` worst children, each only
   where it is strictly better (best parent against worst child, second best against second
   worst, ...). This keeps the best ``num_elites`` of parents and children together (for N >=
   2 num_elites) without re-evaluating anyone: the elites carry their fitness.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jiwoa.ops import population as pop_ops
from jiwoa.ops.random import index_from_bits, threefry_words, uniform_from_bits

__all__ = [
    "GeneticConfig",
    "GeneticState",
    "GeneticInfo",
    "GenerationDraws",
    "num_pairs",
    "tournament",
    "sbx_crossover",
    "polynomial_mutation",
    "mutation_mask",
    "elitism",
    "draw_generation",
    "generation",
    "genetic_init",
    "genetic_step",
    "check_genetic_config",
    "finite_mean",
]


class GeneticConfig(NamedTuple):
    """Static settings of the real-coded GA family (hashable; changing one recompiles).

    Attributes:
      population_size: number of individuals N (also the number of children per generation).
      num_steps: number of generations T.
      num_elites: how many of the best parents may survive into the next population (2: the
        customary small elite; 0 is a plain generational GA). Must be < population_size.
    """

    population_size: int = 30
    num_steps: int = 500
    num_elites: int = 2


class GeneticState(NamedTuple):
    positions: jax.Array  # [N, D], the current population
    fitness: jax.Array  # [N], NaN mapped to +inf
    best_position: jax.Array  # [D], best point found so far
    best_fitness: jax.Array  # [], its fitness
    num_evals: jax.Array  # [] int32, fitness evaluations so far
    iteration: jax.Array  # [] int32, the next generation index t


class GeneticInfo(NamedTuple):
    """Per-generation record (stacked over steps by ``run``)."""

    best_fitness: jax.Array  # best-so-far after the generation
    mean_fitness: jax.Array  # mean of the finite fitness values of the new population
    crossover_probability: jax.Array  # mean pc over the pairs of the generation
    mutation_probability: jax.Array  # mean per-gene pm over the M = 2 P children made


class GenerationDraws(NamedTuple):
    """The random numbers of one generation (P pairs, M = 2 P children, D dimensions)."""

    candidates: jax.Array  # int32 [M, 2]: the two tournament entrants of each parent slot
    crossover: jax.Array  # U(0,1) [P]: pair k is crossed when crossover[k] < pc_k
    sbx: jax.Array  # U(0,1) [P, D]: the SBX spread-factor draws u
    mutation: jax.Array  # U(0,1) [M, D]: mask and polynomial-mutation u (see mutation_mask)


def num_pairs(population_size: int) -> int:
    """P = ceil(N / 2) pairs give M = 2 P >= N children; an odd N drops the last child."""
    return (population_size + 1) // 2


def finite_mean(values: jax.Array) -> jax.Array:
    """Mean of the finite entries (0 when none is finite)."""
    finite = jnp.isfinite(values)
    return jnp.sum(jnp.where(finite, values, 0)) / jnp.maximum(jnp.sum(finite), 1).astype(
        values.dtype)


# ----------------------------------------------------------------------------------------------
# The operators, each a pure function of its random numbers


def tournament(fitness: jax.Array, candidates: jax.Array) -> jax.Array:
    """Binary tournament selection (Goldberg & Deb 1991): the fitter of two entrants wins.

    Args:
      fitness: [N] (minimisation; NaN already mapped to +inf).
      candidates: int [K, 2], entrants drawn uniformly with replacement.
    Returns:
      int32 [K], the index of each tournament's winner; a tie goes to the first entrant.
    """
    a, b = candidates[:, 0], candidates[:, 1]
    return jnp.where(fitness[b] < fitness[a], b, a).astype(jnp.int32)


def sbx_crossover(parent1: jax.Array, parent2: jax.Array, u: jax.Array, cross: jax.Array,
                  eta: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Simulated binary crossover (Deb & Agrawal 1995, Complex Systems 9(2), 115-148).

    Per gene, with u ~ U(0,1) and distribution index eta::

        beta = (2 u)^(1 / (eta + 1))               if u <= 0.5
             = (1 / (2 (1 - u)))^(1 / (eta + 1))   otherwise
        child1 = 0.5 ((1 + beta) p1 + (1 - beta) p2)
        child2 = 0.5 ((1 - beta) p1 + (1 + beta) p2)

    Every gene of a crossed pair is recombined (the 1995 operator; Deb's later NSGA-II code
    also flips a 0.5 coin per gene and uses bounded spread factors: not used here). Children
    may leave the box; the caller clips them. ``u < 1`` always (``uniform_from_bits``), so
    ``1 - u > 0``.

    Args:
      parent1, parent2: [P, D]; u: [P, D] in [0, 1); cross: bool [P] (pair is crossed);
      eta: scalar distribution index eta_c >= 0.
    Returns:
      (child1, child2), each [P, D]; an uncrossed pair yields copies of its parents.
    """
    low = u <= 0.5
    beta = jnp.exp(_scaled_log(u, low, eta) * jnp.where(low, 1.0, -1.0))
    mean = 0.5 * (parent1 + parent2)
    half_spread = 0.5 * beta * (parent1 - parent2)
    keep = ~cross[:, None]
    child1 = jnp.where(keep, parent1, mean + half_spread)
    child2 = jnp.where(keep, parent2, mean - half_spread)
    return child1, child2


def polynomial_mutation(x: jax.Array, lower: jax.Array, upper: jax.Array, u: jax.Array,
                        mask: jax.Array, eta: jax.Array) -> jax.Array:
    """Polynomial mutation (Deb & Goyal 1996; Deb 2001, Multi-Objective Optimization, ch. 4).

    Per mutated gene, with u ~ U(0,1) and distribution index eta::

        delta = (2 u)^(1 / (eta + 1)) - 1          if u < 0.5
              = 1 - (2 (1 - u))^(1 / (eta + 1))    otherwise
        x' = x + delta (upper - lower)

    delta is in [-1, 1] (u = 1, which ``mutation_mask`` can produce by rounding, gives
    delta = 1); the result may leave the box and the caller clips it (the bounded variant of
    Deb & Deb 2014 is not used).

    Args:
      x: [M, D]; lower, upper: [D]; u: [M, D] in [0, 1); mask: bool [M, D] (gene mutates);
      eta: scalar distribution index eta_m >= 0.
    Returns:
      [M, D], unclipped.
    """
    low = u < 0.5
    power = jnp.exp(_scaled_log(u, low, eta))
    delta = jnp.where(low, power - 1.0, 1.0 - power)
    return jnp.where(mask, x + delta * (upper - lower)[None, :], x)


def _scaled_log(u, low, eta):
    """``log(2 u) / (eta + 1)`` where ``low``, else ``log(2 (1 - u)) / (eta + 1)``.

    Both operators raise one of these two bases to ``1 / (eta + 1)`` (SBX's second branch is
    the reciprocal ``1 / (2 (1 - u))``: a sign flip of the log). ``exp(log(.) / (eta + 1))``
    with one log per gene costs about half of ``pow`` on XLA's CPU backend in float64.
    ``log(0) = -inf`` gives ``exp(-inf) = 0``, the limit of the power, at u = 0 (and u = 1).
    """
    return jnp.log(jnp.where(low, 2.0 * u, 2.0 * (1.0 - u))) / (eta + 1.0)


def mutation_mask(v: jax.Array, probability: jax.Array) -> tuple[jax.Array, jax.Array]:
    """One uniform per gene gives both the mutation coin and the mutation's own uniform.

    ``mask = v < pm``; given ``mask``, ``v / pm`` is uniform on [0, 1), so it serves as the u of
    :func:`polynomial_mutation` (halving the random words a generation draws). With v on a
    2**-23 grid, u has 23 + log2(pm) random bits (18 for pm = 1/30). ``probability`` broadcasts
    against v ([M, 1] per child, or a scalar); pm = 0 never mutates.

    Returns:
      (mask bool, u) with u = 0 where the gene does not mutate.
    """
    probability = jnp.broadcast_to(probability, v.shape)
    mask = v < probability
    u = jnp.where(mask, v / jnp.where(mask, probability, 1.0), 0.0)
    return mask, u


def _smallest(values: jax.Array, k: int) -> jax.Array:
    """Indices of the ``k`` smallest of ``values`` [N], smallest first, ties to the lower index.

    ``k`` argmin passes (k = num_elites, static and small): on XLA's CPU backend this is about
    3x faster than ``lax.top_k`` for N = 30 and stays O(k N) for large populations.
    """
    index = jnp.arange(values.shape[0])
    picked = []
    for _ in range(k):  # over the elites (a static count), not over the population
        i = jnp.argmin(values)
        picked.append(i)
        values = jnp.where(index == i, jnp.inf, values)
    return jnp.stack(picked).astype(jnp.int32)


def elitism(parents: jax.Array, parent_fitness: jax.Array, children: jax.Array,
            child_fitness: jax.Array, num_elites: int) -> tuple[jax.Array, jax.Array]:
    """Replace the worst children by the best parents where the parent is strictly better.

    The i-th best parent is compared with the i-th worst child (i < num_elites) and replaces it
    when its fitness is lower. A ranking comparison, so the best ``num_elites`` of parents and
    children together survive when N >= 2 num_elites (De Jong 1975's elitist model). Ties in
    the ranking go to the lower index.

    Args:
      parents: [N, D], parent_fitness: [N]; children: [N, D], child_fitness: [N];
      num_elites: static int, 0 <= num_elites < N.
    Returns:
      (positions [N, D], fitness [N]) of the next population.
    """
    if num_elites == 0:
        return children, child_fitness
    best = _smallest(parent_fitness, num_elites)  # best parents, best first
    worst = _smallest(-child_fitness, num_elites)  # worst children, worst first
    better = parent_fitness[best] < child_fitness[worst]
    # Only the <= num_elites slots worst[e] change, so each is written on its own (a one-row
    # update) instead of gathering a parent row for every one of the N slots and selecting over
    # [N, D]: a batched row gather is slow on XLA's CPU backend (the whole GA step measured
    # 0.92-1.00x as long as with the gather, median 0.95x, benchmarks/ga_abc_steps.py).
    # A slot keeps its current row and value where its elite is not better. Slots are written
    # from the last elite to the first, so a slot named twice would take the first better elite;
    # worst[e] repeats only when every child not yet picked is -inf, and the repeated slot then
    # holds -inf or NaN, which no parent beats.
    positions, fitness = children, child_fitness
    for e in reversed(range(num_elites)):  # over the elites (a static count)
        slot = worst[e]
        positions = positions.at[slot].set(
            jnp.where(better[e], parents[best[e]], positions[slot]))
        fitness = fitness.at[slot].set(
            jnp.where(better[e], parent_fitness[best[e]], fitness[slot]))
    return positions, fitness


# ----------------------------------------------------------------------------------------------
# Drawing and assembly


def draw_generation(key: jax.Array, population_size: int, num_dims: int,
                    dtype) -> GenerationDraws:
    """Every random number of one generation from one block of Threefry words.

    Words are laid out as: 2 M tournament entrants (32-bit fields, ``index_from_bits``), P
    crossover coins, P x D SBX draws, M x D mutation draws (top 23 bits each,
    ``uniform_from_bits``); ``ceil(words / 2)`` hashes of ``threefry_words`` give both halves.
    """
    P = num_pairs(population_size)
    M = 2 * P
    sizes = (2 * M, P, P * num_dims, M * num_dims)
    total = sum(sizes)
    first, second = threefry_words(key, (total + 1) // 2)
    words = jnp.concatenate([first, second])
    starts = [sum(sizes[:i]) for i in range(len(sizes))]
    cand, cross, sbx, mut = (words[s:s + n] for s, n in zip(starts, sizes))
    return GenerationDraws(
        candidates=index_from_bits(cand, 32, population_size).reshape(M, 2),
        crossover=uniform_from_bits(cross, dtype),
        sbx=uniform_from_bits(sbx, dtype).reshape(P, num_dims),
        mutation=uniform_from_bits(mut, dtype).reshape(M, num_dims),
    )


def generation(positions, fitness, draws: GenerationDraws, crossover_probability,
               mutation_probability, lower, upper, eta_c, eta_m):
    """Selection, crossover, mutation and clipping of one generation (no evaluation).

    Args:
      positions: [N, D] parents; fitness: [N]; draws: from :func:`draw_generation`;
      crossover_probability: a function of the selected parents' fitness ``[P, 2]`` giving pc
        per pair, ``[P]`` or a scalar;
      mutation_probability: a function of the selected parents' fitness ``[M]`` giving the
        per-gene pm of each child, ``[M]`` or a scalar (child j of a pair inherits from parent
        j, so its pm comes from that parent);
      lower, upper: [D]; eta_c, eta_m: distribution indices.
    Returns:
      (children [N, D] clipped to the box, pc [P], pm [M]).
    """
    N = positions.shape[0]
    P = draws.crossover.shape[0]
    parents = tournament(fitness, draws.candidates)  # [M]
    parent_fitness = fitness[parents]
    pc = jnp.broadcast_to(crossover_probability(parent_fitness.reshape(P, 2)), (P,))
    pm = jnp.broadcast_to(mutation_probability(parent_fitness), (2 * P,))
    pairs = positions[parents].reshape(P, 2, -1)
    child1, child2 = sbx_crossover(pairs[:, 0], pairs[:, 1], draws.sbx, draws.crossover < pc,
                                   eta_c)
    # The interleaving stack is kept although SBX written on the [P, 2, D] pairs directly
    # (child 2 as mean + (-1) half_spread, the same bits) made the GA step about 0.85x as long
    # (benchmarks/ga_abc_steps.py): XLA fuses the objective's reduction with the children's
    # code, and fitness values then changed in the last bit in seeded runs (the pinned
    # digests of tests/test_ga.py).
    children = jnp.stack([child1, child2], axis=1).reshape(2 * P, -1)
    mask, u = mutation_mask(draws.mutation, pm[:, None])
    children = polynomial_mutation(children, lower, upper, u, mask, eta_m)
    return pop_ops.clip_to_box(children[:N], lower, upper), pc, pm


def genetic_step(config: GeneticConfig, key, state: GeneticState, problem, params,
                 crossover_probability, mutation_probability):
    """One generation of N evaluated children with elitism; returns ``(state, GeneticInfo)``."""
    check_genetic_config(config)
    lower, upper = problem.lower, problem.upper
    draws = draw_generation(key, config.population_size, problem.num_dims,
                            state.positions.dtype)
    children, pc, pm = generation(state.positions, state.fitness, draws, crossover_probability,
                                  mutation_probability, lower, upper, params.eta_c, params.eta_m)
    child_fitness = problem.evaluate(children)
    best_position, best_fitness = pop_ops.update_best(children, child_fitness,
                                                      state.best_position, state.best_fitness)
    positions, fitness = elitism(state.positions, state.fitness, children, child_fitness,
                                 config.num_elites)
    info = GeneticInfo(best_fitness=best_fitness, mean_fitness=finite_mean(fitness),
                       crossover_probability=jnp.mean(pc), mutation_probability=jnp.mean(pm))
    new_state = GeneticState(positions=positions, fitness=fitness, best_position=best_position,
                             best_fitness=best_fitness,
                             num_evals=state.num_evals + jnp.int32(config.population_size),
                             iteration=state.iteration + 1)
    return new_state, info


def genetic_init(config: GeneticConfig, key, problem, params) -> GeneticState:
    """The common uniform initial population (N evaluations) and its best."""
    check_genetic_config(config)
    positions, fitness, i = pop_ops.initial_population(key, config.population_size, problem)
    return GeneticState(positions=positions, fitness=fitness, best_position=positions[i],
                        best_fitness=fitness[i],
                        num_evals=jnp.asarray(config.population_size, jnp.int32),
                        iteration=jnp.asarray(0, jnp.int32))


def check_genetic_config(config: GeneticConfig) -> None:
    """ValueError unless 0 <= num_elites < population_size (an integer)."""
    e = config.num_elites
    if isinstance(e, bool) or not isinstance(e, int) or not 0 <= e < config.population_size:
        raise ValueError(
            f"num_elites must be an integer in [0, population_size - 1] = "
            f"[0, {config.population_size - 1}]; got {e!r}")
