"""Shortest paths on a 2-D or 3-D occupancy grid by A*, in pure JAX (jit- and vmap-able).

This is the paper's path-planning A* baseline in its ordinary form: grid/voxel A* from a start
cell to a goal cell (Hart, Nilsson & Raphael 1968). It is unrelated to ``jiwoa.algorithms.astar``,
the best-first lattice search used as an "A*" arm on the benchmark functions.

Moves and costs
    From a cell, every neighbour that differs by -1, 0 or +1 along each axis (8 moves in 2-D,
    26 in 3-D) at the cost of the move's Euclidean length: 1, sqrt(2) or sqrt(3) cell units.

Anisotropic cells and a climb limit (3-D, optional)
    ``spacing`` gives the cells' extent along each axis (default 1 each); a move then costs the
    Euclidean length of its displacement in those units. ``max_slope`` (3-D only) keeps only
    the moves whose climb is at most ``max_slope`` times their horizontal length,
    ``|dz| sz <= max_slope * sqrt((dx sx)^2 + (dy sy)^2)`` (:func:`move_mask`): no pure
    vertical move, and an up/down move only together with a horizontal one. This is how a
    pitch limit ``mu_max`` is respected: with ``max_slope = tan(mu_max)`` every segment of
    every path climbs at most ``mu_max``. Choosing the vertical cell size
    ``sz = max_slope * sx`` (and ``sx == sy``) keeps all 24 non-vertical moves.

No corner cutting
    A move is allowed only if its target cell is free *and* every axis-aligned intermediate
    cell of the move is free: the cells reached by applying the move along a nonempty proper
    subset of its nonzero axes. A 2-D diagonal (+1, +1) needs (+1, 0) and (0, +1) free; a 3-D
    diagonal (+1, +1, +1) needs all six of (+1, 0, 0), (0, +1, 0), (0, 0, +1), (+1, +1, 0),
    (+1, 0, +1), (0, +1, +1) free. So a path never squeezes between two blocked cells that touch
    at a corner or an edge, and never clips the corner of a single blocked cell. Cells outside
    the grid count as blocked.

Search
    Heuristic h = Euclidean distance to the goal (in ``spacing`` units), which is consistent
    for these moves (each costs the Euclidean length of its displacement), so the first time
    the goal is taken from the open set its g-score is optimal and closed cells are never
    reopened. With ``max_slope = m`` it is the length of the shortest continuous path of
    slope at most m everywhere, ``sqrt(dz^2 + max(dxy, |dz| / m)^2)`` (a climb steeper than m
    needs at least ``|dz| / m`` of horizontal travel): the exact cost of a relaxation in which
    every allowed move is itself a feasible straight path, hence admissible and consistent
    (h(a) <= c(a, b) + h(b)) too, and never below the Euclidean one. The state lives in flat arrays over all G = prod(shape) cells: ``f`` (g + h
    of open cells, inf for unseen and closed ones), ``g``, a closed mask, the parent index and
    the depth (number of moves from the start). Each iteration of a ``lax.while_loop`` takes
    the open cell of minimal f, closes it, and relaxes its K neighbours with one gather and a
    few scatters. The loop ends when the goal is closed or no open cell is left. Which moves are
    allowed from which cell depends only on ``occupied``; it is computed once per call,
    vectorised over the grid ([G, K] booleans), so the loop body never looks at the grid.

    The open set is not a heap (no dynamic sizes in JAX) but a two-level min structure over
    the flat f array: f is cut into blocks of about sqrt(G / (K + 2)) cells and the minimum of
    every block is kept. Selection scans the block minima, then the one block that holds the
    minimum; after the relaxation only the (at most K + 1) touched blocks are re-reduced. One
    iteration therefore costs O(sqrt(G * K)) instead of O(G), every shape stays static, and
    a search costs O(expanded * sqrt(G * K)).

Tie-breaking
    Among open cells of equal f (exactly equal in the working float dtype) the one with the
    lowest flat (C-order) index is expanded first (the block structure selects exactly that
    cell: the lowest block holding the minimum, then the lowest cell in it). The returned cost
    does not depend on this; which of several optimal paths is returned, and ``expanded``, do.

Path
    The path is recovered by following parents from the goal into a fixed buffer of
    ``max_path`` rows (default G, which always suffices). If the optimal path has more than
    ``max_path`` cells, the result keeps its first ``max_path`` cells (from the start),
    ``length == max_path`` and ``truncated`` is True; ``found`` and ``cost`` still describe the
    whole path.

Batching
    ``jax.vmap`` over ``start``/``goal`` (and over ``occupied``) works. A ``custom_vmap`` rule
    runs the batch as one natively batched search (state [B * G], members that are done
    masked out of the scatters) rather than letting vmap turn the ``while_loop`` into one that
    selects between old and new copies of the whole state every iteration; a batch runs as many
    iterations as its longest search. A grid shared by the batch (``in_axes=None``) is not
    copied per member. Nested vmaps are correct but only the innermost one is native.
"""

