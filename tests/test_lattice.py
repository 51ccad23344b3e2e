"""The best-first lattice search ("astar"): each rule and whole steps against a transcription."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jiwoa
from jiwoa import algorithms
from jiwoa.algorithms import lattice as mod
from tests.reference import functions_np, lattice_np as astar_np

if mod.SPEC.name not in algorithms.names():
    algorithms.register(mod.SPEC)

N, D = 8, 3
LOWER = np.array([-5.0, -1.0, 2.0])
UPPER = np.array([5.0, 3.0, 4.0])

_slots = jax.jit(mod.expansion_slots, static_argnums=1)
_merge = jax.jit(mod.merge_open_list)
_moves = jax.jit(mod.neighbour_moves, static_argnums=3)


def _as_np(open_list):
    return {name: np.asarray(v) for name, v in open_list._asdict().items()}


def _as_open(d):
    return mod.OpenList(**{k: jnp.asarray(v) for k, v in d.items()})


@pytest.mark.parametrize("num_dims", [1, 2, 3, 5])
def test_neighbour_moves_match_transcription_and_cover_every_move(num_dims):
    m = np.arange(2 * num_dims)
    for axis in range(num_dims):
        for sign in (1, -1):
            a, s = _moves(jnp.full(m.shape, axis, jnp.int32), jnp.full(m.shape, sign, jnp.int32),
                          jnp.asarray(m, jnp.int32), num_dims)
            got = list(zip(np.asarray(a).tolist(), np.asarray(s).tolist()))
            want = [astar_np.move(axis, sign, int(i), num_dims) for i in m]
            assert got == want
            # the cycle visits each of the 2D moves once: same move first, the way back last
            assert sorted(got) == sorted((i, g) for i in range(num_dims) for g in (-1, 1))
            assert got[0] == (axis, sign) and got[-1] == (axis, -sign)


@given(seed=st.integers(0, 2**31 - 1))
def test_expansion_slots_match_transcription(seed):
    rng = np.random.default_rng(seed)
    remaining = rng.integers(0, 7, 20) * (rng.uniform(size=20) < 0.6)
    remaining[-1] = 10  # at least the N slots are due
    node, offset, taken = _slots(jnp.asarray(remaining, jnp.int32), N)
    want = astar_np.slots(remaining, N)
    assert list(zip(np.asarray(node).tolist(), np.asarray(offset).tolist())) == want
    np.testing.assert_array_equal(np.asarray(taken),
                                  np.bincount([j for j, _ in want], minlength=remaining.size))


def _random_list(rng, capacity, num_filled):
    f = np.sort(rng.integers(0, 5, capacity).astype(float))
    f[num_filled:] = np.inf  # empty slots
    f[max(num_filled - 2, 0):num_filled] = np.inf  # filled nodes with NaN (+inf) fitness
    return _list_fields(rng, f, np.arange(capacity) < num_filled)


def _list_fields(rng, fitness, filled):
    """An open list's fields around the given fitness and filled flags (random other fields)."""
    capacity = fitness.shape[0]
    return {
        "positions": rng.normal(size=(capacity, D)), "fitness": fitness,
        "axis": rng.integers(0, D, capacity).astype(np.int32),
        "sign": rng.choice([-1, 1], capacity).astype(np.int32),
        "cursor": rng.integers(0, 2 * D, capacity).astype(np.int32),
        "remaining": rng.integers(0, 2 * D + 1, capacity).astype(np.int32),
        "filled": filled,
    }


@given(seed=st.integers(0, 2**31 - 1), num_filled=st.sampled_from([8, 20, 32]))
def test_open_list_update_matches_transcription(seed, num_filled):
    rng = np.random.default_rng(seed)
    old = _random_list(rng, 4 * N, num_filled)
    new = _random_list(rng, N, N)
    new["fitness"] = rng.integers(0, 6, N).astype(float)  # unsorted, with ties against old
    new["fitness"][0] = np.inf
    new["fitness"][1], new["filled"][1] = np.inf, False  # a copy of its parent: empty
    with jax.enable_x64(True):
        got = _as_np(_merge(_as_open(old), _as_open(new)))
    want = astar_np.merge(old, new)
    for name in want:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    # filled nodes first, sorted by fitness
    kept = got["fitness"][got["filled"]]
    assert np.all(kept[1:] >= kept[:-1])
    assert got["filled"].sum() == min(4 * N, num_filled + N - 1)


# The binary-search paths of expansion_slots and merge_open_list against their dense paths:
# identical integers and identical merged lists, on inputs full of ties. Shapes from a small
# fixed set (each compiles once); the last of each crosses the module's threshold, so the
# default path there is the search.

