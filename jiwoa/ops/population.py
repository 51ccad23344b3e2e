"""Population operators shared by the algorithms: sampling, bounds, best-so-far, statistics."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = [
    "ordered_sum",
    "uniform_population",
    "initial_population",
    "scale_to_box",
    "clip_to_box",
    "update_best",
    "diversity",
    "MoveStats",
    "move_stats",
]


def ordered_sum(x: jax.Array, axis: int = 0) -> jax.Array:
    """The sum over ``axis`` as a left-to-right chain of additions (an unrolled loop), so the
    order of the additions is fixed whatever XLA does with a ``reduce`` under ``vmap``: a trial's
    result does not depend on the batch it runs in (nor on ask/tell versus the scan)."""
    x = jnp.moveaxis(x, axis, 0)
    total = x[0]
    for i in range(1, x.shape[0]):
        total = total + x[i]
    return total


def scale_to_box(unit: jax.Array, lower: jax.Array, upper: jax.Array) -> jax.Array:
    """Map values in [0, 1) to the box: ``lower + unit * (upper - lower)``, clipped inside."""
    return clip_to_box(lower[None, :] + unit * (upper - lower)[None, :], lower, upper)


def uniform_population(key: jax.Array, population_size: int, lower: jax.Array,
                       upper: jax.Array) -> jax.Array:
    """``[population_size, num_dims]`` points uniform in the box (the common baseline init).

    Every algorithm that initialises uniformly calls this with the same key in the same
    trial, so all of them start from the same population (paired comparisons).
    """
    unit = jax.random.uniform(key, (population_size, lower.shape[0]), lower.dtype)
    return scale_to_box(unit, lower, upper)


def initial_population(key: jax.Array, population_size: int, problem):
    """The common uniform initial population of a problem, evaluated: ``(positions [N, D],
    fitness [N], best)`` with ``best`` the index of the lowest value (N evaluations; every
    algorithm that starts from uniform points draws the same ones from the same key)."""
    positions = uniform_population(key, population_size, problem.lower, problem.upper)
    fitness = problem.evaluate(positions)
    return positions, fitness, jnp.argmin(fitness)


def clip_to_box(positions: jax.Array, lower: jax.Array, upper: jax.Array) -> jax.Array:
    """Clip every coordinate into ``[lower, upper]``."""
    return jnp.clip(positions, lower[None, :], upper[None, :])


def update_best(positions: jax.Array, fitness: jax.Array, best_position: jax.Array,
                best_fitness: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Keep the best point seen so far. ``fitness`` must already have NaN mapped to +inf.

    The incumbent is replaced only by a strictly better point, so the best-so-far never
    worsens and always equals the fitness of ``best_position``.
    """
    i = jnp.argmin(fitness)
    better = fitness[i] < best_fitness
    return (jnp.where(better, positions[i], best_position),
            jnp.where(better, fitness[i], best_fitness))


def diversity(positions: jax.Array, reference: jax.Array, lower: jax.Array,
              upper: jax.Array) -> jax.Array:
    """Mean distance of the whales to ``reference`` (the best), relative to the box diagonal.

    ``mean_i ||x_i - reference|| / ||upper - lower||``: 0 for a collapsed population, about
    0.4 for a uniform one. One reduction over the dimensions, like the step sizes.
    """
    dist = jnp.sqrt(jnp.sum((positions - reference[None, :]) ** 2, axis=-1))
    return jnp.mean(dist) / jnp.sqrt(jnp.sum((upper - lower) ** 2))


class MoveStats(NamedTuple):
    """Per-step summary of normalised step sizes of two kinds of moves (for EDBI, section 4.1).

    ``count``, ``mean`` and ``m2`` (sum of squared deviations from ``mean``) of each group;
    steps are merged on the host with Chan's parallel formula (jiwoa.analysis).
    """

    explore_count: jax.Array
    explore_mean: jax.Array
    explore_m2: jax.Array
    exploit_count: jax.Array
    exploit_mean: jax.Array
    exploit_m2: jax.Array


def _group(sizes: jax.Array, mask: jax.Array):
    count = jnp.sum(mask, dtype=jnp.int32)
    n = jnp.maximum(count, 1).astype(sizes.dtype)
    mean = jnp.sum(jnp.where(mask, sizes, 0), dtype=sizes.dtype) / n
    m2 = jnp.sum(jnp.where(mask, (sizes - mean) ** 2, 0), dtype=sizes.dtype)
    return count, mean, m2


def move_stats(old: jax.Array, new: jax.Array, explore: jax.Array, lower: jax.Array,
               upper: jax.Array) -> MoveStats:
    """Step sizes ``||X_i(t+1) - X_i(t)|| / ||upper - lower||`` grouped by ``explore`` (section 4.1)."""
    sizes = jnp.sqrt(jnp.sum((new - old) ** 2, axis=-1)) / jnp.sqrt(jnp.sum((upper - lower) ** 2))
    return MoveStats(*_group(sizes, explore), *_group(sizes, ~explore))
