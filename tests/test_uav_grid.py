"""Grid/voxel A* (jiwoa.uav.grid) against a plain-Python heapq A* with the same moves and rule.

Two grid shapes only (12x10 and 6x5x4), each compiled once by the module-level jitted
functions below and reused by every test.
"""

import heapq
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jiwoa.uav import grid

SHAPE2 = (12, 10)
SHAPE3 = (6, 5, 4)
SHAPES = [SHAPE2, SHAPE3]

_astar = jax.jit(grid.astar)
_astar_pairs = jax.jit(jax.vmap(grid.astar, in_axes=(None, 0, 0)))
_astar_all = jax.jit(jax.vmap(grid.astar, in_axes=(0, 0, 0)))
_astar_nested = jax.jit(jax.vmap(jax.vmap(grid.astar, in_axes=(None, 0, 0)),
                                 in_axes=(0, None, None)))
_astar_cap5 = jax.jit(lambda o, s, g: grid.astar(o, s, g, max_path=5))


# --------------------------------------------------------------------------------------------
# The oracle: textbook A* with a binary heap, written from the rule, not from the module
# --------------------------------------------------------------------------------------------

def _is_free(occ, c):
    return all(0 <= c[a] < occ.shape[a] for a in range(occ.ndim)) and not occ[tuple(c)]


def move_allowed(occ, c, d):
    """Target c + d and every axis-aligned intermediate cell (nonempty subsets of d's nonzero
    axes; the full set is the target) must be in the grid and free."""
    axes = [a for a in range(occ.ndim) if d[a] != 0]
    for r in range(1, len(axes) + 1):
        for subset in itertools.combinations(axes, r):
            cell = list(c)
            for a in subset:
                cell[a] += d[a]
            if not _is_free(occ, cell):
                return False
    return True


def oracle(occ, start, goal):
    """(cost, path as a list of tuples) or (inf, None); float64, Euclidean heuristic."""
    occ = np.asarray(occ, dtype=bool)
    start, goal = tuple(int(v) for v in start), tuple(int(v) for v in goal)
    if not (_is_free(occ, start) and _is_free(occ, goal)):
        return math.inf, None
    deltas = [d for d in itertools.product((-1, 0, 1), repeat=occ.ndim) if any(d)]

    def h(c):
        return math.dist(c, goal)

    best = {start: 0.0}
    parent = {start: None}
    closed = set()
    heap = [(h(start), 0.0, start)]
    while heap:
        _, g, c = heapq.heappop(heap)
        if c in closed:
            continue
        closed.add(c)
        if c == goal:
            path = [c]
            while parent[path[-1]] is not None:
                path.append(parent[path[-1]])
            return g, path[::-1]
        for d in deltas:
            if not move_allowed(occ, c, d):
                continue
            nxt = tuple(ci + di for ci, di in zip(c, d))
            ng = g + math.sqrt(sum(di * di for di in d))
            if nxt not in closed and ng < best.get(nxt, math.inf):
                best[nxt] = ng
                parent[nxt] = c
                heapq.heappush(heap, (ng + h(nxt), ng, nxt))
    return math.inf, None


def reachable(occ, start):
    """Number of cells reachable from a free start (start included)."""
    occ = np.asarray(occ, dtype=bool)
    deltas = [d for d in itertools.product((-1, 0, 1), repeat=occ.ndim) if any(d)]
    seen, todo = {tuple(start)}, [tuple(start)]
    while todo:
        c = todo.pop()
        for d in deltas:
            nxt = tuple(ci + di for ci, di in zip(c, d))
            if nxt not in seen and move_allowed(occ, c, d):
                seen.add(nxt)
                todo.append(nxt)
    return len(seen)


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------

def random_case(shape, seed, density):
    rng = np.random.default_rng(seed)
    occ = rng.random(shape) < density
    free = np.argwhere(~occ)
    if len(free) == 0:
        occ.flat[0] = False
        free = np.argwhere(~occ)
    start, goal = free[rng.integers(len(free), size=2)]
    return occ, start.astype(np.int32), goal.astype(np.int32)


