"""The one-call entry point: :func:`minimize` (returns a :class:`jiwoa.result.MinimizeResult`).

Above the algorithm registry in the house (it looks algorithms up by name), so that
:mod:`jiwoa.core` stays a leaf below every algorithm.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import numpy as np

from jiwoa import algorithms, compilation, host, sharding, stopping
from jiwoa.core import box_problem, resolve_dtype, run_trials
from jiwoa.result import MinimizeResult

__all__ = ["MinimizeResult", "minimize", "default_algorithm", "AUTO_SMALL", "AUTO_LARGE",
           "AUTO_MAX_DIMS"]

# The default of minimize (algorithm="auto"), chosen from the BBOB study (configs/bbob.toml:
# every algorithm at its defaults on COCO's 24 functions x 15 instances, 2,000 D evaluations;
# benchmarks/RESULTS.md, section 20): the fraction of (run, target) pairs reached in 2-, 3-,
# 5-D is 0.87 / 0.81 / 0.77 for SHADE, 0.94 / 0.82 / 0.64 for DE, 0.84 / 0.77 / 0.67 for
# CMA-ES (SHADE leads in 5-D and stays close to DE below, where DE then falls away); in 10-D
# and 20-D CMA-ES leads (0.62 / 0.55 against SHADE's 0.61 / 0.43). IWOA, the paper's
# algorithm, is last from 3-D on.
AUTO_SMALL = "shade"
AUTO_LARGE = "cmaes"
AUTO_MAX_DIMS = 5


def default_algorithm(num_dims: int) -> str:
    """The algorithm ``minimize(algorithm="auto")`` runs in ``num_dims`` dimensions: SHADE up
    to :data:`AUTO_MAX_DIMS` dimensions, CMA-ES above (the BBOB study's leaders)."""
    return AUTO_SMALL if int(num_dims) <= AUTO_MAX_DIMS else AUTO_LARGE


def minimize(
    fun: Callable,
    bounds: Any,
    algorithm: str = "auto",
    population_size: int | None = None,
    num_steps: int = 500,
    num_trials: int = 1,
    seed: int = 0,
    dtype: Any = None,
    compile: str = "auto",
    *,
    objective: str = "auto",
    target: float | None = None,
    max_evals: int | None = None,
    max_time: float | None = None,
    stall: tuple[int, float] | None = None,
    callback: Callable[[int, np.ndarray], Any] | None = None,
    progress: bool = False,
    **options: Any,
) -> MinimizeResult:
    """Minimise ``fun`` over a box with one call.

    Args:
      fun: the objective. ``objective="jax"``: the value of ONE point ``x: [num_dims] ->
        scalar`` written with ``jax.numpy`` (compiled into the run). ``"numpy"``: ``fun(X)``
        of a NumPy batch ``[n, num_dims] -> [n]``, called on the host once per evaluation of a
        step for ALL trials together. ``"python"``: ``fun(x)`` of one point, called on the
        host point by point (slow). ``"auto"`` (default) tells them apart
        (:func:`jiwoa.host.detect_objective`: a function JAX can trace is "jax"; otherwise a
        few probe calls on the host decide between "numpy" and "python").
      bounds: a sequence of ``(low, high)`` pairs, one per dimension.
      algorithm: a name from ``jiwoa.algorithms.names()``, or ``"auto"`` (default): SHADE
        up to 5 dimensions, CMA-ES above (:func:`default_algorithm`; chosen from the BBOB
        study, where they lead; IWOA, the paper's algorithm, is ``algorithm="iwoa"``). The
        result's ``algorithm`` says which one ran.
      population_size: whales (or particles, ...) per trial, in [2, 65536]; None (default):
        the algorithm's own rule (CMA-ES 4 + floor(3 ln D), every other algorithm 30).
      num_steps: iterations T >= 1 (the most a trial takes).
      num_trials: independent trials run as one batch; trial ``i`` uses ``fold_in(key(seed), i)``.
      seed: integer seed.
      dtype: "float32" (default unless x64 is on) or "float64" (needs ``JAX_ENABLE_X64=1``).
        A host objective receives points of this dtype.
      compile: "auto" (default), "fast" or "full": the XLA optimisation level
        (:mod:`jiwoa.compilation`; "auto" compiles small batches fast and big ones in full).
        With :func:`jiwoa.enable_compilation_cache` a program compiled once is loaded from
        disk in later processes (not a program that calls a host objective: JAX does not
        cache those).
      objective: "auto", "jax", "numpy" or "python" (above).
      target: stop a trial once its best is <= target (:mod:`jiwoa.stopping`).
      max_evals: stop a trial before a step that would take it past this many evaluations.
      max_time: stop every trial after this many seconds (checked between chunks of steps).
      stall: ``(k, tol)``: stop a trial once k steps pass without an improvement > tol.
      callback: ``callback(step, best)`` between chunks of steps (``best``: the best-so-far of
        every trial, ``[num_trials]``); returning True stops the run.
      progress: draw a progress bar on stderr.
      **options: the algorithm's config fields (e.g. ``weight="linear"`` for IWOA) and params
        (e.g. ``p_alpha=0.3``); an unknown name raises ValueError listing the accepted ones.

    Returns:
      a :class:`jiwoa.result.MinimizeResult`: per-trial arrays, the scipy-style ``x``,
      ``fun``, ``nfev``, ``nit``, ``success``, ``message``, and ``plot()``.

    Example:
      >>> import jax.numpy as jnp, jiwoa
      >>> res = jiwoa.minimize(lambda x: jnp.sum(x ** 2), [(-5.0, 5.0)] * 3, num_steps=100)
      >>> res.fun < 1e-6
      True
    """
    if not (algorithm == "auto" or algorithms.is_known(algorithm)):
        raise ValueError(f"unknown algorithm {algorithm!r}; accepted: auto (the default), "
                         f"{', '.join(algorithms.names())}")
    compilation.check_mode(compile)
    if objective not in host.OBJECTIVES:
        raise ValueError(f"objective must be one of {', '.join(host.OBJECTIVES)}; got "
                         f"{objective!r}")
    rules = stopping.StopRules(target=target, max_evals=max_evals, max_time=max_time,
                               stall=stall)
    if not isinstance(progress, bool):
        raise ValueError(f"progress must be True or False; got {progress!r}")
    if callback is not None and not callable(callback):
        raise TypeError(f"callback must be callable; got {type(callback).__name__}")
    box = box_problem(bounds)   # validates the bounds before anything else is looked at
    if not callable(fun):
        raise TypeError(f"fun must be callable; got {type(fun).__name__}")
    spec = algorithms.get(default_algorithm(box.num_dims) if algorithm == "auto" else algorithm)
    if population_size is None:
        population_size = spec.default_population(box.num_dims)
    optimizer, params = spec.build(population_size=population_size, num_steps=num_steps, **options)
    dt = resolve_dtype(dtype)
    lower, upper = np.asarray(box.lower), np.asarray(box.upper)
    if objective == "auto":
        objective = host.detect_objective(fun, lower, upper, dt)
    elif objective != "jax":
        host.check_host(fun, objective, lower, upper, dt)
    name = getattr(fun, "__name__", "fun")
    fitness = fun if objective == "jax" else host.host_fitness(fun, objective, lower.shape[0], dt)
    problem = dataclasses.replace(box, fitness=fitness, name=name)
    # a host objective runs on one device: its callback is called once per step, for all trials
    devices = None if objective == "jax" else sharding.trial_devices()[:1]
    chunked = rules.any or callback is not None or progress
    if chunked:
        state, trace, stop = stopping.run_until(
            optimizer, seed, problem, params, num_trials=num_trials, rules=rules,
            callback=callback, progress=progress, dtype=dt, devices=devices, compile=compile)
        stop_step, reasons = stop.step, [stopping.STOP_REASONS[int(r)] for r in stop.reason]
        messages = stopping.stop_messages(stop, rules, optimizer.num_steps)
    else:
        state, trace = run_trials(optimizer, seed, problem, params, num_trials=num_trials,
                                  dtype=dt, compile=compile, devices=devices)
        stop_step = np.full(num_trials, optimizer.num_steps, np.int32)
        reasons = ["num_steps"] * num_trials
        ran = stopping.Stop(stopped=None, reason=np.zeros(num_trials, np.int32), step=stop_step,
                            evals=np.asarray(state.num_evals), ref_best=None, since=None)
        messages = stopping.stop_messages(ran, rules, optimizer.num_steps)
    if objective != "jax":
        fitness.raise_if_failed()
    to_np = lambda tree: jax.tree_util.tree_map(np.asarray, tree)  # noqa: E731
    curve = np.asarray(trace.curve)
    best_position = np.asarray(state.best_position)
    best_fitness = np.asarray(state.best_fitness)
    num_evals = np.asarray(state.num_evals)
    stop_step = np.asarray(stop_step)
    stop_reason = np.asarray(reasons)
    trace = to_np(trace)
    if num_trials == 1:
        best_position, best_fitness, curve, num_evals, stop_step, stop_reason = (
            best_position[0], best_fitness[0], curve[0], num_evals[0], stop_step[0],
            stop_reason[0])
        trace = jax.tree_util.tree_map(lambda a: a[0], trace)
    return MinimizeResult(best_position, best_fitness, curve, num_evals, optimizer.name, trace,
                          stop_step=stop_step, stop_reason=stop_reason,
                          messages=tuple(messages), target=rules.target, objective=objective)
