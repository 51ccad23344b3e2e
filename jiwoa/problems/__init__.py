"""Benchmark problems: ``names()`` and ``get(name)``.

``F1``..``F9`` are the nine functions of section 4; ``F1s``..``F6s`` their shifted variants
(optimum moved off the centre of the box, same f*); ``F1r``..``F6r`` the shifted variants turned
by a fixed random rotation about the optimum (the centre-bias study). Problems are built once and
cached, so the same name always yields the same fitness function object and hence the same
compiled program.

For batched studies the built-in functions of one dimension form a *family*
(:func:`family_fitness`, :func:`stack`): which member a slot computes is data, so Table 4.2's
F1-F6, the shifted and the rotated variants share one compiled program per algorithm and shape.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import numpy as np
from jax import lax

from jiwoa.core import Problem
from jiwoa.problems import bbob, functions
from jiwoa.problems.functions import SPECS

__all__ = ["names", "get", "functions", "bbob", "stack", "group_by_dimension", "PAPER_FUNCTIONS",
           "SHIFTED_FUNCTIONS", "ROTATED_FUNCTIONS", "GROUPS", "base_of", "Slot", "VARIANTS",
           "family", "family_members", "family_dims", "family_slots", "family_fitness"]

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


# ----------------------------------------------------------------------------------------------
# Families: one compiled program for every built-in function of a dimension
#
# A study's programs are keyed by shapes, not by which functions they run: every built-in
# function of one dimension is a slot of that dimension's *family* (F1-F6 and their shifted and
# rotated variants in 30-D; F7, F8 and F9 alone in 2-, 3- and 4-D), and which function a slot
# computes is data (:class:`Slot`). Table 4.2's F1-F6, the shifted F1s-F6s and the rotated
# F1r-F6r therefore run in one program, whose arguments say which is which.


class Slot(NamedTuple):
    """Which built-in function a slot of a family stack computes (every leaf is data).

    ``index`` is the member's position among the stack's members (the ``lax.switch`` branch
    of :func:`family_fitness`), ``variant`` 0 (as printed), 1 (shifted: ``f(x + delta)``) or 2 (shifted and rotated:
    ``f(Q (x - offset) + argmin)``); ``delta``, ``offset``, ``argmin`` ``[D]`` and ``rotation``
    ``[D, D]`` are the variant's constants (zeros and the identity where unused); ``active``
    False marks a padding slot, which runs nothing (``jiwoa.experiments.study``).
    """

    index: Any
    variant: Any
    delta: Any
    offset: Any
    argmin: Any
    rotation: Any
    active: Any


VARIANTS = ("centre", "shifted", "rotated")


def family(num_dims: int) -> tuple[str, ...]:
    """The paper's functions of dimension ``num_dims``, in Table 4.2's order (the bases of the
    family; every variant of a base is one of its slots)."""
    return tuple(n for n in PAPER_FUNCTIONS if SPECS[n][1] == num_dims)


def family_dims() -> tuple[int, ...]:
    """The dimensions of the built-in families, in order of their first function (30, 2, 3, 4)."""
    return tuple(dict.fromkeys(SPECS[n][1] for n in PAPER_FUNCTIONS))


def family_slots(num_dims: int) -> int:
    """Slots of one call of a family stack: one per base function (6 in 30-D, else 1), so a
    study's functions of that dimension run in ceil(count / slots) calls of one program."""
    return len(family(num_dims))


def _has_variants(num_dims: int) -> bool:
    return any(f"{b}s" in SHIFTED_FUNCTIONS for b in family(num_dims))


def family_members(num_dims: int) -> tuple[str, ...]:
    """Every built-in function of dimension ``num_dims``, each base followed by its shifted
    and rotated variants (``F1, F1s, F1r, F2, ...``; F7, F8, F9 have none): the branches of
    :func:`family_fitness` when it is not given a subset."""
    if _has_variants(num_dims):
        return tuple(b + suffix for b in family(num_dims) for suffix in ("", "s", "r"))
    return family(num_dims)


def _members(num_dims: int, members) -> tuple[str, ...]:
    """``members`` (any order, or None: all of them) in :func:`family_members`' order,
    checked to be of the family."""
    every = family_members(num_dims)
    if members is None:
        return every
    chosen = set(members)
    unknown = sorted(chosen - set(every))
    if unknown or not chosen:
        raise ValueError(f"members of the {num_dims}-D family must be a non-empty subset of "
                         f"{', '.join(every)}; got {sorted(chosen)}")
    return tuple(m for m in every if m in chosen)


def _centre(base):
    def branch(x, slot):
        return base(x)
    return branch


def _shifted(base):
    def branch(x, slot):   # functions.make_shifted's arithmetic, with the constant as data
        return base(x + slot.delta)
    return branch


def _rotated(base):
    def branch(x, slot):   # functions.make_rotated's arithmetic, with the constants as data
        return base(slot.rotation @ (x - slot.offset) + slot.argmin)
    return branch


