"""PSO: global-best particle swarm optimisation with a linearly decreasing inertia weight.

Kennedy & Eberhart (1995) with the inertia weight of Shi & Eberhart (1998). Per particle i,
dimension d and step t, with r1, r2 ~ U(0,1) drawn per dimension::

    v_id <- w(t) v_id + c1 r1 (p_id - x_id) + c2 r2 (g_d - x_id)     (Shi & Eberhart 1998)
    v_id <- clip(v_id, -vmax_d, vmax_d),   vmax_d = vmax_fraction (upper_d - lower_d)
    x_id <- x_id + v_id                                            (Kennedy & Eberhart 1995)
    w(t)  = w_start + (w_end - w_start) t / T,   t = 0 .. T-1        (Shi & Eberhart 1998)

p_i is particle i's best position so far, g the swarm's best so far (``best_position``).
Readings fixed here:

* w goes from 0.9 to 0.4 with the library's schedule convention t / T (WOA's a = 2 (1 - t/T)
  does the same): the first step uses 0.9, w(T) = 0.4 is the value after the last step.
* c1 = c2 = 2 (Kennedy & Eberhart 1995). vmax_fraction = 0.2 clamps each velocity component
  to 20% of the box width in that dimension: a common setting for inertia-weight PSO (a clamp
  keeps the early, w ~ 0.9 steps from flying to the walls), not a value from the two papers.
* Initial velocities are zero: the first step moves by the attraction terms only, so the
  particle holding g (where p = g = x) stays put in the first step.
* Positions are clipped to the box; a velocity component whose position was clipped is set to
  0 (the particle stops at the wall instead of pushing into it on later steps).

``coefficients="scalar"`` (a named option, not the default) draws one r1 and one r2 per particle
per step, shared over the dimensions: the variant evosax's PSO uses ("sharing r1, r2 across
dimensions seems more robust", its source says). It draws N hashes per step instead of N D,
which is most of the step's cost on a CPU (``benchmarks/peers.py`` times both beside evosax). The update is otherwise the same,
clamp and walls included; with one coefficient per particle each particle's move is a
combination of two fixed directions (towards p_i and towards g), so the swarm explores
fewer directions: the canonical per-dimension draws stay the default.

Budget: init evaluates the N initial particles; every step evaluates exactly the N moved
particles. So ``num_evals = N (T + 1)``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jiwoa.algorithms._spec import AlgorithmSpec, Range
from jiwoa.ops import population as pop_ops
from jiwoa.ops.random import threefry_words, uniform_from_bits

__all__ = ["Config", "Params", "State", "StepInfo", "init", "step",
           "inertia_weight", "velocity_update", "position_update", "draw", "SPEC", "make"]


class Config(NamedTuple):
    """Static settings of PSO (hashable; changing one recompiles).

    Attributes:
      population_size: number of particles N.
      num_steps: number of iterations T.
      coefficients: ``"vector"`` (default): r1, r2 drawn per particle and per dimension, the
        canonical PSO; ``"scalar"``: one r1 and one r2 per particle, shared over the
        dimensions (evosax's variant; see the module docstring).
    """

    population_size: int = 30
    num_steps: int = 500
    coefficients: str = "vector"


class Params(NamedTuple):
    """Dynamic numbers of PSO (a new value never recompiles).

    Attributes:
      w_start, w_end: inertia weight at t = 0 and t = T (0.9 and 0.4, Shi & Eberhart 1998),
        both >= 0.
      c1, c2: cognitive and social acceleration coefficients (2 and 2, Kennedy & Eberhart
        1995), >= 0.
      vmax_fraction: velocity clamp |v_d| <= vmax_fraction (upper_d - lower_d), > 0.
    """

    w_start: float = 0.9
    w_end: float = 0.4
    c1: float = 2.0
    c2: float = 2.0
    vmax_fraction: float = 0.2


class State(NamedTuple):
    positions: jax.Array  # [N, D], always inside the box
    velocities: jax.Array  # [N, D]
    fitness: jax.Array  # [N], of positions, NaN mapped to +inf
    personal_best_positions: jax.Array  # [N, D]
    personal_best_fitness: jax.Array  # [N]
    best_position: jax.Array  # [D], the swarm's best so far (g)
    best_fitness: jax.Array  # []
    num_evals: jax.Array  # [] int32
    iteration: jax.Array  # [] int32, the next step index t


class StepInfo(NamedTuple):
    """Per-step record (stacked over steps by ``run``)."""

    best_fitness: jax.Array  # best-so-far after the step
    mean_fitness: jax.Array  # mean of the finite fitness values of the moved swarm
    inertia: jax.Array  # w used in the step


def inertia_weight(t, T, w_start, w_end):
    """Linearly decreasing inertia weight (Shi & Eberhart 1998): w_start at t = 0, w_end at T."""
    frac = jnp.asarray(t).astype(jnp.asarray(w_start).dtype) / T
    return w_start + (w_end - w_start) * frac


def velocity_update(x, v, personal_best, best, r1, r2, w, c1, c2, vmax):
    """The clamped velocity update (Shi & Eberhart 1998; Kennedy & Eberhart 1995).

    Args:
      x, v, personal_best: [N, D]; best: [D]; r1, r2: [N, D] (or [N, 1], one per particle)
        in [0, 1); w, c1, c2: scalars;
      vmax: [D], the per-dimension clamp.
    Returns:
      new velocities [N, D], each component in [-vmax_d, vmax_d].
    """
    v = w * v + c1 * r1 * (personal_best - x) + c2 * r2 * (best[None, :] - x)
    return jnp.clip(v, -vmax[None, :], vmax[None, :])


def position_update(x, v, lower, upper):
    """x + v clipped to the box; the velocity components that were clipped are set to 0.

    Returns:
      (positions [N, D], velocities [N, D]).
    """
    moved = x + v
    clipped = pop_ops.clip_to_box(moved, lower, upper)
    return clipped, jnp.where(clipped == moved, v, jnp.zeros_like(v))


def draw(key, population_size: int, num_dims: int, dtype):
    """r1 and r2, each [N, D] U(0,1) on a 2**-23 grid, from one block of N D Threefry hashes
    (the two halves of each hash; ``jiwoa.ops.random``). ``num_dims = 1`` gives the
    ``coefficients="scalar"`` draws: [N, 1] from N hashes, broadcast over the dimensions."""
    first, second = threefry_words(key, population_size * num_dims)
    shape = (population_size, num_dims)
    return (uniform_from_bits(first, dtype).reshape(shape),
            uniform_from_bits(second, dtype).reshape(shape))


def init(config: Config, key, problem, params: Params) -> State:
    """The common uniform initial swarm (N evaluations), zero velocities."""
    positions = pop_ops.uniform_population(key, config.population_size, problem.lower,
                                           problem.upper)
    fitness = problem.evaluate(positions)
    i = jnp.argmin(fitness)
    return State(positions=positions, velocities=jnp.zeros_like(positions), fitness=fitness,
                 personal_best_positions=positions, personal_best_fitness=fitness,
                 best_position=positions[i], best_fitness=fitness[i],
                 num_evals=jnp.asarray(config.population_size, jnp.int32),
                 iteration=jnp.asarray(0, jnp.int32))


def step(config: Config, key, state: State, problem, params: Params):
    """Move every particle once, evaluate the N new positions; returns ``(state, StepInfo)``."""
    lower, upper = problem.lower, problem.upper
    dtype = state.positions.dtype
    per_particle = config.coefficients == "scalar"
    r1, r2 = draw(key, config.population_size, 1 if per_particle else problem.num_dims, dtype)
    w = inertia_weight(state.iteration, config.num_steps, params.w_start, params.w_end)
    vmax = params.vmax_fraction * (upper - lower)
    v = velocity_update(state.positions, state.velocities, state.personal_best_positions,
                        state.best_position, r1, r2, w, params.c1, params.c2, vmax)
    positions, velocities = position_update(state.positions, v, lower, upper)
    fitness = problem.evaluate(positions)
    improved = fitness < state.personal_best_fitness
    personal_best_positions = jnp.where(improved[:, None], positions,
                                        state.personal_best_positions)
    personal_best_fitness = jnp.where(improved, fitness, state.personal_best_fitness)
    best_position, best_fitness = pop_ops.update_best(positions, fitness, state.best_position,
                                                      state.best_fitness)
    finite = jnp.isfinite(fitness)
    mean_fitness = jnp.sum(jnp.where(finite, fitness, 0)) / jnp.maximum(
        jnp.sum(finite), 1).astype(dtype)
    new_state = State(positions=positions, velocities=velocities, fitness=fitness,
                      personal_best_positions=personal_best_positions,
                      personal_best_fitness=personal_best_fitness, best_position=best_position,
                      best_fitness=best_fitness,
                      num_evals=state.num_evals + jnp.int32(config.population_size),
                      iteration=state.iteration + 1)
    return new_state, StepInfo(best_fitness=best_fitness, mean_fitness=mean_fitness,
                               inertia=jnp.asarray(w, dtype))


SPEC = AlgorithmSpec(
    name="pso",
    label="PSO",
    config_type=Config,
    params_type=Params,
    init=init,
    step=step,
    choices={"coefficients": ("vector", "scalar")},
    ranges={"w_start": Range(0.0), "w_end": Range(0.0), "c1": Range(0.0), "c2": Range(0.0),
            # > 0: a zero clamp would freeze the swarm
            "vmax_fraction": Range(0.0, low_open=True)},
    description="global-best PSO, inertia 0.9 -> 0.4 (Shi & Eberhart 1998)",
    defaults=("w 0.9 -> 0.4 (Shi & Eberhart 1998), c1 = c2 = 2 (Kennedy & Eberhart 1995), "
              "velocity clamp 0.2 of the box width (a customary value, not tuned here)."),
)
make = SPEC.make
