"""jiwoa: batched JAX whale optimisation (IWOA, WOA and baselines), benchmark functions and
UAV path planning.

The public API, re-exported::

    jiwoa.minimize(fun, bounds, algorithm="iwoa", ...)      # one-line entry point
    jiwoa.run(optimizer, key, problem, params)              # one trial, lax.scan
    jiwoa.run_trials(optimizer, seed, problem, params, num_trials=50)  # jit(vmap(run))
    jiwoa.Problem, jiwoa.Optimizer, jiwoa.Trace, jiwoa.MinimizeResult
    jiwoa.algorithms.names() / .get(name)
    jiwoa.problems.names() / .get(name)
    jiwoa.chaos.tent(key, shape)
    jiwoa.schedules
    jiwoa.enable_compilation_cache(path=None)               # keep compiled programs on disk
"""

from jiwoa import algorithms, chaos, compilation, problems, schedules
from jiwoa.api import MinimizeResult, minimize
from jiwoa.compilation import enable_compilation_cache
from jiwoa.core import Optimizer, Problem, Trace, run, run_trials, trial_keys
from jiwoa.version import __version__


__all__ = ["MinimizeResult", "Optimizer", "Problem", "Trace", "minimize", "run", "run_trials",
           "trial_keys", "algorithms", "chaos", "compilation", "problems", "schedules",
           "enable_compilation_cache", "__version__"]