def family_fitness(num_dims: int, members: tuple[str, ...] | None = None):
    """``fitness(x, slot)`` of the family of ``num_dims``: ONE function for all its members.

    A ``lax.switch`` over the members (``members``: a subset of :func:`family_members`, by
    default all of them; a slot's ``index`` is its member's position among them); inside a
    study the slot is a scalar of each ``lax.map`` iteration (not batched over trials or
    whales), so only the selected branch runs. One member: no switch at all. The branches
    repeat the arithmetic of :func:`get`'s functions operation for operation (the shift and
    rotation constants come in as arguments instead of being folded into the program). The
    same ``(num_dims, members)`` always gives the same function object (so the same program).
    """
    if not family(num_dims):
        raise ValueError(f"no built-in function has {num_dims} dimensions; accepted: "
                         f"{', '.join(str(d) for d in family_dims())}")
    return _family_fitness(num_dims, _members(num_dims, members))


@functools.lru_cache(maxsize=None)
def _family_fitness(num_dims: int, members: tuple[str, ...]):
    makers = {"s": _shifted, "r": _rotated}
    branches = [makers.get(m[-1], _centre)(SPECS[base_of(m)][0]) for m in members]

    def fitness(x, slot):
        if len(branches) == 1:
            return branches[0](x, slot)
        return lax.switch(slot.index, branches, x, slot)

    fitness.__name__ = f"family_{num_dims}d"
    return fitness


def _slot(name: str | None, num_dims: int, members: tuple[str, ...]) -> Slot:
    """The host (NumPy float64) slot of ``name`` among ``members``; None: a padding slot."""
    zeros, eye = np.zeros(num_dims), np.eye(num_dims)
    if name is None:
        return Slot(np.int32(0), np.int32(0), zeros, zeros, zeros, eye, np.bool_(False))
    base = base_of(name)
    index = members.index(name)
    if name == base:
        return Slot(np.int32(index), np.int32(0), zeros, zeros, zeros, eye, np.bool_(True))
    _, _, low, high, _, argmin = SPECS[base]
    offset = functions.shift_vector(num_dims, low, high, int(base[1:]))
    argmin = np.asarray(argmin, np.float64)
    if name.endswith("s"):
        return Slot(np.int32(index), np.int32(1), argmin - offset, zeros, zeros, eye,
                    np.bool_(True))
    return Slot(np.int32(index), np.int32(2), zeros, offset, argmin,
                functions.rotation_matrix(num_dims, int(base[1:])), np.bool_(True))


def stack(names, slots: int | None = None, *, num_dims: int | None = None,
          members=None) -> Problem:
    """Built-in problems of one dimension as ONE batched Problem (leading axis = slot).

    ``lower``/``upper`` are ``[slots, num_dims]`` and ``data`` a :class:`Slot` per member
    (host NumPy; ``Problem.with_dtype`` casts it), the fitness :func:`family_fitness` of
    ``members`` (the functions its program can compute: by default every function of the
    family; it must hold ``names``): the same function object for every stack of that
    dimension and members, so every such stack of the same shape runs in the same compiled
    program (its name, pytree metadata like the function, is the family's, not its
    members'). ``slots`` (default ``len(names)``) pads with inactive slots (the first
    member's box); with no ``names``, ``num_dims`` names the family and every slot pads (a
    call of a study in which that family has nothing to run). Slicing the leaves at
    ``i < len(names)`` gives problem ``names[i]``.
    """
    names = tuple(names)
    dims = {get(n).num_dims for n in names} | ({num_dims} if num_dims is not None else set())
    if len(dims) != 1:
        raise ValueError(f"stack needs problems of one dimension; got {sorted(dims)} for {names}"
                         if names else "stack needs at least one problem or num_dims")
    num_dims = dims.pop()
    slots = len(names) if slots is None else int(slots)
    if slots < max(len(names), 1):
        raise ValueError(f"slots must be >= max(1, the number of problems = {len(names)}); got "
                         f"{slots}")
    members = _members(num_dims, members)
    missing = [n for n in names if n not in members]
    if missing:
        raise ValueError(f"members must hold every stacked problem; {missing} are not among "
                         f"{', '.join(members)}")
    padded = list(names) + [None] * (slots - len(names))
    first = names[0] if names else family(num_dims)[0]
    boxes = [get(n if n is not None else first) for n in padded]
    data = Slot(*(np.stack(leaves) for leaves in zip(*(_slot(n, num_dims, members)
                                                         for n in padded))))
    return Problem(fitness=family_fitness(num_dims, members),
                   lower=np.stack([np.asarray(m.lower, np.float64) for m in boxes]),
                   upper=np.stack([np.asarray(m.upper, np.float64) for m in boxes]),
                   name=f"family_{num_dims}d", data=data)


def group_by_dimension(names) -> list[tuple[str, ...]]:
    """Split problem names into groups of equal dimension, keeping their order."""
    groups: dict[int, list[str]] = {}
    for n in names:
        groups.setdefault(get(n).num_dims, []).append(n)
    return [tuple(g) for g in groups.values()]