from __future__ import annotations

import functools
import itertools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jiwoa.numerics import float_dtype

__all__ = ["GridPath", "astar", "move_mask", "moves"]


class GridPath(NamedTuple):
    """Result of :func:`astar`. Under vmap every field gains the batch axis in front."""

    found: jax.Array      # bool []: a path exists
    cost: jax.Array       # float []: its length in cell (``spacing``) units; inf when not found
    cells: jax.Array      # int32 [max_path, ndim]: cells from start to goal; rows past `length`
    #                       repeat the goal (or the start, as given, when not found)
    length: jax.Array     # int32 []: valid rows of `cells` (min(cells on path, max_path); 0 when
    #                       not found)
    expanded: jax.Array   # int32 []: cells taken from the open set (closed), the goal included
    truncated: jax.Array  # bool []: the path has more than max_path cells (then length == max_path)


@functools.lru_cache(maxsize=None)
def moves(ndim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The move set for ``ndim`` (2 or 3) as NumPy arrays.

    Returns ``(offsets, lengths, intermediates)``: ``offsets`` int [K, ndim] (every vector in
    {-1, 0, 1}^ndim but zero, in ``itertools.product`` order), ``lengths`` float64 [K] (their
    Euclidean lengths), and ``intermediates`` int [K, M, ndim] with M = 2**ndim - 2: the
    axis-aligned intermediate cells of each move (see the module docstring), padded with zero
    offsets (the cell itself) where a move has fewer.
    """
    if ndim not in (2, 3):
        raise ValueError(f"ndim must be 2 or 3; got {ndim}")
    offsets = [d for d in itertools.product((-1, 0, 1), repeat=ndim) if any(d)]
    m = 2 ** ndim - 2
    inter = np.zeros((len(offsets), m, ndim), dtype=np.int64)
    for k, d in enumerate(offsets):
        axes = [a for a in range(ndim) if d[a]]
        subsets = [s for r in range(1, len(axes)) for s in itertools.combinations(axes, r)]
        for j, s in enumerate(subsets):
            for a in s:
                inter[k, j, a] = d[a]
    off = np.array(offsets, dtype=np.int64)
    lengths = np.sqrt(np.sum(off * off, axis=1).astype(np.float64))
    for arr in (off, lengths, inter):
        arr.setflags(write=False)
    return off, lengths, inter


_SLOPE_RTOL = 1e-9  # a move exactly at the climb limit counts as within it


def move_mask(ndim: int, spacing=None, max_slope: float | None = None) -> np.ndarray:
    """bool [K]: which moves of :func:`moves` (``ndim``) are used under a climb limit.

    With ``max_slope`` (3-D only) move k is kept iff its climb is at most ``max_slope`` times
    its horizontal length, both in ``spacing`` units (default 1 per axis):
    ``|dz| sz <= max_slope * sqrt((dx sx)^2 + (dy sy)^2)`` (up to a relative 1e-9), so no
    pure vertical move is ever kept. Without ``max_slope`` every move is kept.
    """
    off, _, _ = moves(ndim)
    if max_slope is None:
        return np.ones(len(off), dtype=bool)
    sp = np.ones(ndim) if spacing is None else np.asarray(spacing, dtype=np.float64)
    d = off * sp[None, :]
    climb = np.abs(d[:, 2])
    horiz = np.hypot(d[:, 0], d[:, 1])
    return climb <= float(max_slope) * (1.0 + _SLOPE_RTOL) * horiz


def _block_size(size: int, num_moves: int) -> int:
    """Cells per selection block: about sqrt(G / (K + 2)) balances the per-iteration work
    (scan the block minima, scan one block, refresh the K + 1 touched blocks)."""
    return max(1, min(size, int(round(math.sqrt(size / (num_moves + 2))))))


def _allowed_moves(occupied: jax.Array) -> jax.Array:
    """[G, K] bool: move k from flat cell c is allowed (c free, target and intermediates free)."""
    shape = occupied.shape
    off, _, inter = moves(len(shape))
    padded = jnp.pad(occupied, 1, constant_values=True)

    def blocked_at(d):  # [*shape]: is cell x + d blocked (outside = blocked)?
        return padded[tuple(slice(1 + int(di), 1 + int(di) + n) for di, n in zip(d, shape))]

    free = ~occupied
    rows = []
    for k in range(len(off)):
        ok = free & ~blocked_at(off[k])
        for d in inter[k]:
            if np.any(d):  # skip the zero padding
                ok = ok & ~blocked_at(d)
        rows.append(ok.reshape(-1))
    return jnp.stack(rows, axis=1)


def _cell_argument(name: str, value, ndim: int) -> jax.Array:
    arr = jnp.asarray(value)
    if arr.shape != (ndim,):
        raise ValueError(f"{name} must have shape ({ndim},) for a {ndim}-D grid; got shape "
                         f"{tuple(arr.shape)}")
    if not jnp.issubdtype(arr.dtype, jnp.integer):
        raise ValueError(f"{name} must hold integer cell indices; got dtype {arr.dtype}")
    return arr.astype(jnp.int32)


def astar(occupied: jax.Array, start: jax.Array, goal: jax.Array, *,
          max_path: int | None = None, dtype=None, spacing=None,
          max_slope: float | None = None) -> GridPath:
    """Optimal 8-/26-connected path on an occupancy grid, without corner cutting (A*).

    Args:
      occupied: bool [nx, ny] or [nx, ny, nz], True = blocked (integer arrays are read as
        ``!= 0``). Its shape is static; its values may be traced.
      start, goal: int [ndim] cell indices (may be traced). Out of range or on a blocked cell
        gives ``found=False``, ``cost=inf``, ``expanded=0`` (no error).
      max_path: rows of ``GridPath.cells`` (static); default ``prod(shape)``, enough for any
        path. A longer optimal path is truncated to its first ``max_path`` cells and flagged by
        ``truncated``; ``found`` and ``cost`` are unaffected.
      dtype: float dtype of ``cost`` and of the search's g/f scores (any floating dtype);
        default ``None``: JAX's default float dtype, float32 unless x64 is enabled
        (:func:`jiwoa.numerics.float_dtype`). float64 needs jax x64 enabled.
      spacing: the cells' extent per axis (``ndim`` positive numbers, static); default
        ``None``: 1 each (the plain grid). Move costs, the heuristic and ``cost`` are in these
        units.
      max_slope: 3-D only (static): keep only the moves that climb at most ``max_slope`` times
        their horizontal length (:func:`move_mask`; a pitch limit ``mu`` is
        ``max_slope = tan(mu)``); the heuristic becomes the slope-limited distance (module
        docstring). A goal that cannot be reached under the limit gives ``found=False``.
        Default ``None``: no limit.

    Returns:
      :class:`GridPath`. ``start == goal`` (free) gives found, cost 0, length 1, expanded 1.

    Raises:
      ValueError: on a bad python-level argument (ndim of ``occupied``, shapes/dtypes of
        ``start``/``goal``, ``max_path``, ``dtype``), before anything is traced.
    """
    occ = jnp.asarray(occupied)
    if occ.ndim not in (2, 3):
        raise ValueError(f"occupied must be a 2-D or 3-D array; got shape {tuple(occ.shape)}")
    if any(n < 1 for n in occ.shape):
        raise ValueError(f"occupied must have no empty axis; got shape {tuple(occ.shape)}")
    if occ.dtype != jnp.bool_:
        if not jnp.issubdtype(occ.dtype, jnp.integer):
            raise ValueError(f"occupied must be a bool (or integer 0/1) array; got dtype "
                             f"{occ.dtype}")
        occ = occ != 0
    shape = tuple(int(n) for n in occ.shape)
    ndim = len(shape)
    size = math.prod(shape)
    if size > 2 ** 31 - 2:
        raise ValueError(f"occupied has {size} cells; at most 2**31 - 2 are supported (int32)")
    start = _cell_argument("start", start, ndim)
    goal = _cell_argument("goal", goal, ndim)
    if max_path is None:
        max_path = size
    if isinstance(max_path, bool) or not isinstance(max_path, (int, np.integer)) or max_path < 1:
        raise ValueError(f"max_path must be a positive int or None; got {max_path!r}")
    max_path = int(max_path)
    fdt = float_dtype(dtype)
    if spacing is not None:
        try:
            spacing = tuple(float(v) for v in np.asarray(spacing, dtype=np.float64).reshape(-1))
        except (TypeError, ValueError):
            raise ValueError(f"spacing must be {ndim} positive numbers; got {spacing!r}") from None
        if len(spacing) != ndim or not all(math.isfinite(v) and v > 0 for v in spacing):
            raise ValueError(f"spacing must be {ndim} positive numbers; got {spacing!r}")
    if max_slope is not None:
        if ndim != 3:
            raise ValueError("max_slope (a climb limit) applies to 3-D grids only")
        if (isinstance(max_slope, bool) or not isinstance(max_slope, (int, float, np.floating,
                                                                      np.integer))
                or not math.isfinite(float(max_slope)) or float(max_slope) <= 0):
            raise ValueError(f"max_slope must be a positive finite number; got {max_slope!r}")
        max_slope = float(max_slope)
    return _search(occ, start, goal, max_path, fdt, spacing=spacing, max_slope=max_slope)


def _search(occ, start, goal, max_path, fdt, block=None, spacing=None,
            max_slope=None) -> GridPath:
    """One search; under ``jax.vmap`` the whole batch runs as one natively batched search."""
    ndim = occ.ndim

    @jax.custom_batching.custom_vmap
    def one(occ, start, goal):
        out = _batched_search(occ[None], start[None], goal[None], max_path, fdt, block,
                              spacing, max_slope)
        return jax.tree.map(lambda x: x[0], out)

    @one.def_vmap
    def _rule(axis_size, in_batched, occ, start, goal):
        occ_b, start_b, goal_b = in_batched
        occ = occ if occ_b else occ[None]                           # [B or 1, *shape]
        start = start if start_b else jnp.broadcast_to(start[None], (axis_size, ndim))
        goal = goal if goal_b else jnp.broadcast_to(goal[None], (axis_size, ndim))
        out = _batched_search(occ, start, goal, max_path, fdt, block, spacing, max_slope)
        return out, jax.tree.map(lambda _: True, out)

    return one(occ, start, goal)


def _batched_search(occ, start, goal, max_path, fdt, block=None, spacing=None,
                    max_slope=None) -> GridPath:
    """B searches in lockstep. occ [B or 1, *shape] bool, start/goal [B, ndim] int32.

    All state is flat over the B * G (member, cell) pairs, so that one iteration is a couple of
    row reductions, one row gather from the move table and a few 1-D scatters, with members that
    are done masked out of the scatters (no per-iteration select of the whole state, which is
    what ``jax.vmap`` of a single-search ``while_loop`` would do).
    """
    shape = occ.shape[1:]
    ndim = len(shape)
    size = math.prod(shape)
    nocc = occ.shape[0]
    batch = start.shape[0]
    blk = _block_size(size, len(moves(ndim)[0])) if block is None else min(int(block), size)
    nblk = -(-size // blk)
    size_p = nblk * blk                                              # padded with inf cells
    total_size = batch * size_p
    off, lengths, _ = moves(ndim)
    strides = np.array([math.prod(shape[a + 1:]) for a in range(ndim)], dtype=np.int64)
    dflat = jnp.asarray(off @ strides, dtype=jnp.int32)            # [K]
    if spacing is not None:                                          # anisotropic cells
        lengths = np.linalg.norm(off * np.asarray(spacing)[None, :], axis=1)
    step = jnp.asarray(lengths, dtype=fdt)                           # [K]
    enabled = move_mask(ndim, spacing, max_slope)                    # [K] climb limit
    dims = jnp.asarray(shape, dtype=jnp.int32)
    strides_j = jnp.asarray(strides, dtype=jnp.int32)
    inf = jnp.asarray(jnp.inf, dtype=fdt)
    rows = jnp.arange(batch, dtype=jnp.int32)
    row0 = rows * size_p                                             # [B] state offsets
    brow0 = rows * nblk                                              # [B] block offsets
    occ_row0 = rows * size if nocc == batch else jnp.zeros((batch,), jnp.int32)

    def flat(c):                                                     # [B, ndim] -> [B]
        return jnp.sum(jnp.clip(c, 0, dims[None, :] - 1) * strides_j[None, :],
                       axis=1).astype(jnp.int32)

    def unflat(i):                                                   # [B] -> [B, ndim]
        return ((i[:, None] // strides_j[None, :]) % dims[None, :]).astype(jnp.int32)

    occ_flat = occ.reshape(-1)
    in_range = jnp.all((start >= 0) & (start < dims[None, :]) & (goal >= 0)
                       & (goal < dims[None, :]), axis=1)
    s, t = flat(start), flat(goal)
    valid = in_range & ~occ_flat[occ_row0 + s] & ~occ_flat[occ_row0 + t]

    allowed = jax.vmap(_allowed_moves)(occ).reshape(nocc * size, -1)  # [Bo * G, K]
    if not enabled.all():
        allowed = allowed & jnp.asarray(enabled)[None, :]
    coords = jnp.stack(jnp.unravel_index(jnp.arange(size, dtype=jnp.int32), shape), axis=1)
    diff = (coords[None, :, :] - goal[:, None, :]).astype(fdt)       # [B, G, ndim]
    if spacing is not None:
        diff = diff * jnp.asarray(spacing, dtype=fdt)[None, None, :]
    if max_slope is None:
        h = jnp.sqrt(jnp.sum(diff * diff, axis=2))                   # [B, G]
    else:  # slope-limited distance: at least |dz| / m of horizontal travel
        m = max_slope * (1.0 + _SLOPE_RTOL)
        dz = jnp.abs(diff[..., 2])
        hxy2 = jnp.maximum(diff[..., 0] ** 2 + diff[..., 1] ** 2, (dz / m) ** 2)
        h = jnp.sqrt(hxy2 + dz * dz)
    h = jnp.pad(h, ((0, 0), (0, size_p - size))).reshape(-1)         # [B * Gp]
    iota_blk = jnp.arange(nblk, dtype=jnp.int32)
    iota_in = jnp.arange(blk, dtype=jnp.int32)

    start_idx = jnp.where(valid, row0 + s, total_size)
    g0 = jnp.full((total_size,), inf).at[start_idx].set(0, mode="drop")
    f0 = jnp.full((total_size,), inf).at[start_idx].set(h[row0 + s], mode="drop")
    b0 = jnp.min(f0.reshape(batch * nblk, blk), axis=1)
    init = (f0, b0, g0, jnp.zeros((total_size,), jnp.bool_),
            jnp.full((total_size,), -1, jnp.int32), jnp.zeros((total_size,), jnp.int32),
            jnp.zeros((batch,), jnp.int32), ~valid)

    def cond(state):
        return jnp.any(~state[-1])

    def body(state):
        f, bmin, g, closed, parent, depth, nexp, done = state
        # selection: lowest block holding the minimum, then lowest cell in it = lowest index
        bm = bmin.reshape(batch, nblk)
        fmin = jnp.min(bm, axis=1)                                   # [B]
        j = jnp.min(jnp.where(bm == fmin[:, None], iota_blk[None, :], nblk), axis=1)
        live = ~done & (fmin < inf)
        j = jnp.where(live, j, 0)
        block = f.reshape(batch * nblk, blk)[brow0 + j]              # [B, blk]
        w = jnp.min(jnp.where(block == fmin[:, None], iota_in[None, :], blk), axis=1)
        n = jnp.where(live, j * blk + w, 0)
        at_goal = live & (n == t)
        pop = jnp.where(live, row0 + n, total_size)
        f = f.at[pop].set(inf, mode="drop")
        closed = closed.at[pop].set(True, mode="drop")
        nexp = nexp + live.astype(jnp.int32)
        expand = live & ~at_goal
        ok = allowed[occ_row0 + n] & expand[:, None]                 # [B, K]
        nb = row0[:, None] + jnp.where(ok, n[:, None] + dflat[None, :], 0)
        new = g[row0 + n][:, None] + step[None, :]                   # [B, K]
        better = ok & ~closed[nb] & (new < g[nb])
        idx = jnp.where(better, nb, total_size).reshape(-1)          # total_size = dropped
        g = g.at[idx].set(new.reshape(-1), mode="drop")
        f = f.at[idx].set((new + h[nb]).reshape(-1), mode="drop")
        parent = parent.at[idx].set(jnp.broadcast_to(n[:, None], nb.shape).reshape(-1),
                                    mode="drop")
        depth = depth.at[idx].set(jnp.broadcast_to(depth[row0 + n][:, None] + 1,
                                                   nb.shape).reshape(-1), mode="drop")
        # refresh the minima of the blocks touched: n's and its neighbours'
        touched = jnp.concatenate([n[:, None], jnp.where(better, nb - row0[:, None],
                                                         n[:, None])], axis=1) // blk
        tb = (brow0[:, None] + touched).reshape(-1)                  # [B * (K + 1)]
        bmin = bmin.at[tb].set(jnp.min(f.reshape(batch * nblk, blk)[tb], axis=1))
        return f, bmin, g, closed, parent, depth, nexp, done | ~live | at_goal

    _, _, g, closed, parent, depth, expanded, _ = lax.while_loop(cond, body, init)

    found = valid & closed[row0 + t]
    cost = jnp.where(found, g[row0 + t], inf)
    total = jnp.where(found, depth[row0 + t] + 1, 0)                 # cells on the path
    length = jnp.minimum(total, max_path).astype(jnp.int32)
    truncated = total > max_path
    fill = jnp.where(found[:, None], goal, start)
    cells0 = jnp.broadcast_to(fill[:, None, :], (batch, max_path, ndim)).astype(jnp.int32)

    def walk_cond(w):
        return jnp.any(w[0] >= 0)

    def walk_body(w):
        i, node, cells = w                                           # [B], [B], [B, P, ndim]
        active = i >= 0
        col = jnp.where(active & (i < max_path), i, max_path)        # rows >= max_path dropped
        cells = cells.at[rows, col].set(unflat(node), mode="drop")
        node = jnp.where(active, parent[row0 + jnp.maximum(node, 0)], node)
        return jnp.where(active, i - 1, i), node, cells

    _, _, cells = lax.while_loop(walk_cond, walk_body, (total - 1, t, cells0))
    return GridPath(found=found, cost=cost, cells=cells, length=length,
                    expanded=expanded, truncated=truncated)