def run(occ, start, goal, fn=_astar):
    out = fn(jnp.asarray(occ), jnp.asarray(start, jnp.int32), jnp.asarray(goal, jnp.int32))
    return jax.tree.map(np.asarray, out)


def check_path(occ, start, goal, res):
    """The returned path is a valid path of cost res.cost from start to goal."""
    n = int(res.length)
    cells = res.cells
    assert n >= 1 and not bool(res.truncated)
    assert tuple(cells[0]) == tuple(start) and tuple(cells[n - 1]) == tuple(goal)
    assert (cells[n:] == np.asarray(goal)[None, :]).all()      # padding repeats the goal
    total = 0.0
    for a, b in zip(cells[:n - 1], cells[1:n]):
        d = tuple(int(v) for v in b - a)
        assert all(abs(v) <= 1 for v in d) and any(d), (a, b)
        assert move_allowed(occ, tuple(a), d), (a, b)
        total += math.sqrt(sum(v * v for v in d))
    assert all(_is_free(occ, tuple(c)) for c in cells[:n])
    np.testing.assert_allclose(total, float(res.cost), rtol=1e-5, atol=1e-6)


def assert_not_found(res, start, expanded=None):
    assert not bool(res.found)
    assert np.isinf(res.cost) and res.cost > 0
    assert int(res.length) == 0 and not bool(res.truncated)
    assert (res.cells == np.asarray(start, np.int32)[None, :]).all()
    if expanded is not None:
        assert int(res.expanded) == expanded


# --------------------------------------------------------------------------------------------
# Against the oracle
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("shape", SHAPES, ids=["2d", "3d"])
@settings(max_examples=60)
@given(seed=st.integers(0, 2 ** 31 - 1), density=st.floats(0.0, 0.5))
def test_random_grids_match_oracle_and_paths_are_valid(shape, seed, density):
    occ, start, goal = random_case(shape, seed, density)
    res = run(occ, start, goal)
    cost, path = oracle(occ, start, goal)
    assert bool(res.found) == (path is not None)
    assert res.cost.dtype == np.float32 and res.cells.dtype == np.int32
    assert res.cells.shape == (math.prod(shape), len(shape))
    if path is None:
        assert_not_found(res, start, expanded=reachable(occ, start))
        return
    np.testing.assert_allclose(float(res.cost), cost, rtol=1e-4)
    # 1, sqrt 2, sqrt 3 are independent over the rationals: equal cost => equal move count
    assert int(res.length) == len(path)
    assert int(res.length) <= int(res.expanded) <= reachable(occ, start)
    check_path(occ, start, goal, res)


def test_known_costs_on_open_grids():
    res = run(np.zeros(SHAPE2, bool), [0, 0], [11, 9])
    np.testing.assert_allclose(res.cost, 9 * math.sqrt(2) + 2, rtol=1e-6)
    assert int(res.length) == 12
    check_path(np.zeros(SHAPE2, bool), [0, 0], [11, 9], res)
    res = run(np.zeros(SHAPE3, bool), [0, 0, 0], [5, 4, 3])
    np.testing.assert_allclose(res.cost, 3 * math.sqrt(3) + math.sqrt(2) + 1, rtol=1e-6)
    assert int(res.length) == 6
    res = run(np.zeros(SHAPE2, bool), [2, 0], [2, 9])
    np.testing.assert_allclose(res.cost, 9.0, rtol=1e-6)
    assert (res.cells[:10] == np.stack([np.full(10, 2), np.arange(10)], 1)).all()


