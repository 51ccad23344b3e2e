"""GA elitism as it was before it was rewritten for speed, and the seeded runs pinned in tests.

JAX code, kept verbatim, so that the tests can compare the rewritten
``jiwoa.ops.genetic.elitism`` with it bit for bit (in one process: the same machine) and
``benchmarks/ga_abc_steps.py`` can time the old and the new step in one process (it swaps this
in while tracing the old step). The bee colony's pieces were rewritten too, but no rewrite kept
the bits (the benchmark's docstring), so ``jiwoa.ops.bees`` is unchanged and has no copy here.
:func:`seeded_run` is the seeded run of GA, IGA, ABC and IABC whose sums the tests pin (taken
with the code before the rewrite; ``tests/helpers.py``, ``run_sums``).
"""

import jax
import jax.numpy as jnp

import jiwoa
from jiwoa.ops.genetic import _smallest  # unchanged by the rewrite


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


def seeded_run(name, fn, dtype, params=None):
    """``(state, trace)`` of a seeded run: N = 30 on the 30-D functions, 12 steps, 3 trials,
    seed 11, x64 enabled (also for float32 runs, as when the pinned values were taken);
    ``params``: keyword arguments of the Params."""
    spec = jiwoa.algorithms.get(name)
    with jax.enable_x64(True):
        return jiwoa.run_trials(spec.make(30, 12), 11, jiwoa.problems.get(fn),
                                spec.params(**(params or {})), num_trials=3, dtype=dtype)
