"""ABC: Karaboga's artificial bee colony (Karaboga 2005; Karaboga & Basturk 2007).

A colony of N bees tends SN = ceil(N / 2) food sources (SN = N / 2 for the usual even N; an
odd N gets one more employed bee than onlookers). One step is one cycle of Karaboga's
algorithm and evaluates exactly N points:

* scout phase (of the previous cycle): the source with the largest trial counter, if that
  counter exceeds ``limit``, is abandoned; a uniform random point of the box takes the place
  of its employed candidate below, so it is evaluated within the budget and replaces the
  source unconditionally (trial counter reset to 0). At most one scout per cycle.
* employed phase (SN evaluations): for each source i, ``v_ij = x_ij + phi (x_ij - x_kj)`` in
  ONE random coordinate j, with a random partner k != i and phi ~ U(-1, 1), clipped to the
  box; greedy selection; the trial counter is reset on success, else raised by 1.
* onlooker phase (N - SN evaluations): the onlookers choose sources with replacement with
  probability ``fit_i / sum fit``, ``fit = 1 / (1 + f)`` for f >= 0 and ``1 + |f|`` otherwise,
  and make the same neighbour move; the best candidate per chosen source competes with it.

``limit = limit_factor * SN * D``, default ``SN * D`` (Karaboga & Basturk 2008; Karaboga &
Akay 2009; Karaboga's reference code hard-codes limit = 100). ``State.positions`` is
``[sources; the onlookers' last candidates]``. The phases, the budget accounting and every
deviation from the reference code are documented in :mod:`jiwoa.ops.bees`.
"""

from __future__ import annotations

from typing import NamedTuple

from jiwoa.algorithms._spec import AlgorithmSpec, Range
from jiwoa.ops import bees

__all__ = ["Config", "Params", "State", "StepInfo", "init", "step", "SPEC", "make"]


Config = bees.BeeConfig   # population_size N (>= 3), num_steps T


class Params(NamedTuple):
    """Dynamic numbers of ABC.

    Attributes:
      limit_factor: a source is abandoned once its trial counter exceeds
        ``limit = limit_factor * SN * D``; 1.0 gives Karaboga's limit = SN * D. Must be >= 0.
    """

    limit_factor: float = 1.0


State = bees.BeeState
StepInfo = bees.BeeInfo


def init(config: Config, key, problem, params) -> State:
    """N uniform points (the shared initial population); the first SN are the food sources."""
    return bees.bee_init(config, key, problem)


def step(config: Config, key, state: State, problem, params):
    """One ABC cycle: scout decision, employed phase, onlooker phase."""
    return bees.bee_step(config, key, state, problem, params.limit_factor, c=None)


SPEC = AlgorithmSpec(
    name="abc",
    label="ABC",
    config_type=Config,
    params_type=Params,
    init=init,
    step=step,
    choices={},
    ranges={"limit_factor": Range(0.0, note="limit = limit_factor * SN * D")},
    description="artificial bee colony (Karaboga 2005)",
    defaults="limit = SN x D (limit_factor 1; Karaboga 2005).",
)
make = SPEC.make
