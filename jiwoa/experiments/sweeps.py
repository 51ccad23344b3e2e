"""Parameter sweeps: a vmap over one Param of an arm, every function in one program.

:func:`sweep_param` sweeps one function; :func:`sweep_params` every function of a study in the
family layout of :func:`jiwoa.experiments.study.run_arm` (the P_alpha sweep of ``jiwoa
reproduce``). Every value sees the same trial keys.
"""

from __future__ import annotations

from typing import Any, Iterable

import jax
import numpy as np

from jiwoa import compilation, core, problems, sharding
from jiwoa.experiments.families import (family_calls, family_padding, family_stacks, layout_for,
                                        map_slots)
from jiwoa.experiments.study import Arm, arm_work, validated_params
from jiwoa.keys import sharded_trial_keys

__all__ = ["sweep_param", "sweep_params", "sweep_program", "sweep_problems_program"]


def _sweep_values(optimizer, params, param: str, values) -> np.ndarray:
    """The swept values as float64, each checked by the algorithm before anything compiles."""
    if param not in params._fields:
        raise ValueError(f"unknown parameter {param!r}; accepted: {', '.join(params._fields)}")
    values = np.asarray(list(values), dtype=np.float64)
    for v in values:
        if optimizer.check_params_fn is not None:
            optimizer.check_params_fn(params._replace(**{param: float(v)}))
    return values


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
    grid = jax.device_put(np.asarray(values, prepared.dtype))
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


def _sweep_problems(optimizer, param: str, padded, keys, stacks, params, grid):
    """:func:`_sweep_batch` of every slot of every family stack in ONE program (the slots run
    one after the other, as in :func:`_run_problems`)."""
    return tuple(map_slots(lambda p: _sweep_batch(optimizer, param, keys, p, params, grid),
                           stack, padded=pad) for stack, pad in zip(stacks, padded))


sweep_problems_program = compilation.Program(_sweep_problems, static_argnums=(0, 1, 2),
                                             name="sweep_params")


def sweep_params(arm: Arm, problem_names, param: str, values: Iterable[float], *,
                 num_trials: int, num_steps: int, population_size: int, seed: int = 0,
                 dtype: Any = None, compile: str = "auto") -> dict[str, np.ndarray]:
    """:func:`sweep_param` on several problems in ONE compiled program (the family layout of
    :func:`run_arm`; one program compiles much faster than one per problem):
    ``{name: [len(values), num_trials]}``, the same numbers as :func:`sweep_param` problem by
    problem (to float rounding)."""
    compilation.check_mode(compile)
    names = tuple(problem_names)
    optimizer, params = arm.build(population_size, num_steps)
    values = _sweep_values(optimizer, params, param, values)
    params = validated_params(optimizer, names, params, dtype)
    dt = core.resolve_dtype(dtype)
    keys = sharded_trial_keys(seed, num_trials)  # over every device, padded
    grid = jax.device_put(np.asarray(values, dt))
    level = compilation.choose_level(
        compile, "population", len(values) * arm_work(optimizer, names, keys.shape[0], dt))
    layout = layout_for(names)
    calls = family_calls(names, layout)
    stacks = [family_stacks(call, dt, layout) for call in calls]
    padded = family_padding(calls, layout)
    compiled, _ = sweep_problems_program.compile(level, optimizer, param, padded, keys, stacks[0],
                                                 params, grid, label=f"{param} sweep")
    result = {}
    for call, st in zip(calls, stacks):
        outs = compiled(keys, st, params, grid)
        for chunk, out in zip(call, outs):
            out = np.asarray(sharding.take(out, num_trials, axis=2), dtype=np.float64)
            for g, name in enumerate(chunk):
                result[name] = out[g]
    return result
