"""Stopping rules, callbacks and progress: a batched run in compiled chunks of steps.

:func:`run_until` runs the same trials as :func:`jiwoa.run_trials` (trial ``i`` keyed by
``fold_in(key, i)``, step ``t`` by ``fold_in(steps_key, t)``) as a host loop over compiled
chunks of ``chunk_steps`` steps. Each trial stops on its own rule:

* ``target``: once its best-so-far is <= target (checked after the initial population too);
* ``max_evals``: before a step whose evaluations would take it past the budget (the step's
  count is known from the algorithm's evaluation sites, :func:`jiwoa.ask_tell.site_sizes`), so
  ``num_evals <= max_evals`` always; a budget below the initial population is refused;
* ``stall``: ``(k, tol)``, once k steps have passed since its best last improved by more than
  ``tol`` (absolute): with ``tol = 0`` any strict improvement resets the count;

and the whole batch stops (every trial still running) on

* ``max_time``: seconds of wall time, checked on the host between chunks (compilation of the
  first chunk counts: it is time the caller waits);
* ``callback(step, best)``: called between chunks with the steps done and the best-so-far of
  every trial (NumPy, ``[num_trials]``); returning True stops the run.

A stopped trial is frozen: its state is no longer replaced by its step's (the batch still
computes the step, since the trials run in lock step, and discards it), its curve repeats its
final best, and its ``trace.info`` entries after the stop are NaN (floats), 0 (integers) or
False. Every rule is checked in one compiled chunk whichever are on (the rules' settings are
dynamic values), so a trial's numbers up to its stop are those of the same trial run with no
rule, bit for bit (tested): a rule only decides when it stops. Against :func:`jiwoa.run_trials`
(one ``lax.scan`` of all the steps, another program) the trials agree to float rounding: XLA
may fuse a step differently in the two programs (an ulp here and there; tested to 1e-6).

``STOP_REASONS[k]`` names the code ``stop.reason`` records per trial, with ``stop.step`` (steps
taken) and ``stop.evals`` (evaluations used).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jiwoa import ask_tell, compilation, sharding
from jiwoa.core import Optimizer, Problem, Trace, batch_work, prepare
from jiwoa.keys import is_int, sharded_trial_keys

__all__ = ["StopRules", "Stop", "STOP_REASONS", "run_until", "run_stopped", "run_batch_stopped",
           "stop_messages", "evals_per_step"]

STOP_REASONS = ("num_steps", "target", "max_evals", "stall", "max_time", "callback")
_STEPS, _TARGET, _EVALS, _STALL, _TIME, _CALLBACK = range(6)


@dataclasses.dataclass(frozen=True)
class StopRules:
    """The stopping rules of a run (each None: not used). See the module docstring."""

    target: float | None = None
    max_evals: int | None = None
    max_time: float | None = None
    stall: tuple[int, float] | None = None

    def __post_init__(self):
        if self.target is not None and (isinstance(self.target, bool) or not isinstance(
                self.target, (int, float, np.integer, np.floating)) or math.isnan(self.target)):
            raise ValueError(f"target must be a number (a value of the objective); got "
                             f"{self.target!r}")
        if self.max_evals is not None and (not is_int(self.max_evals) or self.max_evals < 1):
            raise ValueError(f"max_evals must be an integer >= 1; got {self.max_evals!r}")
        if self.max_time is not None and (isinstance(self.max_time, bool) or not isinstance(
                self.max_time, (int, float, np.integer, np.floating))
                or not 0 < self.max_time < math.inf):
            raise ValueError(f"max_time must be a number of seconds in (0, inf); got "
                             f"{self.max_time!r}")
        if self.stall is not None:
            ok = (isinstance(self.stall, (tuple, list)) and len(self.stall) == 2
                  and is_int(self.stall[0]) and self.stall[0] >= 1
                  and isinstance(self.stall[1], (int, float, np.integer, np.floating))
                  and not isinstance(self.stall[1], bool)
                  and 0 <= self.stall[1] < math.inf)
            if not ok:
                raise ValueError("stall must be (steps, tol): an integer number of steps >= 1 "
                                 f"and a finite tolerance >= 0; got {self.stall!r}")
            object.__setattr__(self, "stall", (int(self.stall[0]), float(self.stall[1])))

    @property
    def any(self) -> bool:
        return any(v is not None for v in (self.target, self.max_evals, self.max_time,
                                            self.stall))

    def values(self, dtype) -> tuple:
        """The per-trial rules as dynamic values: which are on, and their settings. Every rule
        is always checked (an unused one never fires), so that one compiled chunk serves every
        set of rules: a run's numbers do not depend on which rules are on, only on when they
        fire."""
        steps, tol = self.stall if self.stall is not None else (1, 0.0)
        return (np.asarray([self.target is not None, self.max_evals is not None,
                            self.stall is not None]),
                np.asarray(0.0 if self.target is None else self.target, dtype),
                np.asarray(0 if self.max_evals is None else self.max_evals, np.int32),
                np.asarray(steps, np.int32), np.asarray(tol, dtype))


class Stop(NamedTuple):
    """Per trial: stopped yet, why (``STOP_REASONS``), at which step, after how many evaluations;
    and the stall rule's reference best and the step of its last improvement."""

    stopped: Any
    reason: Any
    step: Any
    evals: Any
    ref_best: Any
    since: Any


