"""WOA: the standard whale optimisation algorithm (Mirjalili & Lewis 2016; paper section 2).

Per whale and step: r1, r2, p ~ U(0,1), l ~ U(-1,1), b = 1; A = 2 a r1 - a, C = 2 r2,
a = 2 (1 - t/T) for t = 0..T-1; X_rand a random member of the population; all whales move
synchronously from the positions of step t; positions are clipped to the box; the best position
found so far is kept (as in Mirjalili's reference code). The move itself is ``jiwoa.ops.whale.whale_move``,
shared with IWOA: WOA is the whale family with all four of IWOA's changes switched off.

Two readings stay open (config fields, see ``jiwoa.ops.whale.WhaleConfig``):
``coefficients="scalar"`` (default: one r1, r2 per whale, Mirjalili's code) or ``"vector"``
(r1, r2 per whale and dimension, the paper's "coefficient vectors"), and ``spiral="paper"``
(default: l ~ U(-1, 1) as the paper states) or ``"mirjalili"`` (Mirjalili's code:
l = (a2 - 1) r + 1, a2 from -1 to -2 over the run).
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
    name="woa",
    label="WOA",
    config_type=WhaleConfig,
    params_type=WhaleParams,
    init=init,
    step=step,
    family="whale",
    shared=shared_form,
    # the four IWOA switches are pinned; the reading of A and C and of l stay free
    choices={k: CONFIG_CHOICES[k] for k in ("diagnostics", "coefficients", "spiral")},
    fixed={"init": "uniform", "coefficient": "random", "convergence": "linear", "weight": "fixed"},
    ranges={"b": Range(), "p_alpha": Range(0.0, 1.0)},
    description="whale optimisation algorithm (section 2)",
    defaults="b = 1, a from 2 to 0, l ~ U(-1, 1) (the paper; Mirjalili & Lewis 2016).",
)
make = SPEC.make
