"""The lattice search: jiwoa's reading of the paper's "A*" on benchmark functions (section 4.2).

Registry name ``"lattice"`` (the old name ``"astar"`` is an alias), label ``A*`` in reports.
It is unrelated to the grid A* that plans paths on scenes (:mod:`jiwoa.uav.grid`).

A benchmark function has no start, no goal and no path cost, so "A* on F1-F9" (the paper's
Table 4.2 compares with one) has no standard meaning. This is the honest reading jiwoa
fixes: an A*-style search of a lattice over the box whose cost-so-far g is 0 and whose
heuristic is the fitness itself, f(x) = g + h_f = 0 + fitness(x). A* with g = 0 is greedy
best-first search (A*: Hart, Nilsson & Raphael 1968).

* **Lattice.** Neighbours of a node x are ``x +- h_i e_i`` along each axis i (2D of them),
  clipped to the box, with ``h = lattice_fraction * (upper - lower) * 2**-level``. The lattice
  is anchored at the N uniform initial points (each initial point spans its own lattice).
* **Open list.** A fixed-capacity array of ``C = capacity_factor * N`` nodes sorted by fitness,
  initialised with the N initial points (the other slots empty). After a step it keeps the
  best C of its nodes and the N new ones (ties: older node first; empty slots last).
* **Expansion, exactly N evaluations a step.** A node's neighbours are generated in a fixed
  cyclic order, ``remaining`` of them still due at the current lattice. A step takes the next
  N due neighbours of the best nodes, in list order: the best node's, then the next best's,
  and so on, and evaluates them (partial expansion, in the spirit of PEA*: Yoshizumi, Miura &
  Ishida 2000, "A* with partial expansion for large branching factor problems"; with 2D > N
  the best node is expanded over several steps, and every step costs exactly N). A node with
  no neighbour due is closed but stays in the list (marked by ``remaining = 0``) until better
  nodes push it out: a bounded stand-in for the closed set, which is impractical in
  fixed-shape arrays. Points generated twice by different
  nodes (x + h e_1 + h e_2 from two parents) are not detected; each costs an evaluation.
* **Neighbour order.** A node created by the move (axis a, sign s) generates first the same
  move again (continue in the direction that just worked), then (a+1, s), (a+1, -s), (a+2, s),
  ... cyclically over the axes, and last (a, -s), which leads back to its parent: that last
  one is skipped on the lattice the node was created on (the child starts with 2D - 1 due).
  An initial point i starts at axis i mod D with sign +. A neighbour clipped onto its parent
  (a parent on the box's face) is evaluated (it is in the budget) but not inserted: it is a
  copy of the parent.
* **Refinement.** When no neighbour of a step improves the best-so-far, h is halved (jiwoa's reading)
  and every node is re-opened on the finer lattice (2D neighbours due, continuing its cyclic
  order). If fewer than N neighbours are due at the start of a step, h is halved first too:
  the coarse lattice around the kept nodes is exhausted.

Budget: init evaluates the N initial points, every step exactly N neighbours: N (T + 1).
``state.positions`` are the N points evaluated in the step (all inside the box).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from jiwoa.algorithms._spec import AlgorithmSpec, Range
from jiwoa.ops import population as pop_ops

__all__ = ["Config", "Params", "OpenList", "State", "StepInfo", "init", "step",
           "SPEC", "make", "neighbour_moves", "expansion_slots", "generate_neighbours",
           "merge_open_list", "reopen"]

# expansion_slots and merge_open_list use dense comparisons up to these many entries and
# binary searches above (both paths give identical results, tested). Chosen from the whole
# step, float32, 30-D, capacity 4N, on a loaded 2-core CPU (benchmarks/lattice_merge.py
# --sweep and A/B runs of one path; timings noisy by +-20% between runs, so each figure is a
# median of interleaved rounds). The slots' search ([N, C] = 4 N^2 entries) ties the dense
# comparison at N = 16-24 (1,024-2,304 entries; dense / search 0.95-1.04) and is faster from
# N = 30 (3,600: 1.03 for 1 trial, 1.08 for 1,000 trials, 1.21 for 5,000; N = 64, 16,384
# entries: 1.06-1.23). The merge's search (C N + N^2 = 5 N^2 entries) is slower at N = 30
# (4,500: 1 trial 48 against 39 us, 1,000 trials 27 against 20 ms), about even at N = 48-64
# (11,520-20,480), faster from N = 128 (81,920: 135 against 170 us; at N = 1,024, 1.0 ms
# against 7.4 ms with both searches). At N = 4,096 (67M and 84M entries) the step is ~30x
# faster with both searches.
_DENSE_SLOTS_MAX_ENTRIES = 1 << 11
_DENSE_MERGE_MAX_ENTRIES = 1 << 15
# unrolled binary search (jnp.searchsorted's "scan_unrolled", as jiwoa.ops.bees.roulette):
# log2(C) levels of gathers and selects with no loop overhead
_SEARCH_METHOD = "scan_unrolled"


class Config(NamedTuple):
    """Static settings.

    Attributes:
      population_size: N, neighbours evaluated per step (and the number of initial points).
      num_steps: T.
      capacity_factor: the open list holds ``capacity_factor * N`` nodes (>= 1). 4 keeps the
        list small (its merge is O(C N) per step for small N, O(N log C + C) for large ones)
        while it holds several steps' worth of neighbours; the search is greedy, so nodes
        beyond the best few are rarely expanded.
    """

    population_size: int = 30
    num_steps: int = 500
    capacity_factor: int = 4


class Params(NamedTuple):
    """Dynamic numbers.

    Attributes:
      lattice_fraction: initial lattice step as a fraction of the box width per dimension,
        in (0, 1]. The paper gives none; 0.1 puts ten lattice steps across the box. Median
        final best over 20 trials (500 steps, N = 30, float64, seed 0) for 0.02 / 0.05 / 0.1
        / 0.2 / 0.4: F1 2.4e-7 / 1.3e-13 / 1.6e-15 / 4.1e-16 / 3.1e-16, F3 115 / 80 / 79 / 84
        / 84, F4 208 / 174 / 11.4 / 10.9 / 10.9, F5 19 / 19 / 1.6e-8 / 3.2e-9 / 4.0e-9, F7
        4.95 / 4.95 / 4.95 / 3.97 / 4.95, F9 -5.06 / -5.06 / -5.10 / -10.2 / -10.2. Below 0.1
        the search stalls on F4 and F5; 0.2 is a little better on F9 but no value dominates.
        Note that on F4 (Rastrigin, period 1, box width 10.24) the initial steps 1.024 and
        2.048 are close to whole periods, so the first moves hop from well to well: part of
        the F4 result is this alignment of the lattice with the function, not search.
    """

    lattice_fraction: float = 0.1


class OpenList(NamedTuple):
    """The open list: ``C`` nodes sorted by ``(fitness, empty)``, best first."""

    positions: jax.Array  # [C, D]
    fitness: jax.Array  # [C], +inf for empty slots (and NaN points)
    axis: jax.Array  # [C] int32, axis of the move that created the node (its first move)
    sign: jax.Array  # [C] int32, +1 or -1, sign of that move
    cursor: jax.Array  # [C] int32, index in [0, 2D) of the node's next move in its cycle
    remaining: jax.Array  # [C] int32, neighbours still due on the current lattice; 0: closed
    filled: jax.Array  # [C] bool, False for an empty slot


class State(NamedTuple):
    positions: jax.Array  # [N, D] the points evaluated in the last step (init: initial points)
    fitness: jax.Array  # [N] their fitness
    best_position: jax.Array  # [D]
    best_fitness: jax.Array  # []
    num_evals: jax.Array  # [] int32
    iteration: jax.Array  # [] int32
    level: jax.Array  # [] int32, lattice step h = h0 * 2**-level
    open: OpenList


class StepInfo(NamedTuple):
    best_fitness: jax.Array  # best-so-far after the step
    mean_fitness: jax.Array  # mean of the finite fitness values of the N neighbours
    lattice_step: jax.Array  # h / (upper - lower) after the step
    open_nodes: jax.Array  # int32, nodes of the open list with neighbours due


# ----------------------------------------------------------------------------------------------
# The rules (pure functions of arrays; no random numbers: A* is deterministic given its start)


def neighbour_moves(axis: jax.Array, sign: jax.Array, move: jax.Array,
                    num_dims: int) -> tuple[jax.Array, jax.Array]:
    """Axis and sign of move ``move`` in ``[0, 2D)`` of a node created by ``(axis, sign)``.

    Move 0 repeats ``(axis, sign)``; moves ``1 .. 2D - 2`` visit the other axes cyclically,
    ``(axis + 1 + (m - 1) // 2) mod D`` with sign ``sign`` for odd m and ``-sign`` for even m;
    move ``2D - 1`` is ``(axis, -sign)``, the way back.
    """
    inner = move - 1
    middle_axis = (axis + 1 + inner // 2) % num_dims
    middle_sign = jnp.where(inner % 2 == 0, sign, -sign)
    last = move == 2 * num_dims - 1
    out_axis = jnp.where(move == 0, axis, jnp.where(last, axis, middle_axis))
    out_sign = jnp.where(move == 0, sign, jnp.where(last, -sign, middle_sign))
    return out_axis.astype(jnp.int32), out_sign.astype(jnp.int32)


def expansion_slots(remaining: jax.Array, num_slots: int, dense: bool | None = None
                    ) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Which node and which of its due neighbours fills each of the ``num_slots`` slots.

    Slots go to the nodes in list order, each taking its due neighbours in turn. Returns
    ``(node [S], offset [S], taken [C])``: slot s is the ``offset``-th due neighbour of node
    ``node``; node j gives ``taken_j`` slots. Needs ``sum(remaining) >= num_slots``.

    ``node`` of slot s is the number of cumulative ends ``<= s``: a dense ``[S, C]``
    comparison when it has at most ``_DENSE_SLOTS_MAX_ENTRIES`` entries, else a binary search
    of the slots into the (non-decreasing) ends, O(S log C). Both count the same integers, so
    the results are identical (tested); ``dense`` forces one path (None: by the size).
    """
    end = jnp.cumsum(remaining)  # exclusive end of node j's slot range
    begin = end - remaining
    slot = jnp.arange(num_slots, dtype=end.dtype)
    if dense is None:
        dense = num_slots * remaining.shape[0] <= _DENSE_SLOTS_MAX_ENTRIES
    if dense:
        node = jnp.sum(end[None, :] <= slot[:, None], axis=1, dtype=jnp.int32)
    else:
        # side="right": the count of ends <= s, as the dense sum; remaining >= 0 keeps the
        # ends sorted
        node = jnp.searchsorted(end, slot, side="right", method=_SEARCH_METHOD).astype(jnp.int32)
    offset = slot - begin[node]
    taken = jnp.clip(jnp.minimum(end, num_slots) - begin, 0, None)
    return node, offset.astype(jnp.int32), taken.astype(jnp.int32)


def generate_neighbours(open_list: OpenList, node: jax.Array, offset: jax.Array, h: jax.Array,
                        lower: jax.Array, upper: jax.Array):
    """The neighbours of the slots: ``(points [S, D], axis [S], sign [S], is_parent [S])``.

    Point = parent + sign h_axis e_axis, clipped to the box; ``is_parent`` marks points that
    the clipping put back onto their parent.
    """
    num_dims = open_list.positions.shape[1]
    move = (open_list.cursor[node] + offset) % (2 * num_dims)
    axis, sign = neighbour_moves(open_list.axis[node], open_list.sign[node], move, num_dims)
    parent = open_list.positions[node]
    along = jnp.arange(num_dims, dtype=jnp.int32)[None, :] == axis[:, None]
    delta = jnp.where(along, sign[:, None].astype(h.dtype) * h[None, :], 0)
    points = pop_ops.clip_to_box(parent + delta, lower, upper)
    is_parent = jnp.all(points == parent, axis=1)
    return points, axis, sign, is_parent


def _before(fa, ea, fb, eb):
    """Key ``(fitness, empty)`` of a strictly below that of b: lower fitness, or equal fitness
    and a filled, b empty (empty slots go after filled nodes of equal fitness)."""
    return (fa < fb) | ((fa == fb) & ~ea & eb)


def _merge_order_dense(f_old, e_old, f_new, e_new) -> jax.Array:
    """``keep`` of :func:`merge_open_list` from ``[C, N]`` and ``[N, N]`` comparisons.

    An entry's rank in the merged list is its index in its own part plus the number of
    entries of the other part before it; then one scatter of indices (``jnp.argsort`` is
    about 3x slower on XLA's CPU backend: measured for 60 keys).
    """
    capacity, count = f_old.shape[0], f_new.shape[0]
    # [j, i]: new entry i strictly before old entry j (equal keys: the old entry first)
    new_before_old = _before(f_new[None, :], e_new[None, :], f_old[:, None], e_old[:, None])
    rank_old = jnp.arange(capacity, dtype=jnp.int32) + jnp.sum(new_before_old, axis=1,
                                                               dtype=jnp.int32)
    index = jnp.arange(count)
    # [i, i']: new entry i' before new entry i (equal keys: the lower index first)
    same = (f_new[None, :] == f_new[:, None]) & (e_new[None, :] == e_new[:, None])
    new_before_new = _before(f_new[None, :], e_new[None, :], f_new[:, None], e_new[:, None]) | (
        same & (index[None, :] < index[:, None]))
    rank_new = (capacity - jnp.sum(new_before_old, axis=0, dtype=jnp.int32)
                + jnp.sum(new_before_new, axis=1, dtype=jnp.int32))
    ranks = jnp.concatenate([rank_old, rank_new])
    order = jnp.zeros(capacity + count, jnp.int32).at[ranks].set(
        jnp.arange(capacity + count, dtype=jnp.int32), unique_indices=True)
    return order[:capacity]


def _merge_order_sorted(f_old, e_old, f_new, e_new) -> jax.Array:
    """``keep`` of :func:`merge_open_list` by a sort of the N new entries and a binary search
    of each into the (sorted) old list: O(N log N + N log C + C) instead of O(C N + N^2).

    1. The new entries sorted by ``(fitness, empty, index)``: ``lax.sort`` compares floats
       in a total order that equates -0.0 and +0.0 (as ``<`` and ``==`` do), so the order is
       the dense path's new-against-new order, ties by the lower index. (Fitness is never NaN
       here: ``Problem.evaluate`` maps NaN to +inf.)
    2. For the k-th new entry in that order, the old entries not after it: the first old
       index j whose key is strictly above it (the predicate of the dense path's
       ``new_before_old``, monotone in j as the old list is sorted), so that equal keys put
       the old entry first. Its merged rank is that count plus k (strictly increasing in k).
    3. The output slots that a new entry takes are marked; the others take the old entries
       in order: slot r holds old entry ``r - (new entries at slots <= r)``.
    """
    capacity, count = f_old.shape[0], f_new.shape[0]
    index = jnp.arange(count, dtype=jnp.int32)
    f_sorted, e_sorted, perm = lax.sort((f_new, e_new, index), num_keys=3)
    # binary search (as jnp.searchsorted's "scan", unrolled) with the composite key: the
    # answer a (first j with new before old_j, or C) stays in (low, high], or is 0 = high
    low = jnp.zeros((count,), jnp.int32)
    high = jnp.full((count,), capacity, jnp.int32)
    for _ in range(max(1, math.ceil(math.log2(capacity + 1)))):
        mid = (low + high) // 2
        go_left = _before(f_sorted, e_sorted, f_old[mid], e_old[mid])
        low, high = jnp.where(go_left, low, mid), jnp.where(go_left, mid, high)
    rank_new = high + index  # merged rank of the k-th new entry in sorted order
    is_new = jnp.zeros((capacity,), jnp.bool_).at[rank_new].set(True, mode="drop",
                                                                 unique_indices=True)
    new_upto = jnp.cumsum(is_new, dtype=jnp.int32)  # new entries at slots <= r
    slot = jnp.arange(capacity, dtype=jnp.int32)
    return jnp.where(is_new, capacity + perm[jnp.maximum(new_upto - 1, 0)], slot - new_upto)


def merge_open_list(open_list: OpenList, new: OpenList, dense: bool | None = None) -> OpenList:
    """The best C entries of ``open_list`` (sorted, capacity C) and ``new`` (N entries).

    Order: by the key (fitness, empty), so an empty slot comes after every filled node of
    equal fitness (empty slots have fitness +inf); among equal keys the old entry first, then
    the lower index (a stable sort). The order of the kept entries comes from dense
    comparisons (:func:`_merge_order_dense`) while ``C N + N^2 <=
    _DENSE_MERGE_MAX_ENTRIES``, else from a sort of the new entries and a binary search into
    the old list (:func:`_merge_order_sorted`); both give the same indices (tested), then
    one gather of every field. ``dense`` forces one path (None: by the size).
    """
    f_old, f_new = open_list.fitness, new.fitness
    e_old, e_new = ~open_list.filled, ~new.filled
    capacity, count = f_old.shape[0], f_new.shape[0]
    if dense is None:
        dense = capacity * count + count * count <= _DENSE_MERGE_MAX_ENTRIES
    order = _merge_order_dense if dense else _merge_order_sorted
    keep = order(f_old, e_old, f_new, e_new)
    both = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b], axis=0), open_list, new)
    return jax.tree_util.tree_map(lambda a: a[keep], both)


