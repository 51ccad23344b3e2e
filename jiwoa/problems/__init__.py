"""Benchmark problems: ``names()`` and ``get(name)``.

``F1``..``F9`` are the nine functions of section 4; ``F1s``..``F6s`` their shifted variants
(optimum moved off the centre of the box, same f*); ``F1r``..``F6r`` the shifted variants turned
by a fixed random rotation about the optimum (the centre-bias study). Problems are built once and cached, so the
same name always yields the same fitness function object and hence the same compiled program.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np
from jax import lax

from jiwoa.core import Problem
from jiwoa.problems import functions
from jiwoa.problems.functions import SPECS

__all__ = ["names", "get", "functions", "stack", "group_by_dimension", "PAPER_FUNCTIONS",
           "SHIFTED_FUNCTIONS", "ROTATED_FUNCTIONS", "GROUPS", "base_of"]

PAPER_FUNCTIONS = tuple(SPECS)
SHIFTED_FUNCTIONS = tuple(f"F{i}s" for i in range(1, 7))
ROTATED_FUNCTIONS = tuple(f"F{i}r" for i in range(1, 7))
GROUPS = {"unimodal": ("F1", "F2", "F3"), "multimodal": ("F4", "F5", "F6"),
          "composite": ("F7", "F8", "F9")}


def names(shifted: bool = True, rotated: bool = False) -> tuple[str, ...]:
    """Problem names: the paper's nine, then (by default) the six shifted variants, then (with
    ``rotated=True``) the six shifted and rotated ones."""
    return (PAPER_FUNCTIONS + (SHIFTED_FUNCTIONS if shifted else ())
            + (ROTATED_FUNCTIONS if rotated else ()))


def base_of(name: str) -> str:
    """The paper's function a variant derives from: ``F3s`` and ``F3r`` -> ``F3``."""
    return name[:-1] if name[-1] in "sr" else name


@functools.lru_cache(maxsize=None)
def _build(name: str) -> Problem:
    if name in SPECS:
        fitness, num_dims, low, high, optimum, argmin = SPECS[name]
        return Problem(fitness=fitness, lower=np.full(num_dims, low), upper=np.full(num_dims, high),
                       name=name, optimum=optimum, argmin=tuple(argmin))
    base_name = name[:-1]
    fitness, num_dims, low, high, optimum, argmin = SPECS[base_name]
    index = int(base_name[1:])
    offset = functions.shift_vector(num_dims, low, high, index)
    if name.endswith("r"):
        moved = functions.make_rotated(fitness, offset, np.asarray(argmin),
                                       functions.rotation_matrix(num_dims, index))
    else:
        moved = functions.make_shifted(fitness, offset, np.asarray(argmin))
    return Problem(fitness=moved, lower=np.full(num_dims, low), upper=np.full(num_dims, high),
                   name=name, optimum=optimum, argmin=tuple(float(v) for v in offset))


def get(name: str) -> Problem:
    """The Problem ``name`` (see ``names()``); unknown names raise ValueError."""
    if not isinstance(name, str) or name not in names(rotated=True):
        raise ValueError(f"unknown problem {name!r}; accepted: {', '.join(names(rotated=True))}")
    return _build(name)


@functools.lru_cache(maxsize=None)
def _switch_fitness(names: tuple[str, ...]):
    branches = [get(n).fitness for n in names]

    def fitness(x, index):
        # under vmap over problems, switch evaluates every branch and selects: cheap for these
        # functions, and it lets one compiled program serve the whole group
        return lax.switch(index, branches, x)

    fitness.__name__ = "switch_" + "_".join(names)
    return fitness


def stack(names) -> Problem:
    """Problems of the same dimension as ONE batched Problem (leading axis = problem).

    ``lower``/``upper`` are ``[len(names), num_dims]`` and ``data`` is the function index, so
    ``jax.vmap`` over the problem axis runs all of them in one compiled program. Slicing the
    leaves at ``i`` gives problem ``names[i]``.
    """
    names = tuple(names)
    members = [get(n) for n in names]
    dims = {m.num_dims for m in members}
    if len(dims) != 1:
        raise ValueError(f"stack needs problems of one dimension; got {sorted(dims)} for {names}")
    return Problem(fitness=_switch_fitness(names),
                   lower=np.stack([np.asarray(m.lower) for m in members]),
                   upper=np.stack([np.asarray(m.upper) for m in members]),
                   name="+".join(names), data=jnp.arange(len(names), dtype=jnp.int32))


def group_by_dimension(names) -> list[tuple[str, ...]]:
    """Split problem names into groups of equal dimension, keeping their order."""
    groups: dict[int, list[str]] = {}
    for n in names:
        groups.setdefault(get(n).num_dims, []).append(n)
    return [tuple(g) for g in groups.values()]
