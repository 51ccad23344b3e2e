"""Batched benchmark studies: arms (algorithm + options) x problems x trials.

Each (arm, problem) cell is ONE compiled, vmapped call over all trials; every arm sees the same
trial keys, so uniform-initialised arms start from the same populations (paired samples).
Compilation is timed apart from execution (ahead of time, ``compilation.Program.compile``).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Iterable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa import algorithms, analysis, compilation, core, problems, sharding, stopping
from jiwoa.keys import sharded_trial_keys

__all__ = ["Arm", "Cell", "run_cell", "run_arm", "run_group", "run_study", "sweep_param",
           "sweep_params", "arm_level"]

# a floor for log-scale error curves: errors below it (or exactly 0) are drawn at it
ERROR_FLOOR = 1e-300


@dataclasses.dataclass(frozen=True)
class Arm:
    """One column of a study: an algorithm with its config options and params."""

    label: str
    algorithm: str
    options: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def build(self, population_size: int, num_steps: int):
        return algorithms.get(self.algorithm).build(population_size, num_steps,
                                                    **dict(self.options))


@dataclasses.dataclass
class Cell:
    """Results of one arm on one problem (host numpy)."""

    arm: str
    problem: str
    optimum: float | None
    final: np.ndarray  # [num_trials] final best-so-far
    curves: np.ndarray  # [num_trials, num_steps + 1]
    convergence: np.ndarray  # [num_trials] convergence iterations
    edbi: np.ndarray | None  # [num_trials] or None for algorithms without move statistics
    compile_s: float
    run_s: float
    opt_level: int = compilation.FULL_LEVEL  # XLA optimisation level of the program
    compile_source: str = "compiled"  # or "cache": loaded from the persistent cache
    # under stopping rules (run_arm's ``stop``), per trial: jiwoa.stopping.STOP_REASONS code,
    # steps taken, evaluations used; None without rules
    stop_reason: np.ndarray | None = None
    stop_step: np.ndarray | None = None
    stop_evals: np.ndarray | None = None

    def evals_to_target(self) -> dict:
        """Share of trials the ``target`` rule stopped, and the mean evaluations they used."""
        if self.stop_reason is None:
            return {"rate": float("nan"), "mean_evals": float("nan")}
        hit = self.stop_reason == stopping.STOP_REASONS.index("target")
        return {"rate": float(hit.mean()),
                "mean_evals": float(self.stop_evals[hit].mean()) if hit.any() else float("nan")}

    @property
    def error(self) -> np.ndarray:
        return self.final - (self.optimum or 0.0)

    def to_json(self) -> dict:
        q = analysis.curve_quantiles(np.maximum(self.curves - (self.optimum or 0.0),
                                                ERROR_FLOOR))
        out = {
            "arm": self.arm,
            "problem": self.problem,
            "optimum": self.optimum,
            "final": self.final.tolist(),
            "summary": analysis.summary(self.final),
            "error_summary": analysis.summary(self.error),
            "convergence_iterations": self.convergence.tolist(),
            "convergence_median": float(np.median(self.convergence)),
            "compile_seconds": self.compile_s,
            "run_seconds": self.run_s,
            "opt_level": self.opt_level,
            "compile_source": self.compile_source,
            "error_curve_quartiles": {"q25": q[0].tolist(), "median": q[1].tolist(),
                                      "q75": q[2].tolist()},
        }
        if self.stop_reason is not None:
            out["stop"] = {"reason": [stopping.STOP_REASONS[int(r)] for r in self.stop_reason],
                           "step": self.stop_step.tolist(), "evals": self.stop_evals.tolist(),
                           "evals_to_target": self.evals_to_target()}
        if self.edbi is not None:
            out["edbi"] = [None if np.isnan(v) else float(v) for v in self.edbi]
            finite = self.edbi[np.isfinite(self.edbi)]
            out["edbi_median"] = float(np.median(finite)) if finite.size else None
        return out


def run_cell(arm: Arm, problem_name: str, *, num_trials: int, num_steps: int,
             population_size: int, seed: int, dtype: Any = None, compile: str = "auto") -> Cell:
    """Run ``num_trials`` trials of ``arm`` on problem ``problem_name`` as one batch.

    ``compile``: "auto", "fast" or "full" (:mod:`jiwoa.compilation`)."""
    compilation.check_mode(compile)
    optimizer, params = arm.build(population_size, num_steps)
    problem = problems.get(problem_name)
    keys = sharded_trial_keys(seed, num_trials)  # over every device, padded
    prepared, params = core.prepare(optimizer, problem, params, dtype)
    level = compilation.choose_level(compile, "population",
                                     core.batch_work(optimizer, prepared, keys.shape[0]))
    compiled, info = core.run_batch_program.compile(level, optimizer, keys, prepared, params,
                                                     label=f"{arm.label} on {problem_name}")
    compile_s = info.seconds
    start = time.perf_counter()
    state, trace = jax.block_until_ready(compiled(keys, prepared, params))
    run_s = time.perf_counter() - start
    state, trace = sharding.take((state, trace), num_trials)
    curves = np.asarray(trace.curve, dtype=np.float64)
    moves = getattr(trace.info, "moves", None)
    edbi = None
    if moves is not None:
        edbi = analysis.edbi(jax.tree_util.tree_map(np.asarray, moves))
    return Cell(arm=arm.label, problem=problem_name, optimum=problem.optimum,
                final=np.asarray(state.best_fitness, dtype=np.float64), curves=curves,
                convergence=analysis.convergence_iteration(curves), edbi=edbi,
                compile_s=compile_s, run_s=run_s, opt_level=info.level,
                compile_source=info.source)


def _problem_groups(optimizer, names, params, dtype):
    """Validate every problem, then group same-dimension ones as stacks (see
    :func:`_run_problems`): ``(params, groups, stacked, problem_list)``."""
    for name in names:  # validate every member before compiling anything
        core.prepare(optimizer, problems.get(name), params, dtype)
    _, params = core.prepare(optimizer, problems.get(names[0]), params, dtype)
    dt = core.resolve_dtype(dtype)
    groups = problems.group_by_dimension(names)
    stacked = tuple(len(g) > 1 for g in groups)
    problem_list = tuple(problems.stack(g).with_dtype(dt) if len(g) > 1
                         else core.prepare(optimizer, problems.get(g[0]), params, dtype)[0]
                         for g in groups)
    return params, groups, stacked, problem_list


def _sweep_values(optimizer, params, param: str, values) -> np.ndarray:
    """The swept values as float64, each checked by the algorithm before anything compiles."""
    if param not in params._fields:
        raise ValueError(f"unknown parameter {param!r}; accepted: {', '.join(params._fields)}")
    values = np.asarray(list(values), dtype=np.float64)
    for v in values:
        if optimizer.check_params_fn is not None:
            optimizer.check_params_fn(params._replace(**{param: float(v)}))
    return values


def arm_work(optimizer, problem_names, num_trials: int, dtype: Any = None) -> float:
    """Units of work of an arm (every problem): ``core.batch_work`` summed over problems."""
    dt = core.resolve_dtype(dtype)
    return sum(core.batch_work(optimizer, problems.get(n), num_trials, dt)
               for n in problem_names)


def arm_level(arm: Arm, problem_names, *, num_trials: int, num_steps: int, population_size: int,
              compile: str = "auto", dtype: Any = None) -> int:
    """The XLA optimisation level :func:`run_arm` compiles this arm at."""
    optimizer, _ = arm.build(population_size, num_steps)
    padded = sharding.padded_count(num_trials, len(sharding.trial_devices()))
    return compilation.choose_level(compile, "population",
                                    arm_work(optimizer, tuple(problem_names), padded, dtype))


def _run_problems(optimizer, stacked: tuple[bool, ...], keys, problem_list, params):
    """Every problem x every trial in ONE program.

    ``problem_list[i]`` is a Problem, or (``stacked[i]``) a ``problems.stack`` of same-dimension
    problems that ``lax.map`` runs one after the other: inside each iteration the function index
    is a scalar, so ``lax.switch`` evaluates only that function (under ``vmap`` it would
    evaluate all of them), while the trials stay a vmapped batch.
    """
    outs = []
    for is_stack, problem in zip(stacked, problem_list):
        if is_stack:
            outs.append(jax.lax.map(lambda p: core.run_batch(optimizer, keys, p, params),
                                    problem))
        else:
            outs.append(core.run_batch(optimizer, keys, problem, params))
    return tuple(outs)


run_problems_program = compilation.Program(_run_problems, static_argnums=(0, 1),
                                           name="run_arm")


def _run_problems_stopped(optimizer, stacked: tuple[bool, ...], per_step: int, keys,
                          problem_list, params, values_list):
    """:func:`_run_problems` under stopping rules (``values_list``: the rules' values of each
    group, stacked like its problems: every function has its own target)."""
    outs = []
    for is_stack, problem, values in zip(stacked, problem_list, values_list):
        if is_stack:
            outs.append(jax.lax.map(lambda pv: stopping.run_batch_stopped(
                optimizer, keys, pv[0], params, pv[1], per_step), (problem, values)))
        else:
            outs.append(stopping.run_batch_stopped(optimizer, keys, problem, params, values,
                                                   per_step))
    return tuple(outs)


run_problems_stopped_program = compilation.Program(_run_problems_stopped,
                                                   static_argnums=(0, 1, 2),
                                                   name="run_arm_stopped")


def _rule_values(stop: stopping.StopRules, group, dtype) -> tuple:
    """The rules' values of one group of functions; ``stop.target`` is an error f - f*, so each
    function's target is its optimum plus it."""
    rows = []
    for name in group:
        optimum = problems.get(name).optimum
        if stop.target is not None and optimum is None:
            raise ValueError(f"a target error needs a known optimum; {name} has none")
        absolute = dataclasses.replace(stop, target=None if stop.target is None
                                       else float(optimum) + stop.target)
        rows.append(absolute.values(dtype))
    if len(group) == 1:
        return rows[0]
    return tuple(np.stack(leaves) for leaves in zip(*rows))


