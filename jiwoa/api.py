"""The one-call entry point: :func:`minimize` and its :class:`MinimizeResult`.

Above the algorithm registry in the house (it looks algorithms up by name), so that
:mod:`jiwoa.core` stays a leaf below every algorithm.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import numpy as np

from jiwoa import algorithms, compilation
from jiwoa.core import Problem, resolve_dtype, run_trials, validate_bounds

__all__ = ["MinimizeResult", "minimize"]


class MinimizeResult(NamedTuple):
    """What :func:`minimize` returns (numpy arrays, on the host).

    Attributes:
      best_position: ``[num_dims]``, or ``[num_trials, num_dims]`` when ``num_trials > 1``.
      best_fitness: scalar, or ``[num_trials]``.
      curve: best-so-far per step including the initial population, ``[num_steps + 1]`` or
        ``[num_trials, num_steps + 1]``.
      num_evals: fitness evaluations per trial.
      algorithm: the algorithm's name.
      trace: the full :class:`Trace` (numpy), for diagnostics.
    """

    best_position: np.ndarray
    best_fitness: np.ndarray
    curve: np.ndarray
    num_evals: np.ndarray
    algorithm: str
    trace: Any


def minimize(
    fun: Callable[[jax.Array], jax.Array],
    bounds: Any,
    algorithm: str = "iwoa",
    population_size: int = 30,
    num_steps: int = 500,
    num_trials: int = 1,
    seed: int = 0,
    dtype: Any = None,
    compile: str = "auto",
    **options: Any,
) -> MinimizeResult:
    """Minimise ``fun`` over a box with one call.

    Args:
      fun: fitness of ONE point ``x: [num_dims] -> scalar``, written with ``jax.numpy``.
      bounds: a sequence of ``(low, high)`` pairs, one per dimension.
      algorithm: a name from ``jiwoa.algorithms.names()``.
      population_size: whales (or particles, ...) per trial, in [2, 65536].
      num_steps: iterations T >= 1.
      num_trials: independent trials run as one batch; trial ``i`` uses ``fold_in(key(seed), i)``.
      seed: integer seed.
      dtype: "float32" (default unless x64 is on) or "float64" (needs ``JAX_ENABLE_X64=1``).
      compile: "auto" (default), "fast" or "full": the XLA optimisation level
        (:mod:`jiwoa.compilation`; "auto" compiles small batches fast and big ones in full).
        With :func:`jiwoa.enable_compilation_cache` a program compiled once is loaded from
        disk in later processes.
      **options: the algorithm's config fields (e.g. ``weight="linear"`` for IWOA) and params
        (e.g. ``p_alpha=0.3``); an unknown name raises ValueError listing the accepted ones.

    Example:
      >>> import jax.numpy as jnp, jiwoa
      >>> res = jiwoa.minimize(lambda x: jnp.sum(x ** 2), [(-5.0, 5.0)] * 3, num_steps=100)
      >>> float(res.best_fitness) < 1e-6
      True
    """
    spec = algorithms.get(algorithm)
    compilation.check_mode(compile)
    try:
        pairs = [tuple(b) for b in bounds]
    except TypeError as err:
        raise ValueError("bounds must be a sequence of (low, high) pairs") from err
    if not pairs or any(len(p) != 2 for p in pairs):
        raise ValueError("bounds must be a non-empty sequence of (low, high) pairs")
    try:
        arr = np.asarray(pairs, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"bounds must hold numbers; got {bounds!r}") from err
    lower, upper = validate_bounds(arr[:, 0], arr[:, 1])
    if not callable(fun):
        raise TypeError(f"fun must be callable; got {type(fun).__name__}")
    optimizer, params = spec.build(population_size=population_size, num_steps=num_steps, **options)
    dt = resolve_dtype(dtype)
    problem = Problem(fitness=fun, lower=lower, upper=upper, name=getattr(fun, "__name__", "fun"))
    state, trace = run_trials(optimizer, seed, problem, params, num_trials=num_trials, dtype=dt,
                              compile=compile)
    curve = np.asarray(trace.curve)
    to_np = lambda tree: jax.tree_util.tree_map(np.asarray, tree)  # noqa: E731
    best_position = np.asarray(state.best_position)
    best_fitness = np.asarray(state.best_fitness)
    num_evals = np.asarray(state.num_evals)
    trace = to_np(trace)
    if num_trials == 1:
        best_position, best_fitness, curve, num_evals = (
            best_position[0], best_fitness[0], curve[0], num_evals[0])
        trace = jax.tree_util.tree_map(lambda a: a[0], trace)
    return MinimizeResult(best_position, best_fitness, curve, num_evals, optimizer.name, trace)

