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

``import jiwoa`` itself imports no jax: these names load on first use (a module
``__getattr__``, PEP 562), so that the command line (:mod:`jiwoa.cli`, which Python can only
reach through this package) answers ``--help`` without importing jax. The first of the
functions and classes above to be used loads all of them, as an eager ``import jiwoa`` did; a
module name (``jiwoa.problems``, and any other submodule such as ``jiwoa.core``) loads that
module. ``from jiwoa import minimize`` works as before. This is one of the package's three
declared deferred imports (``tests/test_house.py``, ``DEFERRED_IMPORTS``).
"""

import importlib

from jiwoa.version import __version__

__all__ = ["MinimizeResult", "Optimizer", "Problem", "Trace", "minimize", "run", "run_trials",
           "trial_keys", "algorithms", "chaos", "compilation", "problems", "schedules",
           "enable_compilation_cache", "__version__"]

# the functions and classes of __all__ -> the module each comes from
_SOURCES = {"MinimizeResult": "jiwoa.api", "minimize": "jiwoa.api",
            "enable_compilation_cache": "jiwoa.compilation", "Optimizer": "jiwoa.core",
            "Problem": "jiwoa.core", "Trace": "jiwoa.core", "run": "jiwoa.core",
            "run_trials": "jiwoa.core", "trial_keys": "jiwoa.core"}
# what an eager `import jiwoa` imported: the modules of __all__ and the sources above
_EAGER = ("jiwoa.algorithms", "jiwoa.chaos", "jiwoa.compilation", "jiwoa.problems",
          "jiwoa.schedules", "jiwoa.api", "jiwoa.core")


def __getattr__(name: str):
    """The public name ``name`` (loading the public API on first use) or the submodule
    ``jiwoa.<name>``; AttributeError otherwise."""
    if name in _SOURCES:
        # only code outside the package asks for these (a jiwoa module importing from the
        # package itself would import upward: tests/test_house.py), so loading everything
        # here cannot meet a module that is still being imported
        for module in _EAGER:
            importlib.import_module(module)
        for key, source in _SOURCES.items():
            globals()[key] = getattr(importlib.import_module(source), key)
        return globals()[name]
    if not name.startswith("_"):
        # `jiwoa.problems`, `jiwoa.core`, ...; also the check behind `from jiwoa import keys`
        # inside the package, which then imports exactly that module, as Python would
        try:
            return importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as err:
            if err.name != f"{__name__}.{name}":
                raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