def run_arm(arm: Arm, problem_names, *, num_trials: int, num_steps: int, population_size: int,
            seed: int, dtype: Any = None, compile: str = "auto",
            stop: stopping.StopRules | None = None) -> list[Cell]:
    """All problems of one arm as ONE compiled call (same-dimension problems stacked).

    One XLA program per arm compiles much faster than one per problem (XLA shares the work of
    the repeated optimizer code: three 2-4-D problems compile in 2.7 s together against 4.6 s
    apart). Every problem sees the same trial keys. The program's compile and run seconds are
    attributed to the cells in proportion to their number of problems (``Cell.compile_s`` /
    ``run_s`` sum to the arm's totals). ``compile``: "auto", "fast" or "full"
    (:mod:`jiwoa.compilation`; "auto" judges the work of the whole arm).

    ``stop``: per-trial stopping rules (:class:`jiwoa.stopping.StopRules`; ``target`` is an
    ERROR f - f*, the same for every function; ``max_time`` is refused: a study's numbers must
    not depend on the machine's speed). The cells then record each trial's stop.
    """
    compilation.check_mode(compile)
    names = tuple(problem_names)
    optimizer, params = arm.build(population_size, num_steps)
    params, groups, stacked, problem_list = _problem_groups(optimizer, names, params, dtype)
    keys = sharded_trial_keys(seed, num_trials)  # over every device, padded
    level = compilation.choose_level(compile, "population",
                                     arm_work(optimizer, names, keys.shape[0], dtype))
    if stop is not None and stop.any:
        if stop.max_time is not None:
            raise ValueError("max_time is not accepted in a study: its numbers would depend on "
                             "the machine's speed")
        first, _ = core.prepare(optimizer, problems.get(names[0]), params, dtype)
        initial, per_step = stopping.evals_per_step(optimizer, first, params)
        stopping.check_budget(stop, initial, optimizer.name)
        dt = core.resolve_dtype(dtype)
        values_list = tuple(_rule_values(stop, g, dt) for g in groups)
        compiled, info = run_problems_stopped_program.compile(
            level, optimizer, stacked, per_step, keys, problem_list, params, values_list,
            label=arm.label)
        args = (keys, problem_list, params, values_list)
    else:
        stop = None
        compiled, info = run_problems_program.compile(level, optimizer, stacked, keys,
                                                      problem_list, params, label=arm.label)
        args = (keys, problem_list, params)
    compile_s = info.seconds
    start = time.perf_counter()
    outs = jax.block_until_ready(compiled(*args))
    run_s = time.perf_counter() - start
    # the trial axis: 0 for a lone problem, 1 under a stack's lax.map
    outs = tuple(sharding.take(out, num_trials, axis=1 if is_stack else 0)
                 for out, is_stack in zip(outs, stacked))
    cells = []
    share = 1.0 / len(names)
    for group, is_stack, out in zip(groups, stacked, outs):
        state, trace = out[0], out[1]
        stops = None if stop is None else jax.tree_util.tree_map(np.asarray, out[2])
        curves = np.asarray(trace.curve, dtype=np.float64)
        final = np.asarray(state.best_fitness, dtype=np.float64)
        moves = getattr(trace.info, "moves", None)
        moves = None if moves is None else jax.tree_util.tree_map(np.asarray, moves)
        if not is_stack:
            curves, final = curves[None], final[None]
            moves = None if moves is None else jax.tree_util.tree_map(lambda a: a[None], moves)
            stops = None if stops is None else jax.tree_util.tree_map(lambda a: a[None], stops)
        for g, name in enumerate(group):
            edbi = None if moves is None else analysis.edbi(
                jax.tree_util.tree_map(lambda a: a[g], moves))
            extra = {} if stops is None else {"stop_reason": stops.reason[g],
                                              "stop_step": stops.step[g],
                                              "stop_evals": stops.evals[g]}
            cells.append(Cell(arm=arm.label, problem=name, optimum=problems.get(name).optimum,
                              final=final[g], curves=curves[g],
                              convergence=analysis.convergence_iteration(curves[g]), edbi=edbi,
                              compile_s=compile_s * share, run_s=run_s * share,
                              opt_level=info.level, compile_source=info.source, **extra))
    order = {n: i for i, n in enumerate(names)}
    return sorted(cells, key=lambda c: order[c.problem])