_SLOT_SHAPES = [(8, 32), (16, 64), (30, 120)]  # (slots, C): 256, 1,024, 3,600 entries
_MERGE_SHAPES = [(8, 32), (30, 120), (96, 384)]  # (N, C): C N + N^2 = 320, 4,500, 46,080
# the path forced by the last argument: True dense, False search, None by the size
_slots_path = jax.jit(mod.expansion_slots, static_argnums=(1, 2))
_merge_path = jax.jit(mod.merge_open_list, static_argnums=2)


def test_thresholds_put_the_last_shapes_on_the_search_path():
    assert _SLOT_SHAPES[1][0] * _SLOT_SHAPES[1][1] <= mod._DENSE_SLOTS_MAX_ENTRIES
    assert _SLOT_SHAPES[-1][0] * _SLOT_SHAPES[-1][1] > mod._DENSE_SLOTS_MAX_ENTRIES
    n, c = _MERGE_SHAPES[1]
    assert c * n + n * n <= mod._DENSE_MERGE_MAX_ENTRIES
    n, c = _MERGE_SHAPES[-1]
    assert c * n + n * n > mod._DENSE_MERGE_MAX_ENTRIES


@given(seed=st.integers(0, 2**31 - 1), shape=st.sampled_from(_SLOT_SHAPES),
       density=st.sampled_from([0.05, 0.5, 1.0]))
def test_expansion_slots_search_matches_dense(seed, shape, density):
    num_slots, capacity = shape
    rng = np.random.default_rng(seed)
    # many zeros (closed nodes: equal cumulative ends, ties for the search) and small counts
    remaining = rng.integers(0, 4, capacity) * (rng.uniform(size=capacity) < density)
    remaining[rng.integers(capacity)] += num_slots  # at least the slots are due, anywhere
    remaining = jnp.asarray(remaining, jnp.int32)
    dense = _slots_path(remaining, num_slots, True)
    for path in (False, None):
        got = _slots_path(remaining, num_slots, path)
        for name, a, b in zip(("node", "offset", "taken"), dense, got):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(np.asarray(b), np.asarray(a), err_msg=name)


def _tied_list(rng, capacity, num_filled, num_inf, sort):
    """A list with small integer fitness (ties), -0.0 next to 0.0, filled nodes of fitness
    +inf and empty slots (+inf); sorted by (fitness, empty) when ``sort`` (an old list)."""
    f = rng.integers(-2, 3, capacity).astype(float)
    f = np.where((f == 0) & (rng.uniform(size=capacity) < 0.5), -0.0, f)
    filled = np.ones(capacity, bool)
    if sort:
        f = np.sort(f)
        f[num_filled - num_inf:] = np.inf
        filled[num_filled:] = False
    else:
        f[rng.uniform(size=capacity) < 0.2] = np.inf  # NaN points
        filled = rng.uniform(size=capacity) < 0.8
        f[~filled] = np.inf  # copies of their parents
    return _list_fields(rng, f, filled)


@given(seed=st.integers(0, 2**31 - 1), shape=st.sampled_from(_MERGE_SHAPES),
       fill=st.sampled_from([0.0, 0.3, 1.0]), num_inf=st.sampled_from([0, 1, 3]),
       x64=st.booleans())
def test_merge_search_matches_dense_and_transcription(seed, shape, fill, num_inf, x64):
    count, capacity = shape
    rng = np.random.default_rng(seed)
    num_filled = max(int(fill * capacity), num_inf)
    old = _tied_list(rng, capacity, num_filled, num_inf, sort=True)
    new = _tied_list(rng, count, count, 0, sort=False)
    dtype = np.float64 if x64 else np.float32
    for d in (old, new):
        d["positions"], d["fitness"] = d["positions"].astype(dtype), d["fitness"].astype(dtype)
    with jax.enable_x64(x64):
        dense = _as_np(_merge_path(_as_open(old), _as_open(new), True))
        for path in (False, None):
            got = _as_np(_merge_path(_as_open(old), _as_open(new), path))
            for name in dense:
                assert got[name].dtype == dense[name].dtype
                # bit for bit: -0.0 and 0.0 told apart
                np.testing.assert_array_equal(got[name].view(np.uint8),
                                              dense[name].view(np.uint8), err_msg=name)
    want = astar_np.merge(old, new)
    for name in want:
        np.testing.assert_array_equal(dense[name], want[name], err_msg=name)


