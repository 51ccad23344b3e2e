"""IGA: the real-coded GA with the adaptive probabilities of Srinivas & Patnaik (1994).

The GA of ``jiwoa.algorithms.ga`` (tournament, SBX, polynomial mutation, elitism; the operators
of ``jiwoa.ops.genetic``) with the crossover probability of each pair and the mutation
probability of each child set from the population's fitness every generation (Srinivas &
Patnaik 1994, IEEE Trans. Systems, Man and Cybernetics 24(4), 656-667). The paper maximises::

    pc = k1 (f_max - f') / (f_max - f_avg)   if f' >= f_avg,   else k3
    pm = k2 (f_max - f)  / (f_max - f_avg)   if f  >= f_avg,   else k4

with f' the larger fitness of the two parents and f the fitness of the solution to be mutated.
jiwoa minimises, so with objective values (lower is better) the same rule reads::

    pc = k1 (f' - f_min) / (f_avg - f_min)   if f' <= f_avg,   else k3
    pm = k2 (f  - f_min) / (f_avg - f_min)   if f  <= f_avg,   else k4

with f' = min(f_parent1, f_parent2) (the better parent), f_min the best and f_avg the mean
objective value of the current population: the best solutions are disrupted least, below-average
ones always get k3 / k4. Readings fixed here:

* k1 = k3 = 1.0, k2 = k4 = 0.5 are the paper's values (Params). In the paper they are
  per-bit mutation rates of a binary GA whose chromosome has many bits per variable; taken
  as a per-gene probability of polynomial mutation they would mutate about half the genes
  of every child (a random restart of half the coordinates, where GA mutates one gene per
  child, Deb's pm = 1/D). The per-gene probability is therefore scaled by 1/D::

      pm = max(pm_SP / D, pm_min)

  with pm_SP the Srinivas & Patnaik value below (k2 ... or k4) and D the number of
  variables: k4 = 0.5 becomes half a mutated gene per below-average child, k2 scales the
  better ones down towards zero, the same expected number of mutated genes per child as
  GA's ``mutations_per_individual`` times k (0.5 of GA's 1 at most).
* f is the fitness of a child's parent (child j of a pair inherits from parent j): a child's own
  fitness is unknown before it is evaluated, and evaluating twice would break the budget.
* f_avg is the mean of the finite objective values (a +inf from a NaN fitness would make it
  infinite); individuals with +inf are above average and get k3 / k4.
* Division guard: when f_avg - f_min is not a positive finite number (a converged population,
  all values equal), the ratio is taken as 1, i.e. every solution counts as average and gets
  pc = k1, pm = k2, instead of 0 / 0 (and instead of freezing the population with pc = pm = 0).
* pm_min = 0.005: the paper gives every solution a default mutation rate of 0.005 so that the
  best ones (pc = pm = 0) do not stagnate; here it is a per-gene floor applied after the 1/D
  scaling, pm = max(pm_SP / D, pm_min) (not scaled itself: 0.005 is the paper's per-bit
  default). Without it the population freezes within about 100 generations: selection
  fills it with copies of the best, whose pc and pm are exactly 0 (measured, before the 1/D
  scaling, median final best over 10 trials x 200 generations, population 30: F1 21457
  without the floor, 236 with it; F7 5.80 vs 1.50).
* The paper's elitism is implicit (pc = pm = 0 for the best); here the GA's explicit elitism
  (``num_elites`` best parents replace worse children) is kept as well.

Budget as for GA: N initial evaluations, then exactly N children per generation.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from jiwoa.algorithms._spec import AlgorithmSpec, Range
from jiwoa.ops.genetic import (GeneticConfig, GeneticInfo, GeneticState, finite_mean,
                               genetic_init, genetic_step)

__all__ = ["Config", "Params", "State", "StepInfo", "init", "step",
           "adaptive_probability", "population_statistics", "SPEC", "make"]

Config = GeneticConfig
State = GeneticState
StepInfo = GeneticInfo


class Params(NamedTuple):
    """Dynamic numbers of IGA (a new value never recompiles).

    Attributes:
      k1, k3: crossover probability of an average pair / of a below-average pair, in [0, 1]
        (1.0 and 1.0 in Srinivas & Patnaik 1994).
      k2, k4: mutation rate of an average / below-average individual, in [0, 1] (0.5 and
        0.5 in the paper); the per-gene probability is this divided by D (module docstring).
      eta_c, eta_m: SBX and polynomial-mutation distribution indices, >= 0 (20 as for GA).
      pm_min: the default per-gene mutation rate every solution gets at least, in [0, 1]
        (0.005, Srinivas & Patnaik 1994; see the module docstring).
    """

    k1: float = 1.0
    k2: float = 0.5
    k3: float = 1.0
    k4: float = 0.5
    eta_c: float = 20.0
    eta_m: float = 20.0
    pm_min: float = 0.005


def population_statistics(fitness):
    """(f_min, f_avg) of a population: the best value and the mean of the finite values."""
    return jnp.min(fitness), finite_mean(fitness)


def adaptive_probability(f, f_min, f_avg, k_scaled, k_constant):
    """Srinivas & Patnaik (1994) for minimisation (module docstring).

    ``k_scaled (f - f_min) / (f_avg - f_min)`` where ``f <= f_avg``, else ``k_constant``; the
    ratio is 1 where ``f_avg - f_min`` is not a positive finite number (the division guard).
    Used with (f', k1, k3) for pc and (f, k2, k4) for pm.
    """
    spread = f_avg - f_min
    ok = jnp.isfinite(spread) & (spread > 0)
    ratio = jnp.where(ok, (f - f_min) / jnp.where(ok, spread, 1.0), 1.0)
    return jnp.where(f <= f_avg, k_scaled * ratio, k_constant)


def init(config: Config, key, problem, params: Params) -> State:
    """The common uniform initial population (N evaluations)."""
    return genetic_init(config, key, problem, params)


def step(config: Config, key, state: State, problem, params: Params):
    """One generation with adaptive pc / pm: N children evaluated, elitism."""
    f_min, f_avg = population_statistics(state.fitness)

    def crossover_probability(parent_fitness):  # [P, 2] -> [P]
        better = jnp.min(parent_fitness, axis=1)  # f': the better parent (lower value)
        return adaptive_probability(better, f_min, f_avg, params.k1, params.k3)

    def mutation_probability(parent_fitness):  # [M] -> [M]
        pm = adaptive_probability(parent_fitness, f_min, f_avg, params.k2, params.k4)
        # per-bit rate -> per-gene probability: / D (module docstring), then the floor
        return jnp.maximum(pm / problem.num_dims, params.pm_min)

    return genetic_step(config, key, state, problem, params, crossover_probability,
                        mutation_probability)


SPEC = AlgorithmSpec(
    name="iga",
    label="IGA",
    config_type=Config,
    params_type=Params,
    init=init,
    step=step,
    choices={},
    ranges={**{k: Range(0.0, 1.0) for k in ("k1", "k2", "k3", "k4")},
            "eta_c": Range(0.0), "eta_m": Range(0.0), "pm_min": Range(0.0, 1.0)},
    description="GA with Srinivas & Patnaik (1994) adaptive crossover / mutation probabilities",
    defaults=("k1 = k3 = 1, k2 = k4 = 0.5 (per gene: / D), pm_min = 0.005 (Srinivas & Patnaik "
              "1994); eta_c = eta_m = 20 as GA."),
)
make = SPEC.make
