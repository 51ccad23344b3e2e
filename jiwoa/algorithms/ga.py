"""GA: a real-coded genetic algorithm with elitism (baseline of section 4).

Per generation (``jiwoa.ops.genetic``): binary tournament selection of parents (Goldberg & Deb
1991); simulated binary crossover (SBX, Deb & Agrawal 1995) of each pair with probability
``pc = 0.9`` and distribution index ``eta_c = 20``; polynomial mutation (Deb & Goyal 1996) of
each gene with probability ``pm = 1 / D`` (``mutations_per_individual / num_dims``) and index
``eta_m = 20``; children clipped to the box; the ``num_elites = 2`` best parents replace the
worst children where strictly better. pc = 0.9, pm = 1/D and eta_c = eta_m = 20 are the
customary real-coded settings of Deb (2001, Multi-Objective Optimization, ch. 4; Deb et al.
2002, NSGA-II).

Budget: init evaluates the N initial individuals; each step evaluates exactly N children (for an
odd N, ceil(N / 2) pairs are crossed and the last child is dropped unevaluated); elites keep
their fitness and are not evaluated again. So ``num_evals = N (T + 1)``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from jiwoa.algorithms._spec import AlgorithmSpec, Range
from jiwoa.ops.genetic import (GeneticConfig, GeneticInfo, GeneticState, genetic_init,
                               genetic_step)

__all__ = ["Config", "Params", "State", "StepInfo", "init", "step", "SPEC",
           "make"]

Config = GeneticConfig
State = GeneticState
StepInfo = GeneticInfo


class Params(NamedTuple):
    """Dynamic numbers of the GA (a new value never recompiles).

    Attributes:
      pc: probability that a selected pair is crossed by SBX, in [0, 1].
      eta_c: SBX distribution index (larger: children closer to their parents), >= 0.
      eta_m: polynomial-mutation distribution index, >= 0.
      mutations_per_individual: expected number of mutated genes per child; the per-gene
        probability is ``pm = mutations_per_individual / num_dims`` (1 gives Deb's pm = 1/D),
        capped at 1.
    """

    pc: float = 0.9
    eta_c: float = 20.0
    eta_m: float = 20.0
    mutations_per_individual: float = 1.0


def init(config: Config, key, problem, params: Params) -> State:
    """The common uniform initial population (N evaluations)."""
    return genetic_init(config, key, problem, params)


def step(config: Config, key, state: State, problem, params: Params):
    """One generation: N children evaluated, elitism; returns ``(state, StepInfo)``."""
    pm = jnp.minimum(params.mutations_per_individual / problem.num_dims, 1.0)
    return genetic_step(config, key, state, problem, params,
                        crossover_probability=lambda parent_fitness: params.pc,
                        mutation_probability=lambda parent_fitness: pm)


SPEC = AlgorithmSpec(
    name="ga",
    label="GA",
    config_type=Config,
    params_type=Params,
    init=init,
    step=step,
    choices={},
    ranges={"pc": Range(0.0, 1.0), "eta_c": Range(0.0), "eta_m": Range(0.0),
            "mutations_per_individual": Range(0.0)},
    description="real-coded GA: tournament, SBX, polynomial mutation, elitism",
    defaults=("pc = 0.9, eta_c = eta_m = 20, pm = 1/D, 2 elites: the customary real-coded "
              "settings (Deb 2001; Deb et al. 2002)."),
)
make = SPEC.make