def run_group(arm: Arm, problem_names, *, num_trials: int, num_steps: int,
              population_size: int, seed: int, dtype: Any = None,
              compile: str = "auto") -> list[Cell]:
    """Problems of ONE dimension as one compiled call (see :func:`run_arm`)."""
    names = tuple(problem_names)
    dims = {problems.get(n).num_dims for n in names}
    if len(dims) != 1:
        raise ValueError(f"run_group needs problems of one dimension; got {sorted(dims)}")
    return run_arm(arm, names, num_trials=num_trials, num_steps=num_steps,
                   population_size=population_size, seed=seed, dtype=dtype, compile=compile)


def run_study(arms: Iterable[Arm], problem_names: Iterable[str], *, num_trials: int,
              num_steps: int, population_size: int, seed: int = 0, dtype: Any = None,
              progress: Callable[[str], None] | None = None,
              compile: str = "auto") -> dict[tuple[str, str], Cell]:
    """Every arm on every problem; returns ``{(arm_label, problem): Cell}``."""
    compilation.check_mode(compile)
    arms = list(arms)
    problem_names = list(problem_names)
    out = {}
    for name in problem_names:
        for arm in arms:
            if progress is not None:
                progress(f"{arm.label} on {name}")
            out[(arm.label, name)] = run_cell(arm, name, num_trials=num_trials,
                                              num_steps=num_steps,
                                              population_size=population_size, seed=seed,
                                              dtype=dtype, compile=compile)
    return out