def test_whole_run_search_path_matches_dense_path(monkeypatch):
    """A run with N = 128 (the search paths) against the same run forced through the dense
    paths, every leaf of the final state and of the stacked infos, on an integer-valued
    function (ties everywhere) whose lattice also clips onto the box's faces."""
    n, dims, steps = 128, 4, 40
    assert n * 4 * n > mod._DENSE_SLOTS_MAX_ENTRIES and 5 * n * n > mod._DENSE_MERGE_MAX_ENTRIES
    problem = jiwoa.Problem(lambda x: jnp.sum(jnp.floor(jnp.abs(x))), np.full(dims, -5.0),
                            np.full(dims, 5.0), "floor-4d").with_dtype("float32")
    opt = mod.make(n, steps)
    params = mod.SPEC.params(lattice_fraction=0.3)
    problem, params = jiwoa.core.prepare(opt, problem, params, "float32")

    def run(searches):  # a fresh function each time: traced under the thresholds of the moment
        def go(key):
            state = opt.init(key, problem, params)
            return jax.lax.scan(lambda s, k: opt.step(k, s, problem, params), state,
                                jax.random.split(key, steps))
        key = jax.random.key(5)
        # the path really taken: only the merge's search sorts, only the slots' search has
        # no [N, C] comparison
        jaxpr = str(jax.make_jaxpr(go)(key))
        assert (" sort[" in jaxpr) == searches
        assert (f"bool[{n},{4 * n}]" in jaxpr) != searches
        return jax.jit(go)(key)

    searched = run(True)
    monkeypatch.setattr(mod, "_DENSE_SLOTS_MAX_ENTRIES", 1 << 62)
    monkeypatch.setattr(mod, "_DENSE_MERGE_MAX_ENTRIES", 1 << 62)
    dense = run(False)
    leaves_s, tree_s = jax.tree_util.tree_flatten(searched)
    leaves_d, tree_d = jax.tree_util.tree_flatten(dense)
    assert tree_s == tree_d
    for a, b in zip(leaves_s, leaves_d):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the run had ties to resolve and refined its lattice
    final = np.asarray(searched[0].open.fitness)
    assert len(np.unique(final[np.isfinite(final)])) < np.isfinite(final).sum()
    assert int(searched[0].level) > 0


def _sphere_problem(dtype="float64"):
    return jiwoa.Problem(lambda x: jnp.sum(x * x), LOWER, UPPER, "sphere-3d").with_dtype(dtype)


def _state_with(problem, params, open_np, level=0):
    """A state whose open list is ``open_np`` (its best node taken as the best-so-far)."""
    opt = mod.make(N, 10)
    state = opt.init(jax.random.key(0), problem, params)
    ol = _as_open(open_np)
    return opt, state._replace(open=ol, level=jnp.asarray(level, jnp.int32),
                               best_position=ol.positions[0], best_fitness=ol.fitness[0])


def _list_from(points, fitness_fn, capacity):
    k = len(points)
    f = np.array([fitness_fn(x) for x in points])
    order = np.argsort(f, kind="stable")
    pad = capacity - k
    return {
        "positions": np.concatenate([points[order], np.tile(LOWER, (pad, 1))]),
        "fitness": np.concatenate([f[order], np.full(pad, np.inf)]),
        "axis": np.zeros(capacity, np.int32), "sign": np.ones(capacity, np.int32),
        "cursor": np.zeros(capacity, np.int32),
        "remaining": np.where(np.arange(capacity) < k, 2 * D, 0).astype(np.int32),
        "filled": np.arange(capacity) < k,
    }


def test_h_halves_when_no_neighbour_improves():
    with jax.enable_x64(True):
        problem = _sphere_problem()
        params = mod.SPEC.params(lattice_fraction=0.1)
        # the best node sits on the sphere's minimum: each of its neighbours is worse
        points = np.array([[0.0, 0.0, 2.0], [1.0, 1.0, 3.0], [2.0, -1.0, 3.5]])
        opt, state = _state_with(problem, params, _list_from(points, functions_np.sphere, 4 * N))
        new, info = jax.jit(opt.step)(jax.random.key(0), state, problem, params)
    assert int(new.level) == 1
    np.testing.assert_allclose(float(info.lattice_step), 0.05)
    # every filled node re-opened on the finer lattice
    filled = np.asarray(new.open.filled)
    np.testing.assert_array_equal(np.asarray(new.open.remaining), np.where(filled, 2 * D, 0))
    # the 6 moves of the best node, then 2 of the next one, at the old h; the best node is on
    # the face z = 2, so its move -z is clipped back onto it: evaluated, but not inserted
    h = 0.1 * (UPPER - LOWER)
    offsets = np.abs(np.asarray(new.positions)[:2 * D] - points[0]).max(axis=1)
    np.testing.assert_allclose(np.sort(offsets), [0.0, h[2], h[1], h[1], h[0], h[0]])
    assert filled.sum() == 3 + N - 1
    assert not np.any(np.all(np.asarray(new.open.positions)[filled][1:] == points[0], axis=1))


