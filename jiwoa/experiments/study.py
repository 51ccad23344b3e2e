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
import numpy as np

from jiwoa import (algorithms, analysis, compilation, core, pipeline, problems, sharding,
                   stopping)
from jiwoa.experiments.families import (Family, family_calls, family_padding, family_stacks,
                                        layout_for, map_slots)
from jiwoa.keys import sharded_trial_keys

__all__ = ["Arm", "ArmJob", "Cell", "Family", "arm_job", "layout_for", "family_calls",
           "family_stacks", "family_padding", "map_slots",
           "validated_params", "run_cell", "run_arm", "run_group", "run_study", "arm_level",
           "arm_work"]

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


def validated_params(optimizer, names, params, dtype):
    """Every problem validated (before anything compiles); the params in the run dtype."""
    for name in names:
        core.prepare(optimizer, problems.get(name), params, dtype)
    return core.prepare(optimizer, problems.get(names[0]), params, dtype)[1]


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


def _run_problems(optimizer, padded, keys, stacks, params):
    """Every slot of every family stack x every trial in ONE program (:func:`map_slots`;
    the trials of a slot are one vmapped batch; ``padded``: :func:`family_padding`)."""
    return tuple(map_slots(lambda p: core.run_batch(optimizer, keys, p, params), stack,
                           padded=pad) for stack, pad in zip(stacks, padded))


run_problems_program = compilation.Program(_run_problems, static_argnums=(0, 1),
                                           name="run_arm")


def _run_problems_stopped(optimizer, per_step: int, padded, keys, stacks, params, values_list):
    """:func:`_run_problems` under stopping rules (``values_list``: the rules' values of each
    stack, one row per slot: every function has its own target)."""
    def run(pv):
        return stopping.run_batch_stopped(optimizer, keys, pv[0], params, pv[1], per_step)

    return tuple(map_slots(run, (stack, values), active=lambda pv: pv[0].data.active,
                           padded=pad)
                 for stack, values, pad in zip(stacks, values_list, padded))


run_problems_stopped_program = compilation.Program(_run_problems_stopped,
                                                   static_argnums=(0, 1, 2),
                                                   name="run_arm_stopped")


def _rule_values(stop: stopping.StopRules, chunk, slots: int, dtype) -> tuple:
    """The rules' values of one stack's slots (padding slots repeat the first row, or hold the
    rules without a target); ``stop.target`` is an error f - f*, so each function's target is
    its optimum plus it."""
    rows = []
    for name in chunk:
        optimum = problems.get(name).optimum
        if stop.target is not None and optimum is None:
            raise ValueError(f"a target error needs a known optimum; {name} has none")
        absolute = dataclasses.replace(stop, target=None if stop.target is None
                                       else float(optimum) + stop.target)
        rows.append(absolute.values(dtype))
    pad = rows[0] if rows else dataclasses.replace(
        stop, target=None if stop.target is None else 0.0).values(dtype)
    rows += [pad] * (slots - len(rows))
    return tuple(np.stack(leaves) for leaves in zip(*rows))


@dataclasses.dataclass
class ArmJob:
    """One arm of a study, ready to compile and run (:func:`arm_job`): the program, its level
    and arguments of every call. :meth:`prefetch` queues the program on the background
    compiler (:mod:`jiwoa.pipeline`), :meth:`run` compiles (or takes it) and runs it."""

    arm: Arm
    names: tuple[str, ...]
    program: compilation.Program
    level: int
    static: tuple
    args: list
    calls: list
    num_trials: int
    stopped: bool

    def prefetch(self) -> None:
        pipeline.prefetch(self.program, self.level, *self.static, *self.args[0],
                          label=self.arm.label)

    def run(self) -> list[Cell]:
        compiled, info = pipeline.compile(self.program, self.level, *self.static,
                                          *self.args[0], label=self.arm.label)
        start = time.perf_counter()
        results = [jax.block_until_ready(compiled(*a)) for a in self.args]
        run_s = time.perf_counter() - start
        return _arm_cells(self, results, info, run_s)