def reopen(open_list: OpenList, num_dims: int) -> OpenList:
    """Every filled node gets its 2D neighbours due again (after h is halved)."""
    remaining = jnp.where(open_list.filled, jnp.int32(2 * num_dims), jnp.int32(0))
    return open_list._replace(remaining=remaining)


def _reopen_if(condition: jax.Array, open_list: OpenList, num_dims: int) -> OpenList:
    reopened = reopen(open_list, num_dims).remaining
    return open_list._replace(remaining=jnp.where(condition, reopened, open_list.remaining))


# ----------------------------------------------------------------------------------------------
# The algorithm


def _capacity(config: Config) -> int:
    if not isinstance(config.capacity_factor, int) or config.capacity_factor < 1:
        raise ValueError(f"capacity_factor must be an integer >= 1; got {config.capacity_factor!r}")
    return config.capacity_factor * config.population_size


def init(config: Config, key, problem, params) -> State:
    """The open list holds the N uniform initial points (N evaluations), sorted by fitness."""
    N, D, C = config.population_size, problem.num_dims, _capacity(config)
    lower, upper = problem.lower, problem.upper
    positions = pop_ops.uniform_population(key, N, lower, upper)
    fitness = problem.evaluate(positions)
    dtype = positions.dtype
    empty = OpenList(
        positions=jnp.broadcast_to(lower[None, :], (C, D)),
        fitness=jnp.full((C,), jnp.inf, dtype),
        axis=jnp.zeros((C,), jnp.int32),
        sign=jnp.ones((C,), jnp.int32),
        cursor=jnp.zeros((C,), jnp.int32),
        remaining=jnp.zeros((C,), jnp.int32),
        filled=jnp.zeros((C,), jnp.bool_),
    )
    roots = OpenList(
        positions=positions,
        fitness=fitness,
        axis=jnp.arange(N, dtype=jnp.int32) % D,  # initial point i starts at axis i mod D
        sign=jnp.ones((N,), jnp.int32),
        cursor=jnp.zeros((N,), jnp.int32),
        remaining=jnp.full((N,), 2 * D, jnp.int32),
        filled=jnp.ones((N,), jnp.bool_),
    )
    i = jnp.argmin(fitness)
    return State(positions=positions, fitness=fitness, best_position=positions[i],
                 best_fitness=fitness[i], num_evals=jnp.asarray(N, jnp.int32),
                 iteration=jnp.asarray(0, jnp.int32), level=jnp.asarray(0, jnp.int32),
                 open=merge_open_list(empty, roots))


