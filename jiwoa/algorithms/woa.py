"""WOA: the standard whale optimisation algorithm (Mirjalili & Lewis 2016; paper section 2).

Per whale and step: r1, r2, p ~ U(0,1), l ~ U(-1,1), b = 1; A = 2 a r1 - a, C = 2 r2,
a = 2 (1 - t/T) for t = 0..T-1; X_rand a random member of the population; all whales move
synchronously from the positions of step t; positions are clipped to the box; the best position
found so far is kept (as in Mirjalili's reference code). The move itself is ``jiwoa.ops.whale.whale_move``,
shared with IWOA: WOA is the whale family with all four of IWOA's changes switched off.
"""

from jiwoa.algorithms._spec import AlgorithmSpec
from jiwoa.ops.whale import (CONFIG_CHOICES, WhaleConfig, WhaleParams, check_whale_params,
                             whale_init, whale_step)

Config = WhaleConfig
Params = WhaleParams

SPEC = AlgorithmSpec(
    name="woa",
    config_type=WhaleConfig,
    params_type=WhaleParams,
    init=whale_init,
    step=whale_step,
    choices={"diagnostics": CONFIG_CHOICES["diagnostics"]},
    fixed={"init": "uniform", "coefficient": "random", "convergence": "linear", "weight": "fixed"},
    check_params=check_whale_params,
    description="whale optimisation algorithm (section 2)",
)
make = SPEC.make