def arm_job(arm: Arm, problem_names, *, num_trials: int, num_steps: int, population_size: int,
            seed: int, dtype: Any = None, compile: str = "auto",
            stop: stopping.StopRules | None = None,
            layout: tuple[Family, ...] | None = None, shared: bool = False) -> ArmJob:
    """Validate an arm and build the arguments of its program (:func:`run_arm`), compiling
    nothing: bad input raises here, before any program is traced. ``shared``: compile the
    algorithm's shared form (:meth:`jiwoa.algorithms.AlgorithmSpec.shared_form`: WOA's and
    IWOA's variants as data, one program for several arms; the same numbers), worth it when
    another arm of the same form and shapes runs in the process."""
    compilation.check_mode(compile)
    names = tuple(problem_names)
    optimizer, params = arm.build(population_size, num_steps)
    params = validated_params(optimizer, names, params, dtype)
    own = layout is None
    layout = layout_for(names) if own else tuple(layout)
    calls = family_calls(names, layout)
    # a layout given to share a program between studies keeps the padding test in every
    # family (the studies' calls pad differently); a study's own layout needs it where it pads
    padded = family_padding(calls, layout) if own else (True,) * len(layout)
    keys = sharded_trial_keys(seed, num_trials)  # over every device, padded
    level = compilation.choose_level(compile, "population",
                                     arm_work(optimizer, names, keys.shape[0], dtype))
    dt = core.resolve_dtype(dtype)
    stacks = [family_stacks(call, dt, layout) for call in calls]
    per_step = None
    if stop is not None and stop.any:
        if stop.max_time is not None:
            raise ValueError("max_time is not accepted in a study: its numbers would depend on "
                             "the machine's speed")
        first, _ = core.prepare(optimizer, problems.get(names[0]), params, dtype)
        initial, per_step = stopping.evals_per_step(optimizer, first, params)
        stopping.check_budget(stop, initial, optimizer.name)
    if shared:   # the program of the algorithm's family (WOA, IWOA: variants as data)
        optimizer, params = algorithms.get(arm.algorithm).shared_form(optimizer, params)
    if per_step is not None:
        args = [(keys, st, params, tuple(_rule_values(stop, chunk, f.slots, dt)
                                         for f, chunk in zip(layout, call)))
                for call, st in zip(calls, stacks)]
        return ArmJob(arm, names, run_problems_stopped_program, level,
                      (optimizer, per_step, padded),
                      args, calls, num_trials, True)
    return ArmJob(arm, names, run_problems_program, level, (optimizer, padded),
                  [(keys, st, params) for st in stacks], calls, num_trials, False)


def _arm_cells(job: ArmJob, results, info, run_s: float) -> list[Cell]:
    """The cells of an arm from its calls' outputs."""
    arm, names, num_trials = job.arm, job.names, job.num_trials
    cells = []
    share = 1.0 / len(names)
    for call, outs in zip(job.calls, results):
        for chunk, out in zip(call, outs):
            if not chunk:
                continue
            # [slots, trials, ...]: the trial axis is 1 under the slots' lax.map
            out = sharding.take(out, num_trials, axis=1)
            state, trace = out[0], out[1]
            stops = jax.tree_util.tree_map(np.asarray, out[2]) if job.stopped else None
            curves = np.asarray(trace.curve, dtype=np.float64)
            final = np.asarray(state.best_fitness, dtype=np.float64)
            moves = getattr(trace.info, "moves", None)
            moves = None if moves is None else jax.tree_util.tree_map(np.asarray, moves)
            for g, name in enumerate(chunk):
                edbi = None if moves is None else analysis.edbi(
                    jax.tree_util.tree_map(lambda a: a[g], moves))
                extra = {} if stops is None else {"stop_reason": stops.reason[g],
                                                  "stop_step": stops.step[g],
                                                  "stop_evals": stops.evals[g]}
                cells.append(Cell(arm=arm.label, problem=name,
                                  optimum=problems.get(name).optimum, final=final[g],
                                  curves=curves[g],
                                  convergence=analysis.convergence_iteration(curves[g]),
                                  edbi=edbi, compile_s=info.seconds * share, run_s=run_s * share,
                                  opt_level=info.level, compile_source=info.source, **extra))
    order = {n: i for i, n in enumerate(names)}
    return sorted(cells, key=lambda c: order[c.problem])


def run_arm(arm: Arm, problem_names, *, num_trials: int, num_steps: int, population_size: int,
            seed: int, dtype: Any = None, compile: str = "auto",
            stop: stopping.StopRules | None = None,
            layout: tuple[Family, ...] | None = None, shared: bool = False) -> list[Cell]:
    """All problems of one arm in ONE compiled program (the family layout).

    The program holds one stack per family of ``layout`` (:func:`layout_for`; by default that
    of ``problem_names``: one per dimension they use, F1-F6 and their variants in 30-D, F7,
    F8, F9), and which function each slot computes is data, so every study of the same
    algorithm config, shapes (trials, steps, population, dtype) and layout runs the same
    program: under the layout of all of them, Table 4.2, the shifted and rotated study and
    the coefficient study compile it once. A study with more functions of a family than its
    slots calls the program again (``len(family_calls(names, layout))`` calls); every
    problem sees the same trial keys, and its numbers do not depend on the layout. One
    program compiles much faster than one per problem (XLA shares the work of the repeated
    optimizer code). The program's compile seconds and the calls' run seconds are attributed
    to the cells in proportion to their number of problems (``Cell.compile_s`` / ``run_s``
    sum to the arm's totals). ``compile``: "auto", "fast" or "full" (:mod:`jiwoa.compilation`;
    "auto" judges the work of the whole arm).

    ``stop``: per-trial stopping rules (:class:`jiwoa.stopping.StopRules`; ``target`` is an
    ERROR f - f*, the same for every function; ``max_time`` is refused: a study's numbers must
    not depend on the machine's speed). The cells then record each trial's stop.

    ``shared``: compile the algorithm's shared form (:func:`arm_job`), so that arms that
    differ only in options the form takes as data (IWOA's weights, init, coefficient) run one
    program.
    """
    return arm_job(arm, problem_names, num_trials=num_trials, num_steps=num_steps,
                   population_size=population_size, seed=seed, dtype=dtype, compile=compile,
                   stop=stop, layout=layout, shared=shared).run()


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