def test_detour_through_a_single_gap():
    """Optimal only if the search is admissible: a greedy or over-weighted heuristic heads
    straight for the wall and pays for it."""
    occ = np.zeros(SHAPE2, bool)
    occ[6, 1:] = True                                          # wall at x = 6, gap at y = 0
    res = run(occ, [0, 5], [11, 5])
    np.testing.assert_allclose(res.cost, 9 * math.sqrt(2) + 3, rtol=1e-6)
    check_path(occ, [0, 5], [11, 5], res)
    occ3 = np.ones(SHAPE3, bool)
    occ3[:3] = occ3[4:] = False                                # wall x = 3, hole at (3, 0, 0)
    occ3[3, 0, 0] = False
    res = run(occ3, [0, 4, 3], [5, 4, 3])
    np.testing.assert_allclose(res.cost, 3 * math.sqrt(3) + 3 * math.sqrt(2) + 4, rtol=1e-6)
    check_path(occ3, [0, 4, 3], [5, 4, 3], res)


def test_straight_corridor():
    occ = np.ones(SHAPE2, bool)
    occ[3, 1:9] = False                                        # a 1-wide corridor along y
    res = run(occ, [3, 1], [3, 8])
    assert bool(res.found)
    np.testing.assert_allclose(res.cost, 7.0, rtol=1e-6)
    assert int(res.length) == 8 and int(res.expanded) == 8
    np.testing.assert_array_equal(res.cells[:8], np.stack([np.full(8, 3), np.arange(1, 9)], 1))
    occ3 = np.ones(SHAPE3, bool)
    occ3[2, 3, :] = False                                      # a shaft along z
    res = run(occ3, [2, 3, 0], [2, 3, 3])
    np.testing.assert_allclose(res.cost, 3.0, rtol=1e-6)
    np.testing.assert_array_equal(res.cells[:4, 2], np.arange(4))


# --------------------------------------------------------------------------------------------
# The corner rule
# --------------------------------------------------------------------------------------------

def test_no_corner_cutting_2d():
    occ = np.zeros(SHAPE2, bool)
    occ[0, 1] = True                                           # one blocked corner: go around
    res = run(occ, [0, 0], [1, 1])
    np.testing.assert_allclose(res.cost, 2.0, rtol=1e-6)
    np.testing.assert_array_equal(res.cells[:3], [[0, 0], [1, 0], [1, 1]])
    occ[1, 0] = True                                           # two diagonal blocks: sealed
    assert_not_found(run(occ, [0, 0], [1, 1]), [0, 0], expanded=1)
    # a diagonal wall of single cells is not leaky
    occ = np.zeros(SHAPE2, bool)
    for i in range(10):
        occ[i, 9 - i] = True
    occ[10:, :] = True
    assert_not_found(run(occ, [0, 0], [9, 9]), [0, 0], expanded=reachable(occ, [0, 0]))


def test_no_corner_cutting_3d():
    occ = np.zeros(SHAPE3, bool)
    occ[1, 0, 0] = True                                        # blocks the edge (1,0,0)
    res = run(occ, [0, 0, 0], [1, 1, 1])
    np.testing.assert_allclose(res.cost, 1 + math.sqrt(2), rtol=1e-6)
    check_path(occ, [0, 0, 0], [1, 1, 1], res)
    occ = np.zeros(SHAPE3, bool)
    occ[1, 1, 0] = True                                        # a face-diagonal intermediate
    res = run(occ, [0, 0, 0], [1, 1, 1])
    assert float(res.cost) > math.sqrt(3) + 1e-3
    np.testing.assert_allclose(res.cost, oracle(occ, [0, 0, 0], [1, 1, 1])[0], rtol=1e-6)


# --------------------------------------------------------------------------------------------
# Degenerate inputs
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("shape", SHAPES, ids=["2d", "3d"])
def test_goal_walled_off(shape):
    occ = np.zeros(shape, bool)
    goal = np.array([s - 2 for s in shape])
    lo, hi = goal - 1, goal + 2
    occ[tuple(slice(a, b) for a, b in zip(lo, hi))] = True     # a shell around the goal
    occ[tuple(goal)] = False
    start = np.zeros(len(shape), np.int32)
    res = run(occ, start, goal)
    assert_not_found(res, start, expanded=reachable(occ, start))