def step(config: Config, key, state: State, problem, params):
    """Expand the best open nodes by exactly N neighbours; halve h when none improves."""
    del key  # deterministic: all the randomness is in the initial points
    N, D = config.population_size, problem.num_dims
    lower, upper = problem.lower, problem.upper
    dtype = state.positions.dtype
    open_list = state.open
    # the lattice around the kept nodes is exhausted: refine before expanding
    dry = jnp.sum(open_list.remaining) < N
    level = state.level + dry.astype(jnp.int32)
    open_list = _reopen_if(dry, open_list, D)
    h = jnp.ldexp(params.lattice_fraction * (upper - lower), -level)

    node, offset, taken = expansion_slots(open_list.remaining, N)
    points, axis, sign, is_parent = generate_neighbours(open_list, node, offset, h, lower, upper)
    fitness = problem.evaluate(points)
    best_position, best_fitness = pop_ops.update_best(points, fitness, state.best_position,
                                                      state.best_fitness)

    expanded = open_list._replace(cursor=(open_list.cursor + taken) % (2 * D),
                                  remaining=open_list.remaining - taken)
    children = OpenList(
        positions=points,
        # a neighbour clipped onto its parent is a copy of it: not inserted (an empty entry)
        fitness=jnp.where(is_parent, jnp.inf, fitness),
        axis=axis,
        sign=sign,
        cursor=jnp.zeros((N,), jnp.int32),
        # 2D - 1 due: the way back to the parent is the last move of the cycle, skipped
        remaining=jnp.where(is_parent, 0, 2 * D - 1).astype(jnp.int32),
        filled=~is_parent,
    )
    merged = merge_open_list(expanded, children)
    # jiwoa's reading (module docstring): h halved when no neighbour improves (the best-so-far)
    halve = ~(jnp.min(fitness) < state.best_fitness)
    level = level + halve.astype(jnp.int32)
    merged = _reopen_if(halve, merged, D)

    finite = jnp.isfinite(fitness)
    mean_fitness = (jnp.sum(jnp.where(finite, fitness, 0), dtype=dtype)
                    / jnp.maximum(jnp.sum(finite), 1).astype(dtype))
    info = StepInfo(best_fitness=best_fitness, mean_fitness=mean_fitness,
                    lattice_step=jnp.ldexp(jnp.asarray(params.lattice_fraction, dtype), -level),
                    open_nodes=jnp.sum(merged.remaining > 0, dtype=jnp.int32))
    new_state = State(positions=points, fitness=fitness, best_position=best_position,
                      best_fitness=best_fitness, num_evals=state.num_evals + jnp.int32(N),
                      iteration=state.iteration + 1, level=level, open=merged)
    return new_state, info


SPEC = AlgorithmSpec(
    name="lattice",
    label="A*",
    aliases=("astar",),
    config_type=Config,
    params_type=Params,
    init=init,
    step=step,
    choices={},
    ranges={"lattice_fraction": Range(0.0, 1.0, low_open=True)},
    description="A*-style best-first lattice search with g = 0 (jiwoa's reading of the paper's A*)",
    defaults=("The paper gives none: the search and its one param are jiwoa's reading of the "
              "paper's A* (capacity 4N)."),
    tuned={"lattice_fraction": "0.1 from a sweep of 0.02-0.4 on F1, F3, F4, F5, F7, F9 "
                               "(20 trials x 500 steps; the parameter's docstring)"},
)
make = SPEC.make