def _start_one(optimizer, key, problem, params, values):
    on, target = values[0], values[1]
    init_key, _ = jax.random.split(key)
    state = optimizer.init(init_key, problem, params)
    hit = on[0] & (state.best_fitness <= target)
    stop = Stop(stopped=hit, reason=jnp.where(hit, _TARGET, _STEPS).astype(jnp.int32),
                step=jnp.asarray(0, jnp.int32), evals=state.num_evals,
                ref_best=state.best_fitness, since=jnp.asarray(0, jnp.int32))
    return state, stop


def _freeze(active, new, old):
    return jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), new, old)


def _blank(leaf):
    if jnp.issubdtype(leaf.dtype, jnp.floating):
        return jnp.full_like(leaf, jnp.nan)
    return jnp.zeros_like(leaf)


def _chunk_one(optimizer, num_steps_chunk, per_step, key, state, stop, t0, problem, params,
               values):
    on, target, max_evals, stall_steps, stall_tol = values
    _, steps_key = jax.random.split(key)

    def body(carry, t):
        state, stop = carry
        in_range = t < optimizer.num_steps
        budget_ok = ~on[1] | (state.num_evals + per_step <= max_evals)
        out_of_budget = ~stop.stopped & in_range & ~budget_ok
        active = ~stop.stopped & in_range & budget_ok
        new, info = optimizer.step(jax.random.fold_in(steps_key, t), state, problem, params)
        state = _freeze(active, new, state)
        best = state.best_fitness
        done = t + 1
        hit = active & on[0] & (best <= target)
        better = active & (stop.ref_best - best > stall_tol)
        ref_best = jnp.where(better, best, stop.ref_best)
        since = jnp.where(better, done, stop.since)
        stalled = active & on[2] & ~hit & (done - since >= stall_steps)
        reason = jnp.where(hit, _TARGET, jnp.where(stalled, _STALL, jnp.where(
            out_of_budget, _EVALS, stop.reason))).astype(jnp.int32)
        newly = hit | stalled | out_of_budget
        stop = Stop(stopped=stop.stopped | newly, reason=reason,
                    step=jnp.where(active, done, stop.step).astype(jnp.int32),
                    evals=state.num_evals, ref_best=ref_best, since=since)
        info = jax.tree_util.tree_map(lambda a: jnp.where(active, a, _blank(a)), info)
        return (state, stop), (best, info)

    ts = t0 + jnp.arange(num_steps_chunk, dtype=jnp.int32)
    (state, stop), (curve, info) = lax.scan(body, (state, stop), ts)
    return state, stop, curve, info


def _start_batch(optimizer, keys, problem, params, values):
    return jax.vmap(_start_one, in_axes=(None, 0, None, None, None))(
        optimizer, keys, problem, params, values)


def _chunk_batch(optimizer, num_steps_chunk, per_step, keys, state, stop, t0, problem, params,
                 values):
    return jax.vmap(_chunk_one, in_axes=(None, None, None, 0, 0, 0, None, None, None, None))(
        optimizer, num_steps_chunk, per_step, keys, state, stop, t0, problem, params, values)


_start_program = compilation.Program(_start_batch, static_argnums=0, name="run_until_init")
_chunk_program = compilation.Program(_chunk_batch, static_argnums=(0, 1, 2),
                                     name="run_until_chunk")