@pytest.mark.parametrize("shape", SHAPES, ids=["2d", "3d"])
def test_start_equals_goal(shape):
    c = np.array([1] * len(shape), np.int32)
    res = run(np.zeros(shape, bool), c, c)
    assert bool(res.found) and float(res.cost) == 0.0
    assert int(res.length) == 1 and int(res.expanded) == 1
    assert (res.cells == c[None, :]).all()


@pytest.mark.parametrize("shape", SHAPES, ids=["2d", "3d"])
def test_blocked_or_out_of_range_endpoints(shape):
    occ = np.zeros(shape, bool)
    a = np.zeros(len(shape), np.int32)
    b = np.array([s - 1 for s in shape], np.int32)
    occ[tuple(a)] = True
    assert_not_found(run(occ, a, b), a, expanded=0)            # blocked start
    assert_not_found(run(occ, b, a), b, expanded=0)            # blocked goal
    occ[tuple(a)] = False
    for bad in (np.array([-1] + [0] * (len(shape) - 1)), np.array(shape) + 0,
                np.array([0] * (len(shape) - 1) + [shape[-1]])):
        assert_not_found(run(occ, bad, b), bad, expanded=0)
        assert_not_found(run(occ, b, bad), b, expanded=0)
    occ[:] = True
    assert_not_found(run(occ, a, a), a, expanded=0)            # start == goal, blocked


# --------------------------------------------------------------------------------------------
# Batching, max_path, dtype
# --------------------------------------------------------------------------------------------

def _stack(results):
    return jax.tree.map(lambda *xs: np.stack(xs), *results)


def _assert_same(batched, looped):
    for name in grid.GridPath._fields:
        np.testing.assert_array_equal(getattr(batched, name), getattr(looped, name), err_msg=name)


@pytest.mark.parametrize("shape", SHAPES, ids=["2d", "3d"])
def test_vmap_over_pairs_equals_loop(shape):
    occ, _, _ = random_case(shape, 7, 0.25)
    free = np.argwhere(~occ)
    rng = np.random.default_rng(1)
    pairs = free[rng.integers(len(free), size=(5, 2))].astype(np.int32)
    pairs[1, 1] = pairs[1, 0]                                  # start == goal in the batch
    pairs[2, 0] = -1                                           # out of range start
    batched = run(occ, pairs[:, 0], pairs[:, 1], fn=_astar_pairs)
    looped = _stack([run(occ, s, g) for s, g in pairs])
    _assert_same(batched, looped)
    assert bool(batched.found[1]) and not bool(batched.found[2])


def test_vmap_over_grids_and_nested_vmap_equal_loops():
    cases = [random_case(SHAPE2, seed, 0.3) for seed in range(3)]
    occs = np.stack([c[0] for c in cases])
    starts = np.stack([c[1] for c in cases])
    goals = np.stack([c[2] for c in cases])
    _assert_same(run(occs, starts, goals, fn=_astar_all),
                 _stack([run(o, s, g) for o, s, g in zip(occs, starts, goals)]))
    nested = run(occs, starts, goals, fn=_astar_nested)        # [grid, pair]
    looped = _stack([_stack([run(o, s, g) for s, g in zip(starts, goals)]) for o in occs])
    _assert_same(nested, looped)


_by_block = {b: jax.jit(lambda o, s, g, b=b: grid._search(o, s, g, SHAPE2[0] * SHAPE2[1],
                                                           jnp.dtype(jnp.float32), block=b))
             for b in (1, 7, SHAPE2[0] * SHAPE2[1])}


def test_block_size_does_not_change_the_result():
    """The two-level selection is exact: any block size (1, not dividing G, one block) picks
    the same cell every iteration, so every field is identical."""
    for seed in range(3):
        occ, start, goal = random_case(SHAPE2, seed, 0.3)
        ref = run(occ, start, goal)
        for fn in _by_block.values():
            _assert_same(run(occ, start, goal, fn=fn), ref)