def test_h_kept_when_a_neighbour_improves_and_refined_when_the_list_runs_dry():
    with jax.enable_x64(True):
        problem = _sphere_problem()
        params = mod.SPEC.params()
        points = np.array([[3.0, 2.0, 3.0], [4.0, 2.5, 3.5]])
        ol = _list_from(points, functions_np.sphere, 4 * N)
        opt, state = _state_with(problem, params, ol, level=2)
        new, _ = jax.jit(opt.step)(jax.random.key(0), state, problem, params)
        assert int(new.level) == 2  # (3 - h, 2, 3) improves the best
        ol["remaining"][:] = 0
        ol["remaining"][0] = N - 1  # fewer than N due: refine first
        _, dry = _state_with(problem, params, ol, level=2)
        after, _ = jax.jit(opt.step)(jax.random.key(0), dry, problem, params)
    assert int(after.level) >= 3
    step = np.abs(np.asarray(after.positions) - points[0]).max(axis=1)
    np.testing.assert_allclose(step[:2 * D].max(), 0.1 * 10.0 * 2.0**-3)  # axis 0: width 10


@pytest.mark.parametrize("name,t", [("F4", 0), ("F4", 3), ("F4", 40), ("F7", 25)])
def test_step_matches_numpy_transcription(name, t):
    """Whole steps from states after t steps: slots, neighbours, clipping, merge, h halving."""
    with jax.enable_x64(True):
        base = jiwoa.problems.get(name).with_dtype("float64")
        dims = min(D, base.num_dims)
        problem = jiwoa.Problem(base.fitness, base.lower[:dims], base.upper[:dims], name)
        opt = mod.make(N, 60, capacity_factor=2)
        params = mod.SPEC.params(lattice_fraction=0.3)
        params = params._replace(lattice_fraction=jnp.asarray(0.3, jnp.float64))
        step = jax.jit(opt.step)
        state = opt.init(jax.random.key(7), problem, params)
        for i in range(t):
            state, _ = step(jax.random.key(i), state, problem, params)
        # the oracle evaluates with the library's fitness (functions are tested against the
        # NumPy oracle elsewhere): F7's plateau holds near-ties that a last-bit difference
        # between two implementations would reorder
        fitness_fn = jax.jit(problem.fitness)
        for _ in range(5):  # five consecutive steps, each from the library's state
            new, info = step(jax.random.key(99), state, problem, params)
            want = astar_np.step(_as_np(state.open), int(state.level),
                                 np.asarray(state.best_position), float(state.best_fitness), N,
                                 0.3, np.asarray(problem.lower), np.asarray(problem.upper),
                                 fitness_fn)
            ol, level, points, best_pos, best_f = want
            np.testing.assert_allclose(np.asarray(new.positions), points, rtol=0, atol=0)
            got = _as_np(new.open)
            for field in ("axis", "sign", "cursor", "remaining", "filled"):
                np.testing.assert_array_equal(got[field], ol[field], err_msg=field)
            np.testing.assert_array_equal(got["positions"], ol["positions"])
            np.testing.assert_array_equal(got["fitness"], ol["fitness"])
            assert int(new.level) == level
            assert float(new.best_fitness) == float(best_f)
            np.testing.assert_array_equal(np.asarray(new.best_position), best_pos)
            assert int(new.num_evals) == int(state.num_evals) + N
            state = new


def test_search_is_deterministic_given_the_initial_points():
    problem = jiwoa.problems.get("F8")
    opt = mod.make(N, 15)
    params = mod.SPEC.params()
    problem32, params32 = jiwoa.core.prepare(opt, problem, params)
    state = opt.init(jax.random.key(3), problem32, params32)
    a, _ = opt.step(jax.random.key(1), state, problem32, params32)
    b, _ = opt.step(jax.random.key(2), state, problem32, params32)
    np.testing.assert_array_equal(np.asarray(a.positions), np.asarray(b.positions))


def test_check_params_and_config():
    for bad in (0.0, -0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="lattice_fraction"):
            mod.SPEC.params(lattice_fraction=bad)
    with pytest.raises(ValueError, match="capacity_factor"):
        jiwoa.run_trials(mod.make(N, 5, capacity_factor=0), 0, _sphere_problem("float32"),
                         num_trials=1)




@pytest.mark.parametrize("name", [
    "F1", "F4",
    # Greedy best-first search descends into the foxhole nearest to its best initial point and
    # cannot leave it: median 2.49 against random search's 1.03 (10 seeds, 200 steps). Reported,
    # not tuned away. Strict: the seeds are fixed, so the result is deterministic, and an
    # improvement shows as XPASS, a failure that asks for this marker to be removed.
    pytest.param("F7", marks=pytest.mark.xfail(
        reason="best-first lattice search gets stuck in a local foxhole on F7", strict=True)),
])
def test_beats_uniform_random_search(name):
    N_, T = 30, 200
    problem = jiwoa.problems.get(name)
    state, _ = jiwoa.run_trials(mod.make(N_, T), 0, problem, num_trials=10)
    ours = float(np.median(np.asarray(state.best_fitness)))
    assert ours < functions_np.random_search_median(name, N_ * (T + 1), 10)
