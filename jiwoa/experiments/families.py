"""Family layouts: which built-in functions a study's one program computes, and how.

The built-in functions of one dimension are slots of that dimension's family
(:func:`jiwoa.problems.stack`, :func:`jiwoa.problems.family_fitness`); a *layout* says, per
family, how many slots one call of a study's program has and which functions (members) its
``lax.switch`` can compute. :func:`layout_for` sizes a layout to a study's functions (or to
several studies', to share one program among them), :func:`family_calls` splits a study's
functions into calls of its program, :func:`family_stacks` builds a call's arguments and
:func:`map_slots` runs something on every slot of a stack inside the program.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jiwoa import core, problems

__all__ = ["Family", "layout_for", "family_calls", "family_stacks", "family_padding",
           "map_slots"]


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