def test_max_path_truncates_and_flags():
    occ = np.zeros(SHAPE2, bool)
    full = run(occ, [0, 0], [11, 9])
    res = run(occ, [0, 0], [11, 9], fn=_astar_cap5)
    assert bool(res.found) and bool(res.truncated) and int(res.length) == 5
    assert res.cells.shape == (5, 2)
    np.testing.assert_allclose(res.cost, full.cost)
    np.testing.assert_array_equal(res.cells, full.cells[:5])
    short = run(occ, [0, 0], [3, 1], fn=_astar_cap5)           # 4 cells: fits, padded by goal
    assert bool(short.found) and not bool(short.truncated) and int(short.length) == 4
    np.testing.assert_array_equal(short.cells[4], [3, 1])
    res = run(occ, [0, 0], [3, 4], fn=_astar_cap5)             # exactly 5 cells
    assert int(res.length) == 5 and not bool(res.truncated)


def test_float64_when_x64_enabled():
    occ, start, goal = random_case(SHAPE2, 3, 0.3)
    cost, path = oracle(occ, start, goal)
    assert path is not None
    with jax.enable_x64(True):
        res = grid.astar(jnp.asarray(occ), jnp.asarray(start), jnp.asarray(goal),
                         dtype=jnp.float64)
        assert res.cost.dtype == jnp.float64
        np.testing.assert_allclose(float(res.cost), cost, rtol=1e-12)
    with jax.enable_x64(False):
        with pytest.raises(ValueError, match="dtype"):
            grid.astar(jnp.asarray(occ), start, goal, dtype=jnp.float64)


def test_python_level_validation():
    occ = np.zeros(SHAPE2, bool)
    z = np.zeros(2, np.int32)
    with pytest.raises(ValueError, match="occupied"):
        grid.astar(np.zeros(5, bool), np.zeros(1, np.int32), np.zeros(1, np.int32))
    with pytest.raises(ValueError, match="occupied"):
        grid.astar(np.zeros((2, 2, 2, 2), bool), np.zeros(4, np.int32), np.zeros(4, np.int32))
    with pytest.raises(ValueError, match="occupied"):
        grid.astar(np.zeros(SHAPE2, np.float32), z, z)
    with pytest.raises(ValueError, match="start"):
        grid.astar(occ, np.zeros(3, np.int32), z)
    with pytest.raises(ValueError, match="goal"):
        grid.astar(occ, z, np.zeros((1, 2), np.int32))
    with pytest.raises(ValueError, match="goal"):
        grid.astar(occ, z, np.zeros(2, np.float32))
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="max_path"):
            grid.astar(occ, z, z, max_path=bad)
    with pytest.raises(ValueError, match="dtype"):
        grid.astar(occ, z, z, dtype=jnp.int32)


def test_move_table():
    for ndim, k, m in ((2, 8, 2), (3, 26, 6)):
        off, lengths, inter = grid.moves(ndim)
        assert off.shape == (k, ndim) and inter.shape == (k, m, ndim)
        np.testing.assert_allclose(lengths, np.linalg.norm(off, axis=1))
        for d, ds in zip(off, inter):
            nz = int(np.count_nonzero(d))
            assert int(np.count_nonzero(np.any(ds != 0, axis=1))) == 2 ** nz - 2


# --------------------------------------------------------------------------------------------
# Anisotropic cells and a climb limit (3-D pitch limit)
# --------------------------------------------------------------------------------------------

def _climb_ok(d, spacing, max_slope):
    dx, dy, dz = (float(v) * s for v, s in zip(d, spacing))
    return abs(dz) <= max_slope * (1 + 1e-9) * math.hypot(dx, dy)


