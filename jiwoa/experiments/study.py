"""Batched benchmark studies: arms (algorithm + options) x problems x trials.

Each (arm, problem) cell is ONE compiled, vmapped call over all trials; every arm sees the same
trial keys, so uniform-initialised arms start from the same populations (paired samples).
Compilation is timed apart from execution (ahead of time, ``compilation.Program.compile``).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Iterable, Mapping, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa import (algorithms, analysis, compilation, core, pipeline, problems, sharding,
                   stopping)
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


class Family(NamedTuple):
    """One family stack of a study's program: its dimension, its slots per call and the
    functions its program can compute (a subset of :func:`jiwoa.problems.family_members`)."""

    num_dims: int
    slots: int
    members: tuple[str, ...]


def layout_for(*name_sets) -> tuple[Family, ...]:
    """The family layout (one :class:`Family` per dimension, in
    :func:`jiwoa.problems.family_dims`' order) whose program runs every set of ``name_sets``:
    the dimensions they use, as many slots as the largest set has functions of that dimension
    (at most :func:`jiwoa.problems.family_slots`: a study with more calls the program again),
    and the union of their functions as members.

    A study alone gets the layout of its own functions (Table 4.2's F1-F9: 30-D x 6 of F1-F6,
    then F7, F8, F9; one function: one slot of one member, no switch), so it compiles no more
    than it runs. Studies run together (``jiwoa reproduce``) pass the layout of all their
    functions, so they share one program per algorithm config and shapes; the numbers are the
    same either way (every slot runs the same arithmetic, whatever the layout around it).
    """
    counts: dict[int, int] = {}
    chosen: dict[int, set] = {}
    for names in name_sets:
        mine: dict[int, int] = {}
        for name in names:
            d = problems.get(name).num_dims
            mine[d] = mine.get(d, 0) + 1
            chosen.setdefault(d, set()).add(name)
        for d, c in mine.items():
            counts[d] = max(counts.get(d, 0), c)
    if not counts:
        raise ValueError("a layout needs at least one problem")
    return tuple(Family(d, min(counts[d], problems.family_slots(d)),
                        tuple(m for m in problems.family_members(d) if m in chosen[d]))
                 for d in problems.family_dims() if d in counts)


def family_calls(names, layout: tuple[Family, ...] | None = None
                 ) -> list[tuple[tuple[str, ...], ...]]:
    """The calls of a study's family program (:func:`jiwoa.problems.stack`): call ``c`` holds,
    for every family of ``layout`` (default :func:`layout_for` of ``names``), the names
    ``[c S, (c + 1) S)`` of that dimension (``S`` its slots), in the study's order.

    Under the layout of all the paper's studies, Table 4.2 (F1-F9) is one call; the shifted
    study (F1s-F6s, F1r-F6r) two, whose 2-4-D slots pad; the coefficient study (all 21) three.
    """
    names = tuple(names)
    layout = layout_for(names) if layout is None else tuple(layout)
    by_dim = {f.num_dims: [] for f in layout}
    members = {f.num_dims: f.members for f in layout}
    for name in names:
        d = problems.get(name).num_dims
        if name not in members.get(d, ()):
            raise ValueError(f"problem {name!r} is not in the layout's families "
                             f"({', '.join(m for f in layout for m in f.members)})")
        by_dim[d].append(name)
    count = max(max(-(-len(by_dim[f.num_dims]) // f.slots) for f in layout), 1)
    return [tuple(tuple(by_dim[f.num_dims][c * f.slots:(c + 1) * f.slots]) for f in layout)
            for c in range(count)]


def family_stacks(call, dtype, layout: tuple[Family, ...]) -> tuple:
    """One call's stacks (one per family of ``layout``, padded to its slots), in the run
    dtype."""
    dt = core.resolve_dtype(dtype)
    return tuple(problems.stack(chunk, f.slots, num_dims=f.num_dims, members=f.members
                                ).with_dtype(dt) for f, chunk in zip(layout, call))


def validated_params(optimizer, names, params, dtype):
    """Every problem validated (before anything compiles); the params in the run dtype."""
    for name in names:
        core.prepare(optimizer, problems.get(name), params, dtype)
    return core.prepare(optimizer, problems.get(names[0]), params, dtype)[1]


def family_padding(calls, layout: tuple[Family, ...]) -> tuple[bool, ...]:
    """Per family of ``layout``: whether any of ``calls`` leaves one of its slots empty (a
    static argument of the study programs: a family without padding needs no ``lax.cond``)."""
    return tuple(any(len(call[i]) < f.slots for call in calls) for i, f in enumerate(layout))


def map_slots(run, stack, active=lambda p: p.data.active, padded: bool = True):
    """``run`` on every slot of a family stack, one slot after the other (``lax.map``: inside
    an iteration the slot is a scalar, so the family's ``lax.switch`` evaluates one function,
    where under ``vmap`` it would evaluate all of them). With ``padded``, a padding slot
    (``active(slot)`` False: by default the stacked problem's flag) runs nothing (``lax.cond``
    on an unbatched flag) and returns zeros; without, every slot runs. ``stack`` may be any
    pytree of per-slot arrays."""
    if not padded:
        return jax.lax.map(run, stack)

    def one(p):
        shapes = jax.eval_shape(run, p)
        return jax.lax.cond(active(p), run,
                            lambda _: jax.tree_util.tree_map(
                                lambda s: jnp.zeros(s.shape, s.dtype), shapes), p)

    return jax.lax.map(one, stack)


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