def evals_per_step(optimizer: Optimizer, problem: Problem, params) -> tuple[int, int]:
    """``(initial, per_step)``: evaluations of ``init`` and of one step (abstract trace)."""
    return (sum(ask_tell.site_sizes(optimizer, problem, params, "init")),
            sum(ask_tell.site_sizes(optimizer, problem, params, "step")))


def check_budget(rules: StopRules, initial: int, name: str) -> None:
    """ValueError when ``max_evals`` is below the initial population's evaluations."""
    if rules.max_evals is not None and rules.max_evals < initial:
        raise ValueError(f"max_evals must be >= the {initial} evaluations of the initial "
                         f"population of {name}; got {rules.max_evals}")


def default_chunk(num_steps: int, rules: StopRules, callback, progress) -> int:
    """Steps per compiled chunk: about 20 chunks a run when time, a callback or a progress bar
    is watched (their resolution), else about 8 (an early exit when every trial has stopped)."""
    pieces = 20 if (rules.max_time is not None or callback is not None or progress) else 8
    return max(1, math.ceil(num_steps / pieces))


class _Progress:
    """A one-line progress bar on stderr (redrawn in place on a terminal)."""

    def __init__(self, label: str, total: int, enabled: bool):
        self.label, self.total, self.enabled = label, total, enabled
        self.start = time.perf_counter()
        self.tty = enabled and sys.stderr.isatty()

    def update(self, step: int, best: np.ndarray, running: int, final: bool = False):
        if not self.enabled:
            return
        width = 24
        filled = int(round(width * step / max(self.total, 1)))
        finite = best[np.isfinite(best)]
        best_text = f"{finite.min():.6g}" if finite.size else "inf"
        line = (f"{self.label} [{'#' * filled}{'.' * (width - filled)}] {step}/{self.total} "
                f"steps  best {best_text}  running {running}  "
                f"{time.perf_counter() - self.start:.1f} s")
        if self.tty:
            sys.stderr.write("\r" + line + ("\n" if final else ""))
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()


def run_until(optimizer: Optimizer, key: Any, problem: Problem, params: Any = None, *,
              num_trials: int, rules: StopRules = StopRules(), callback: Callable | None = None,
              progress: bool = False, chunk_steps: int | None = None, dtype: Any = None,
              devices: Any = None, compile: str = "auto"):
    """:func:`jiwoa.run_trials` with stopping rules, a callback and a progress bar.

    Returns ``(final_state, trace, stop)``: the trial axis leads every leaf; ``trace.curve`` is
    ``[num_trials, num_steps + 1]`` whatever the stops (a stopped trial's curve repeats its
    final best); ``stop`` is a :class:`Stop` of NumPy arrays.
    """
    if not isinstance(rules, StopRules):
        raise TypeError(f"rules must be a StopRules; got {type(rules).__name__}")
    if callback is not None and not callable(callback):
        raise TypeError(f"callback must be callable; got {type(callback).__name__}")
    compilation.check_mode(compile)
    keys = sharded_trial_keys(key, num_trials, devices)
    problem, params = prepare(optimizer, problem, params, dtype)
    total = optimizer.num_steps
    if chunk_steps is None:
        chunk_steps = default_chunk(total, rules, callback, progress)
    if not is_int(chunk_steps) or not 1 <= chunk_steps <= total:
        raise ValueError(f"chunk_steps must be an integer in [1, num_steps = {total}]; got "
                         f"{chunk_steps!r}")
    initial, per_step = evals_per_step(optimizer, problem, params)
    check_budget(rules, initial, optimizer.name)
    values = rules.values(problem.dtype)
    level = compilation.choose_level(compile, "population",
                                     batch_work(optimizer, problem, keys.shape[0]))
    bar = _Progress(optimizer.name, total, progress)
    began = time.perf_counter()
    state, stop = _start_program(level, optimizer, keys, problem, params, values)
    curves, infos = [np.asarray(state.best_fitness)[:, None]], []
    done, halted = 0, None
    while done < total and not bool(np.all(np.asarray(stop.stopped))):
        state, stop, curve, info = _chunk_program(
            level, optimizer, chunk_steps, per_step, keys, state, stop, np.int32(done), problem,
            params, values)
        done = min(done + chunk_steps, total)
        curves.append(np.asarray(curve))
        infos.append(jax.tree_util.tree_map(np.asarray, info))
        best = np.asarray(state.best_fitness)
        running = int(np.sum(~np.asarray(stop.stopped)))
        bar.update(done, best[:num_trials], running, final=done >= total)
        if done >= total or running == 0:
            break
        if rules.max_time is not None and time.perf_counter() - began >= rules.max_time:
            halted = _TIME
            break
        if callback is not None and callback(done, best[:num_trials]):
            halted = _CALLBACK
            break
    if bar.enabled and (done < total):
        bar.update(done, np.asarray(state.best_fitness)[:num_trials], 0, final=True)
    stop = Stop(*(np.asarray(x) for x in stop))
    if halted is not None:
        running = ~stop.stopped
        stop = stop._replace(stopped=stop.stopped | running,
                             reason=np.where(running, halted, stop.reason).astype(np.int32))
    curve = np.concatenate(curves, axis=1)[:, :total + 1]
    if curve.shape[1] < total + 1:   # every trial stopped early: its final best repeats
        pad = np.repeat(curve[:, -1:], total + 1 - curve.shape[1], axis=1)
        curve = np.concatenate([curve, pad], axis=1)
    info = _stack_info(optimizer, problem, params, infos, total, keys.shape[0])
    trace = Trace(curve=curve, info=info)
    state = jax.tree_util.tree_map(np.asarray, state)
    return (sharding.take(state, num_trials), sharding.take(trace, num_trials),
            sharding.take(stop, num_trials))