def sloped_oracle(occ, start, goal, spacing, max_slope):
    """heapq A* (Dijkstra order: h = 0, so independent of the module's heuristic) over the moves
    that climb at most max_slope of their horizontal length, with Euclidean costs in spacing
    units."""
    occ = np.asarray(occ, dtype=bool)
    start, goal = tuple(int(v) for v in start), tuple(int(v) for v in goal)
    if not (_is_free(occ, start) and _is_free(occ, goal)):
        return math.inf
    deltas = [d for d in itertools.product((-1, 0, 1), repeat=3)
              if any(d) and _climb_ok(d, spacing, max_slope)]
    best, closed, heap = {start: 0.0}, set(), [(0.0, start)]
    while heap:
        g, c = heapq.heappop(heap)
        if c in closed:
            continue
        closed.add(c)
        if c == goal:
            return g
        for d in deltas:
            if move_allowed(occ, c, d):
                nxt = tuple(ci + di for ci, di in zip(c, d))
                ng = g + math.sqrt(sum((di * s) ** 2 for di, s in zip(d, spacing)))
                if nxt not in closed and ng < best.get(nxt, math.inf):
                    best[nxt] = ng
                    heapq.heappush(heap, (ng, nxt))
    return math.inf


def check_sloped_path(occ, start, goal, res, spacing, max_slope):
    n = int(res.length)
    cells = res.cells
    assert tuple(cells[0]) == tuple(start) and tuple(cells[n - 1]) == tuple(goal)
    total = 0.0
    for a, b in zip(cells[:n - 1], cells[1:n]):
        d = tuple(int(v) for v in b - a)
        assert all(abs(v) <= 1 for v in d) and any(d)
        assert move_allowed(occ, tuple(a), d)
        assert _climb_ok(d, spacing, max_slope), (a, b)   # every segment within the limit
        total += math.sqrt(sum((v * s) ** 2 for v, s in zip(d, spacing)))
    np.testing.assert_allclose(total, float(res.cost), rtol=1e-5)


SLOPE_CASES = [((1.0, 1.0, 1.0), 1.0),        # cubic cells, 45 degrees: (1, 0, 1) at the limit
               ((1.0, 1.0, 1.0), 0.8),        # cubic cells, below 45: only (1, 1, 1)-type climbs
               ((1.0, 1.0, 0.8), 0.8)]        # anisotropic: dz = slope * dx, all 24 climbs kept
_astar_sloped = {c: jax.jit(lambda o, s, g, c=c: grid.astar(o, s, g, spacing=c[0],
                                                             max_slope=c[1]))
                 for c in SLOPE_CASES}


@pytest.mark.parametrize("spacing,max_slope", [
    ((1.0, 1.0, 1.0), 1.0), ((1.0, 1.0, 1.0), 0.8), ((1.0, 1.0, 0.8), 0.8),
    ((2.0, 2.0, 1.6), 0.8), ((1.0, 2.0, 0.5), 0.3), ((1.0, 1.0, 1.0), 5.0)])
def test_move_mask_climbs_at_most_max_slope(spacing, max_slope):
    off, _, _ = grid.moves(3)
    mask = grid.move_mask(3, spacing, max_slope)
    assert mask.shape == (26,) and mask.dtype == bool
    for d, keep in zip(off, mask):
        dz = abs(d[2]) * spacing[2]
        horiz = math.hypot(d[0] * spacing[0], d[1] * spacing[1])
        assert keep == (dz <= max_slope * (1 + 1e-9) * horiz)
        if keep:
            assert dz <= max_slope * horiz * (1 + 1e-9)
    vertical = (off[:, 0] == 0) & (off[:, 1] == 0)
    assert not mask[vertical].any()                     # never a pure vertical move
    assert mask[off[:, 2] == 0].all()                   # every level move is kept
    if spacing[2] <= max_slope * min(spacing[:2]):
        assert int(mask.sum()) == 24                    # all non-vertical moves kept
    assert grid.move_mask(3).all() and grid.move_mask(2).all()