def sweep_param(arm: Arm, problem_name: str, param: str, values: Iterable[float], *,
                num_trials: int, num_steps: int, population_size: int, seed: int = 0,
                dtype: Any = None, compile: str = "auto") -> np.ndarray:
    """Final best values for each value of one Param, as ONE compiled call (vmap over the Param).

    Returns ``[len(values), num_trials]``; every value sees the same trial keys. ``compile``:
    "auto", "fast" or "full" (:mod:`jiwoa.compilation`).
    """
    compilation.check_mode(compile)
    optimizer, params = arm.build(population_size, num_steps)
    values = _sweep_values(optimizer, params, param, values)
    problem = problems.get(problem_name)
    keys = sharded_trial_keys(seed, num_trials)  # over every device, padded
    prepared, params = core.prepare(optimizer, problem, params, dtype)
    grid = jnp.asarray(values, prepared.dtype)
    level = compilation.choose_level(
        compile, "population", len(values) * core.batch_work(optimizer, prepared, keys.shape[0]))
    out = sweep_program(level, optimizer, param, keys, prepared, params, grid)
    return np.asarray(sharding.take(out, num_trials, axis=1), dtype=np.float64)


def _sweep_batch(optimizer, param: str, keys, problem, params, grid):
    """Final best values ``[len(grid), num_trials]`` with Param ``param`` set to each grid value."""

    def one(value):
        state, _ = core.run_batch(optimizer, keys, problem, params._replace(**{param: value}))
        return state.best_fitness

    return jax.vmap(one)(grid)


