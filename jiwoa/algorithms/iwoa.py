"""IWOA: the improved whale optimisation algorithm of the paper (section 3).

Four changes to WOA, each a config switch so that any one can be ablated:

* ``init="tent"``: Tent chaotic initialisation, guarded against the floating-point collapse
  (section 3.1, ``jiwoa.chaos``);
* ``coefficient="nonlinear"``: C = 2 - (t/T)^3 (section 3.2);
* ``convergence="cosine"``: alpha = 2 cos(pi t / 2T) with probability P_alpha, else
  2 n^2 sin(pi n) (section 3.3);
* ``weight="adaptive"``: the inertia weight gamma = cos(pi t / 2T + 1) + 1 in the update rule
  (section 3.4); "linear" and "fixed" are Table 4.1's alternatives.

With ``init="uniform", coefficient="random", convergence="linear", weight="fixed"`` it is WOA,
draw for draw.

``coefficients="vector"`` draws r1 per whale and dimension (A is [N, D]); IWOA's C(t) is
deterministic and the same for every coordinate, so for IWOA the vector reading changes A
only. ``spiral="mirjalili"`` takes l from Mirjalili's code instead of U(-1, 1). Both are
documented in ``jiwoa.ops.whale.WhaleConfig``.
"""

from jiwoa.algorithms._spec import AlgorithmSpec, Range
from jiwoa.ops.whale import (CONFIG_CHOICES, WhaleConfig, WhaleInfo, WhaleParams, WhaleState,
                             shared_form, whale_init, whale_step)

__all__ = ["Config", "Params", "State", "StepInfo", "init", "step", "SPEC", "make"]

Config = WhaleConfig
Params = WhaleParams
State = WhaleState
StepInfo = WhaleInfo
init = whale_init
step = whale_step

SPEC = AlgorithmSpec(
    name="iwoa",
    label="IWOA",
    config_type=WhaleConfig,
    params_type=WhaleParams,
    init=init,
    step=step,
    family="whale",
    shared=shared_form,
    choices=CONFIG_CHOICES,
    ranges={"b": Range(), "p_alpha": Range(0.0, 1.0)},
    description="improved whale optimisation algorithm (section 3)",
    defaults=("b = 1 (the paper); the paper gives no P_alpha."),
    tuned={"p_alpha": "0.7, the best mean rank of median final error over F1-F9 in a sweep "
                      "of 0, 0.1, ..., 1 (30 trials x 500 steps, float64; `jiwoa reproduce` "
                      "repeats the sweep)"},
)
make = SPEC.make
