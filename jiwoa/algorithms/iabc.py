"""IABC: the gbest-guided artificial bee colony (GABC) of Zhu & Kwong (2010).

ABC (:mod:`jiwoa.algorithms.abc`) with the neighbour move of Zhu & Kwong (2010, eq. 5)::

    v_ij = x_ij + phi_ij (x_ij - x_kj) + psi_ij (y_j - x_ij),  phi ~ U(-1, 1), psi ~ U(0, C)

in one random coordinate j, where y is the best point found so far (updated after the
employed phase, so the onlookers follow the newest best) and C = 1.5, the value Zhu & Kwong
recommend. It is used in both the employed and the onlooker phase; scouts, greedy selection,
onlooker probabilities and the budget (exactly N evaluations per step) are ABC's, see
:mod:`jiwoa.ops.bees`. The paper's "improved ABC" (section 6) is read as GABC (jiwoa's reading).
"""

from __future__ import annotations

from typing import NamedTuple


from jiwoa.algorithms._spec import AlgorithmSpec, Range
from jiwoa.ops import bees

__all__ = ["Config", "Params", "State", "StepInfo", "init", "step", "SPEC", "make"]


Config = bees.BeeConfig   # population_size N (>= 3), num_steps T


class Params(NamedTuple):
    """Dynamic numbers of IABC.

    Attributes:
      limit_factor: abandonment threshold ``limit = limit_factor * SN * D`` (1.0: Karaboga's
        SN * D, also used by Zhu & Kwong). Must be >= 0.
      c: upper end C of psi ~ U(0, C), the pull towards the best point; 1.5 (Zhu & Kwong 2010,
        who found C = 1.5 best among the values they tried). Must be finite and >= 0; 0 is ABC.
    """

    limit_factor: float = 1.0
    c: float = 1.5


State = bees.BeeState
StepInfo = bees.BeeInfo


def init(config: Config, key, problem, params) -> State:
    """N uniform points (the shared initial population); the first SN are the food sources."""
    return bees.bee_init(config, key, problem)


def step(config: Config, key, state: State, problem, params):
    """One GABC cycle: scout decision, employed phase, onlooker phase (gbest-guided moves)."""
    return bees.bee_step(config, key, state, problem, params.limit_factor, c=params.c)


SPEC = AlgorithmSpec(
    name="iabc",
    label="IABC",
    config_type=Config,
    params_type=Params,
    init=init,
    step=step,
    choices={},
    ranges={"limit_factor": Range(0.0, note="limit = limit_factor * SN * D"),
            "c": Range(0.0, note="psi ~ U(0, c)")},
    description="gbest-guided artificial bee colony (Zhu & Kwong 2010)",
    defaults="limit = SN x D (Karaboga 2005), C = 1.5 (Zhu & Kwong 2010).",
)
make = SPEC.make