sweep_program = compilation.Program(_sweep_batch, static_argnums=(0, 1), name="sweep_param")


def _sweep_problems(optimizer, param: str, stacked: tuple[bool, ...], keys, problem_list,
                    params, grid):
    """:func:`_sweep_batch` of every problem in ONE program (same-dimension problems stacked
    and run one after the other by ``lax.map``, as in :func:`_run_problems`)."""
    outs = []
    for is_stack, problem in zip(stacked, problem_list):
        if is_stack:
            outs.append(jax.lax.map(
                lambda p: _sweep_batch(optimizer, param, keys, p, params, grid), problem))
        else:
            outs.append(_sweep_batch(optimizer, param, keys, problem, params, grid)[None])
    return tuple(outs)


sweep_problems_program = compilation.Program(_sweep_problems, static_argnums=(0, 1, 2),
                                             name="sweep_params")


def sweep_params(arm: Arm, problem_names, param: str, values: Iterable[float], *,
                 num_trials: int, num_steps: int, population_size: int, seed: int = 0,
                 dtype: Any = None, compile: str = "auto") -> dict[str, np.ndarray]:
    """:func:`sweep_param` on several problems as ONE compiled call (one program compiles much
    faster than one per problem): ``{name: [len(values), num_trials]}``, the same numbers as
    :func:`sweep_param` problem by problem (to float rounding)."""
    compilation.check_mode(compile)
    names = tuple(problem_names)
    optimizer, params = arm.build(population_size, num_steps)
    values = _sweep_values(optimizer, params, param, values)
    params, groups, stacked, problem_list = _problem_groups(optimizer, names, params, dtype)
    dt = core.resolve_dtype(dtype)
    keys = sharded_trial_keys(seed, num_trials)  # over every device, padded
    grid = jnp.asarray(values, dt)
    level = compilation.choose_level(
        compile, "population", len(values) * arm_work(optimizer, names, keys.shape[0], dt))
    compiled, _ = sweep_problems_program.compile(level, optimizer, param, stacked, keys,
                                                 problem_list, params, grid,
                                                 label=f"{param} sweep")
    outs = compiled(keys, problem_list, params, grid)
    result = {}
    for group, out in zip(groups, outs):
        out = np.asarray(sharding.take(out, num_trials, axis=2), dtype=np.float64)
        for g, name in enumerate(group):
            result[name] = out[g]
    return result