def test_move_mask_at_45_degrees_on_cubic_cells():
    off, _, _ = grid.moves(3)
    mask = grid.move_mask(3, None, 1.0)
    kept = {tuple(d) for d in off[mask]}
    assert (1, 0, 1) in kept and (1, 1, -1) in kept and (0, 0, 1) not in kept
    mask = grid.move_mask(3, None, 0.9)                 # (1, 0, 1) climbs 45 degrees: dropped
    kept = {tuple(d) for d in off[mask]}
    assert (1, 0, 1) not in kept and (1, 1, 1) in kept and len(kept) == 26 - 2 - 8


@pytest.mark.parametrize("case", SLOPE_CASES, ids=["cubic-45", "cubic-38.7", "aniso-38.7"])
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1), density=st.floats(0.0, 0.4))
def test_sloped_search_is_optimal_and_every_segment_within_the_limit(case, seed, density):
    spacing, max_slope = case
    occ, start, goal = random_case(SHAPE3, seed, density)
    res = run(occ, start, goal, fn=_astar_sloped[case])
    cost = sloped_oracle(occ, start, goal, spacing, max_slope)
    assert bool(res.found) == math.isfinite(cost)
    if not math.isfinite(cost):
        assert_not_found(res, start)
        return
    np.testing.assert_allclose(float(res.cost), cost, rtol=1e-5)   # heuristic admissible
    check_sloped_path(occ, start, goal, res, spacing, max_slope)


@pytest.mark.parametrize("case", SLOPE_CASES, ids=["cubic-45", "cubic-38.7", "aniso-38.7"])
def test_required_climb_goes_around_and_a_shaft_is_not_found(case):
    spacing, max_slope = case
    occ = np.zeros(SHAPE3, bool)
    start, goal = [2, 2, 0], [2, 2, 3]                  # straight up: needs horizontal travel
    res = run(occ, start, goal, fn=_astar_sloped[case])
    assert bool(res.found)
    np.testing.assert_allclose(float(res.cost), sloped_oracle(occ, start, goal, *case),
                               rtol=1e-5)
    check_sloped_path(occ, start, goal, res, spacing, max_slope)
    assert float(res.cost) > 3 * spacing[2] * math.sqrt(1 + 1 / max_slope ** 2) - 1e-5
    # unlimited, it climbs the shaft: 3 vertical moves
    np.testing.assert_allclose(float(run(occ, start, goal).cost), 3.0, rtol=1e-6)
    shaft = np.ones(SHAPE3, bool)
    shaft[2, 2, :] = False                              # only a vertical shaft: no way up
    assert_not_found(run(shaft, start, goal, fn=_astar_sloped[case]), start, expanded=1)
    assert bool(run(shaft, start, goal).found)


def test_plain_spacing_is_bit_for_bit_the_default():
    occ, start, goal = random_case(SHAPE2, 7, 0.25)
    plain = run(occ, start, goal)
    ones = run(occ, start, goal, fn=jax.jit(lambda o, s, g: grid.astar(o, s, g,
                                                                        spacing=(1.0, 1.0))))
    for a, b in zip(plain, ones):
        np.testing.assert_array_equal(a, b)


def test_sloped_validation():
    occ3, occ2 = np.zeros(SHAPE3, bool), np.zeros(SHAPE2, bool)
    z3, z2 = jnp.zeros(3, jnp.int32), jnp.zeros(2, jnp.int32)
    with pytest.raises(ValueError, match="3-D"):
        grid.astar(occ2, z2, z2, max_slope=1.0)
    for bad in (0.0, -1.0, math.inf, True, "1"):
        with pytest.raises(ValueError, match="max_slope"):
            grid.astar(occ3, z3, z3, max_slope=bad)
    for bad in ((1.0, 1.0), (1.0, 0.0, 1.0), (1.0, math.nan, 1.0), "x"):
        with pytest.raises(ValueError, match="spacing"):
            grid.astar(occ3, z3, z3, spacing=bad)