def _stack_info(optimizer, problem, params, infos, total, num_rows):
    """The chunks' infos as ``[rows, num_steps]`` leaves (steps never run: blank)."""
    if infos:
        info = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs, axis=1), *infos)
        info = jax.tree_util.tree_map(lambda a: a[:, :total], info)
    else:
        info = None
    have = 0 if info is None else jax.tree_util.tree_leaves(info)[0].shape[1]
    if have == total:
        return info
    shapes = jax.eval_shape(lambda k, p: optimizer.step(k, optimizer.init(k, problem, p), problem,
                                                        p)[1], jax.random.key(0), params)

    def blank(spec, got=None):
        fill = (np.nan if np.issubdtype(spec.dtype, np.floating) else 0)
        pad = np.full((num_rows, total - have) + spec.shape, fill, spec.dtype)
        return pad if got is None else np.concatenate([got, pad], axis=1)

    if info is None:
        return jax.tree_util.tree_map(blank, shapes)
    return jax.tree_util.tree_map(blank, shapes, info)


def stop_messages(stop: Stop, rules: StopRules, total: int) -> list[str]:
    """A sentence per trial saying why and when it stopped."""
    out = []
    for reason, step, evals in zip(np.ravel(stop.reason), np.ravel(stop.step),
                                   np.ravel(stop.evals)):
        name = STOP_REASONS[int(reason)]
        where = f"after {int(step)} steps ({int(evals)} evaluations)"
        if name == "num_steps":
            out.append(f"num_steps reached: {total} steps ({int(evals)} evaluations)")
        elif name == "target":
            out.append(f"target {rules.target:g} reached {where}")
        elif name == "max_evals":
            out.append(f"evaluation budget max_evals = {rules.max_evals} reached {where}")
        elif name == "stall":
            k, tol = rules.stall
            out.append(f"stalled: no improvement > {tol:g} in {k} steps, {where}")
        elif name == "max_time":
            out.append(f"time limit max_time = {rules.max_time:g} s reached {where}")
        else:
            out.append(f"stopped by the callback {where}")
    return out


def run_stopped(optimizer: Optimizer, key, problem: Problem, params, values, per_step: int):
    """One trial under the per-trial rules (``StopRules.values``) as ONE scan of every step,
    not jitted: the stopped counterpart of :func:`jiwoa.run`, for programs that run many
    problems at once (the experiment files' ``[stop]``). ``(state, trace, stop)``; the same
    numbers as :func:`run_until`'s."""
    state, stop = _start_one(optimizer, key, problem, params, values)
    initial = state.best_fitness
    state, stop, curve, info = _chunk_one(optimizer, optimizer.num_steps, per_step, key, state,
                                          stop, jnp.asarray(0, jnp.int32), problem, params,
                                          values)
    return state, Trace(curve=jnp.concatenate([initial[None], curve]), info=info), stop


def run_batch_stopped(optimizer: Optimizer, keys, problem: Problem, params, values,
                      per_step: int):
    """``vmap(run_stopped)`` over trial keys (the rules shared by the trials)."""
    return jax.vmap(run_stopped, in_axes=(None, 0, None, None, None, None))(
        optimizer, keys, problem, params, values, per_step)
