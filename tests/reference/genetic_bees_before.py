"""The GA and bee-colony step pieces as they were before they were rewritten for speed.

JAX code, kept verbatim (only the module prefixes of the helpers they call are added) so
that the tests can compare the rewritten functions of ``jiwoa.ops.genetic`` and
``jiwoa.ops.bees`` with these bit for bit, and ``benchmarks/ga_abc_steps.py`` can time the
old and the new step in one process (it swaps these in while tracing the old step).
:func:`run_digest` fingerprints a whole seeded run, for digests pinned in the tests.
"""

import hashlib

import jax
import jax.numpy as jnp
import numpy as np

import jiwoa
from jiwoa.ops import bees
from jiwoa.ops import genetic
from jiwoa.ops import population as pop_ops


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
    # slot j of the new population takes elite e where worst[e] == j and elite e is better
    # (a select over [N, D], no scatter)
    hit = (jnp.arange(child_fitness.shape[0])[None, :] == worst[:, None]) & better[:, None]
    replaced = jnp.any(hit, axis=0)
    elite = best[jnp.argmax(hit, axis=0)]  # the parent each replaced slot takes
    fitness = jnp.where(replaced, parent_fitness[elite], child_fitness)
    positions = jnp.where(replaced[:, None], parents[elite], children)
    return positions, fitness


def generation(positions, fitness, draws: genetic.GenerationDraws, crossover_probability,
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
    parents = genetic.tournament(fitness, draws.candidates)  # [M]
    parent_fitness = fitness[parents]
    pc = jnp.broadcast_to(crossover_probability(parent_fitness.reshape(P, 2)), (P,))
    pm = jnp.broadcast_to(mutation_probability(parent_fitness), (2 * P,))
    pairs = positions[parents].reshape(P, 2, -1)
    child1, child2 = genetic.sbx_crossover(pairs[:, 0], pairs[:, 1], draws.sbx, draws.crossover < pc,
                                   eta_c)
    children = jnp.stack([child1, child2], axis=1).reshape(2 * P, -1)
    mask, u = genetic.mutation_mask(draws.mutation, pm[:, None])
    children = genetic.polynomial_mutation(children, lower, upper, u, mask, eta_m)
    return pop_ops.clip_to_box(children[:N], lower, upper), pc, pm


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
    # the other coordinates of x are already inside the box, so clipping the row clips v_ij
    mask = jnp.arange(x.shape[1], dtype=dim.dtype)[None, :] == dim[:, None]
    v = x + phi[:, None] * (x - partner)
    if psi is not None:
        v = v + psi[:, None] * (gbest[None, :] - x)
    return pop_ops.clip_to_box(jnp.where(mask, v, x), lower, upper)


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


def bee_step(config, key, state: bees.BeeState, problem, limit_factor, c=None):
    """One ABC cycle (scout decision, employed phase, onlooker phase); ``(state, BeeInfo)``.

    ``limit = limit_factor * SN * D`` (Karaboga & Basturk 2008 and Karaboga & Akay 2009 use
    limit = SN * D; Karaboga's reference code hard-codes limit = 100). ``c`` is None for ABC
    and GABC's C for IABC (psi ~ U(0, C)).
    """
    n = config.population_size
    sn, m = bees.num_sources(n)
    dtype = state.positions.dtype
    lower, upper = problem.lower, problem.upper
    num_dims = problem.num_dims
    draws = bees.draw_bees(key, n, num_dims, dtype)
    guided = c is not None
    psi = c * draws.psi_unit if guided else None
    sources, source_fitness = state.positions[:sn], state.fitness[:sn]
    limit = jnp.asarray(limit_factor, dtype) * jnp.asarray(sn * num_dims, dtype)

    # scout phase of the previous cycle (module docstring): its random point is this step's
    # employed candidate of the abandoned source
    scout, fire = bees.scout_index(state.trials, limit)
    scout_point = pop_ops.scale_to_box(draws.scout_unit[None, :], lower, upper)
    is_scout = fire & (jnp.arange(sn, dtype=jnp.int32) == scout)

    # employed phase: one neighbour move per source, greedy selection
    own = jnp.arange(sn, dtype=jnp.int32)
    partner = bees.partner_index(own, draws.partner_offset[:sn], sn)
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
    choice = bees.roulette(bees.onlooker_weights(source_fitness), draws.choice_unit[sn:])
    partner = bees.partner_index(choice, draws.partner_offset[sn:], sn)
    looks = neighbour_move(sources[choice], sources[partner], best_position, draws.dim[sn:],
                           draws.phi[sn:], None if psi is None else psi[sn:], lower, upper)
    look_fitness = problem.evaluate(looks)
    found, winner, count = bees.best_per_source(choice, look_fitness, sn)
    improved = (count > 0) & (found < source_fitness)
    sources = jnp.where(improved[:, None], looks[winner], sources)
    source_fitness = jnp.where(improved, found, source_fitness)
    trials = jnp.where(improved, 0, trials + count).astype(jnp.int32)
    best_position, best_fitness = pop_ops.update_best(looks, look_fitness, best_position,
                                                      best_fitness)

    finite = jnp.isfinite(source_fitness)
    mean_fitness = jnp.sum(jnp.where(finite, source_fitness, 0)) / jnp.maximum(jnp.sum(finite), 1)
    info = bees.BeeInfo(
        best_fitness=best_fitness,
        mean_fitness=mean_fitness,
        employed_success=jnp.mean(employed_ok & ~is_scout, dtype=dtype),
        onlooker_success=jnp.mean(improved[choice], dtype=dtype),
        scouted=fire.astype(jnp.int32),
        max_trials=jnp.max(trials),
    )
    new_state = bees.BeeState(
        positions=jnp.concatenate([sources, looks], axis=0),
        fitness=jnp.concatenate([source_fitness, look_fitness]),
        trials=trials,
        best_position=best_position,
        best_fitness=best_fitness,
        num_evals=state.num_evals + jnp.int32(n),
        iteration=state.iteration + 1,
    )
    return new_state, info


def run_digest(name, fn, dtype, params=None):
    """sha256 (first 16 hex digits) of every leaf of (state, trace) of a seeded run.

    N = 30 on the 30-D functions, 12 steps, 3 trials, seed 11, x64 enabled (also for float32
    runs, as when the digests were taken); ``params``: keyword arguments of the Params.
    """
    spec = jiwoa.algorithms.get(name)
    with jax.enable_x64(True):
        state, trace = jiwoa.run_trials(spec.make(30, 12), 11, jiwoa.problems.get(fn),
                                        spec.params(**(params or {})), num_trials=3,
                                        dtype=dtype)
        leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves((state, trace))]
    return hashlib.sha256(b"".join(x.tobytes() for x in leaves)).hexdigest()[:16]
