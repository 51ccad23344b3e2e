"""ABC and IABC (jiwoa.ops.bees) against a NumPy transcription, plus search-quality checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jiwoa
from jiwoa import algorithms
from jiwoa.algorithms import abc as abc_mod
from jiwoa.algorithms import iabc as iabc_mod
from jiwoa.ops import bees
from tests.helpers import assert_pinned_run
from tests.reference import abc_np
from tests.reference import genetic_bees_before as before
from tests.reference.functions_np import random_search_median

for _mod in (abc_mod, iabc_mod):
    if _mod.SPEC.name not in algorithms.names():
        algorithms.register(_mod.SPEC)

N, D = 8, 5
SN = N // 2
LOWER = np.array([-5.0, -1.0, 0.0, 2.0, -3.0])
UPPER = np.array([5.0, 3.0, 1.0, 4.0, 3.0])

_move_jit = jax.jit(bees.neighbour_move)
_weights_jit = jax.jit(bees.onlooker_weights)
_roulette_jit = jax.jit(bees.roulette)
_greedy_jit = jax.jit(bees.greedy_select)
_best_jit = jax.jit(bees.best_per_source, static_argnums=(2, 3))
_scout_jit = jax.jit(bees.scout_index)


def _points(rng, rows):
    return rng.uniform(LOWER, UPPER, (rows, D))


@pytest.mark.parametrize("guided", [False, True])
@given(seed=st.integers(0, 2**31 - 1))
def test_neighbour_move_matches_numpy(guided, seed):
    rng = np.random.default_rng(seed)
    x, partner = _points(rng, N), _points(rng, N)
    gbest = _points(rng, 1)[0]
    dim = rng.integers(0, D, N)
    phi = rng.uniform(-1, 1, N)
    psi = rng.uniform(0, 1.5, N) * 3.0 if guided else None  # large psi: some moves hit the box
    with jax.enable_x64(True):
        got = _move_jit(*map(jnp.asarray, (x, partner, gbest)), jnp.asarray(dim, jnp.int32),
                        jnp.asarray(phi), None if psi is None else jnp.asarray(psi),
                        jnp.asarray(LOWER), jnp.asarray(UPPER))
        assert got.dtype == np.float64
    want = abc_np.neighbour_move(x, partner, gbest, dim, phi, psi, LOWER, UPPER)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-13, atol=1e-13)
    changed = np.asarray(got) != x
    assert np.all(changed.sum(axis=1) <= 1)  # one coordinate per bee
    assert np.all(want >= LOWER) and np.all(want <= UPPER)


@given(seed=st.integers(0, 2**31 - 1))
def test_onlooker_probabilities_and_roulette_match_numpy(seed):
    rng = np.random.default_rng(seed)
    f = rng.uniform(-3, 30, SN) * rng.choice([1e-3, 1.0, 1e3], SN)
    f[rng.integers(0, SN)] = np.inf if seed % 3 == 0 else f[0]  # a NaN/inf source now and then
    u = rng.uniform(0, 1, 64)
    with jax.enable_x64(True):
        w = _weights_jit(jnp.asarray(f))
        got = _roulette_jit(w, jnp.asarray(u))
    w = np.asarray(w)
    np.testing.assert_allclose(w / w.sum(), abc_np.onlooker_probabilities(f), rtol=1e-13)
    want = abc_np.roulette(abc_np.onlooker_probabilities(f), u)
    np.testing.assert_array_equal(np.asarray(got), want)
    assert not np.any(np.isinf(f[np.asarray(got)]))  # quality 0 is never chosen


def test_roulette_edge_cases():
    with jax.enable_x64(True):
        # every source +inf: uniform choice
        w = np.asarray(_weights_jit(jnp.full(4, jnp.inf)))
        np.testing.assert_array_equal(w, np.ones(4))
        # -inf and huge negative objective values keep the weights finite
        w = np.asarray(_weights_jit(jnp.array([-jnp.inf, -1e308, 0.0, 1.0])))
        assert np.all(np.isfinite(w)) and np.isfinite(w.sum())
        got = np.asarray(_roulette_jit(jnp.array([0.0, 1.0, 0.0, 3.0]),
                                       jnp.array([0.0, 0.2499, 0.25, 0.9999])))
    np.testing.assert_array_equal(got, [1, 1, 3, 3])
    np.testing.assert_allclose(abc_np.fitness_quality(np.array([3.0, 0.0, -2.0])), [0.25, 1, 3])


def test_roulette_large_colony_uses_the_same_rule():
    rng = np.random.default_rng(5)
    w, u = rng.uniform(0, 1, 400), rng.uniform(0, 1, 400)  # 160,000 > dense threshold
    with jax.enable_x64(True):
        got = np.asarray(_roulette_jit(jnp.asarray(w), jnp.asarray(u)))
    np.testing.assert_array_equal(got, abc_np.roulette(w / w.sum(), u))


@given(seed=st.integers(0, 2**31 - 1))
def test_greedy_selection_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    x, cand = _points(rng, SN), _points(rng, SN)
    f, cf = rng.uniform(0, 1, SN), rng.uniform(0, 1, SN)
    cf[0] = f[0]  # a tie is not an improvement
    f[1] = np.inf
    trials = rng.integers(0, 20, SN)
    forced = rng.uniform(size=SN) < 0.3
    with jax.enable_x64(True):
        got = _greedy_jit(*map(jnp.asarray, (x, f, cand, cf)), jnp.asarray(trials, jnp.int32),
                          jnp.asarray(forced))
    want = abc_np.greedy(x, f, cand, cf, trials, forced)
    for g, w in zip(got, want):
        np.testing.assert_array_equal(np.asarray(g), w)


@pytest.mark.parametrize("dense", [True, False])
@given(seed=st.integers(0, 2**31 - 1))
def test_onlooker_conflicts_match_numpy(dense, seed):
    rng = np.random.default_rng(seed)
    m = 6
    x = _points(rng, SN)
    f = rng.uniform(0, 1, SN)
    trials = rng.integers(0, 20, SN)
    choice = rng.integers(0, SN, m)  # with replacement: shared and unvisited sources
    cand = _points(rng, m)
    cf = rng.choice([0.1, 0.5, 0.9, np.inf], m)  # ties between onlookers
    with jax.enable_x64(True):
        best, winner, count = _best_jit(jnp.asarray(choice, jnp.int32), jnp.asarray(cf), SN, dense)
    best, winner, count = map(np.asarray, (best, winner, count))
    improved = (count > 0) & (best < f)
    got_x = np.where(improved[:, None], cand[winner], x)
    got_t = np.where(improved, 0, trials + count)
    want_x, want_f, want_t, want_i = abc_np.onlooker_update(x, f, trials, choice, cand, cf)
    np.testing.assert_array_equal(improved, want_i)
    np.testing.assert_array_equal(got_x, want_x)
    np.testing.assert_array_equal(np.where(improved, best, f), want_f)
    np.testing.assert_array_equal(got_t, want_t)
    np.testing.assert_array_equal(count, np.bincount(choice, minlength=SN))
    visited = count > 0  # each winner is one of the onlookers that chose its source
    assert np.all(winner[visited] < m)
    np.testing.assert_array_equal(choice[winner[visited]], np.flatnonzero(visited))


@given(seed=st.integers(0, 2**31 - 1))
def test_scout_rule_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    trials = rng.integers(0, 12, SN)
    limit = float(rng.integers(0, 14))
    with jax.enable_x64(True):
        index, fire = _scout_jit(jnp.asarray(trials, jnp.int32), jnp.asarray(limit))
    want = abc_np.scout(trials, limit)
    assert bool(fire) == (want is not None)
    if want is not None:
        assert int(index) == want


def test_draws_are_in_range_and_partners_differ():
    with jax.enable_x64(True):
        draw = jax.jit(jax.vmap(lambda k: bees.draw_bees(k, 30, 7, jnp.float64)))
        d = draw(jax.random.split(jax.random.key(0), 400))
    sn = 15
    phi, psi, u = (np.asarray(a).ravel() for a in (d.phi, d.psi_unit, d.choice_unit))
    assert phi.min() >= -1 and phi.max() < 1 and abs(phi.mean()) < 0.02
    for a in (psi, u, np.asarray(d.scout_unit).ravel()):
        assert a.min() >= 0 and a.max() < 1 and abs(a.mean() - 0.5) < 0.02
    counts = np.bincount(np.asarray(d.dim).ravel(), minlength=7)
    assert counts.size == 7 and np.all(np.abs(counts / counts.sum() - 1 / 7) < 0.01)
    offset = np.asarray(d.partner_offset)
    assert offset.min() == 0 and offset.max() == sn - 2
    own = np.concatenate([np.arange(sn), np.arange(15)])  # any source index
    partner = np.asarray(bees.partner_index(jnp.asarray(own)[None, :], d.partner_offset, sn))
    assert np.all(partner != own[None, :]) and partner.min() == 0 and partner.max() == sn - 1
    assert abs(np.corrcoef(phi, psi)[0, 1]) < 0.03 and abs(np.corrcoef(phi, u)[0, 1]) < 0.03


def _sphere_problem():
    centre = np.array([1.0, -0.5, 0.5, 3.0, 0.0])
    return jiwoa.Problem(lambda x: jnp.sum((x - jnp.asarray(centre, x.dtype)) ** 2), LOWER, UPPER,
                         "sphere-5d"), centre


CASES = {
    "abc": dict(limit_factor=1.0),
    "iabc": dict(limit_factor=1.0, c=1.5),
    "abc-scout": dict(limit_factor=0.2),  # limit 4: a scout fires from the trial counters below
    "iabc-scout": dict(limit_factor=0.2, c=1.5),
}


@pytest.mark.parametrize("population_size", [N, 7])
@pytest.mark.parametrize("case", sorted(CASES))
def test_step_matches_numpy(case, population_size):
    """Whole steps (scout, employed, onlookers, best) with the step's own draws."""
    name = case.split("-")[0]
    spec = algorithms.get(name)
    sn = (population_size + 1) // 2
    problem, centre = _sphere_problem()
    with jax.enable_x64(True):
        opt = spec.make(population_size, 20)
        problem = problem.with_dtype("float64")
        params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64),
                                        spec.params(**CASES[case]))
        state = opt.init(jax.random.key(1), problem, params)
        step = jax.jit(opt.step)
        trials = np.array([0, 5, 3, 5, 1][:sn]) if "scout" in case else np.zeros(sn, np.int64)
        state = state._replace(trials=jnp.asarray(trials, jnp.int32))
        for t in range(3):
            key = jax.random.key(100 + t)
            new_state, info = step(key, state, problem, params)
            d = bees.draw_bees(key, population_size, D, jnp.float64)
            draws = {k: np.asarray(v) for k, v in d._asdict().items()}
            limit = CASES[case]["limit_factor"] * sn * D
            want = abc_np.step(np.asarray(state.positions), np.asarray(state.fitness),
                               np.asarray(state.trials), np.asarray(state.best_position),
                               float(state.best_fitness), draws,
                               lambda x: float(np.sum((x - centre) ** 2)), LOWER, UPPER, limit,
                               CASES[case].get("c"))
            for got, w in zip((new_state.positions, new_state.fitness, new_state.trials,
                               new_state.best_position, new_state.best_fitness), want):
                np.testing.assert_allclose(np.asarray(got), w, rtol=1e-12, atol=1e-12)
            fired = abc_np.scout(np.asarray(state.trials), limit) is not None
            assert int(info.scouted) == int(fired)
            assert int(new_state.num_evals) == int(state.num_evals) + population_size
            assert int(new_state.iteration) == t + 1
            state = new_state
    if "scout" in case:
        assert trials.max() > limit  # the first step did re-seed a source


def test_iabc_with_c_zero_is_abc():
    problem = jiwoa.problems.get("F4")
    a, ta = jiwoa.run_trials(abc_mod.make(10, 30), 3, problem, num_trials=2)
    b, tb = jiwoa.run_trials(iabc_mod.make(10, 30), 3, problem, iabc_mod.Params(c=0.0),
                             num_trials=2)
    # the same moves, bit for bit; the fitness of the same points is evaluated inside two
    # different programs, whose XLA code may round differently in the last bit (seen at the
    # fast level, jiwoa.compilation): the curves agree to float32 rounding
    np.testing.assert_array_equal(np.asarray(a.positions), np.asarray(b.positions))
    np.testing.assert_allclose(np.asarray(ta.curve), np.asarray(tb.curve), rtol=1e-6)


def test_scouts_fire_and_budget_is_exact():
    problem = jiwoa.problems.get("F8")
    state, trace = jiwoa.run_trials(abc_mod.make(9, 60), 0, problem,
                                    abc_mod.Params(limit_factor=0.5), num_trials=3)
    assert np.all(np.asarray(state.num_evals) == 9 * 61)
    scouted, max_trials = np.asarray(trace.info.scouted), np.asarray(trace.info.max_trials)
    limit = 0.5 * 5 * problem.num_dims  # SN = 5 sources for 9 bees
    assert scouted.sum() > 0
    # a scout fires in step t exactly when the largest counter after step t-1 exceeds limit
    np.testing.assert_array_equal(scouted[:, 1:], (max_trials[:, :-1] > limit).astype(np.int32))
    assert np.all(scouted[:, 0] == 0)
    assert state.positions.shape == (3, 9, problem.num_dims)


def test_invalid_settings_raise():
    with pytest.raises(ValueError, match="population_size"):
        jiwoa.run_trials(abc_mod.make(2, 5), 0, jiwoa.problems.get("F1"), num_trials=1)
    with pytest.raises(ValueError, match="limit_factor"):
        abc_mod.SPEC.params(limit_factor=-1.0)
    with pytest.raises(ValueError, match="c must"):
        iabc_mod.SPEC.params(c=float("nan"))
    res = jiwoa.minimize(lambda x: jnp.sum(x**2), [(-3.0, 3.0)] * 2, algorithm="iabc",
                         population_size=10, num_steps=50, c=1.0)
    assert float(res.best_fitness) < 1e-2 and int(res.num_evals) == 10 * 51




@pytest.mark.parametrize("name", ["abc", "iabc"])
@pytest.mark.parametrize("function", ["F1", "F4", "F7"])
def test_beats_random_search(name, function):
    problem = jiwoa.problems.get(function)
    pop, steps = 30, 200
    state, _ = jiwoa.run_trials(algorithms.get(name).make(pop, steps), 2024, problem, num_trials=10)
    ours = float(np.median(np.asarray(state.best_fitness)))
    assert ours < random_search_median(function, pop * (steps + 1), 10)


# Whole seeded runs against the code before the GA / bee-colony speed work (tests/reference/
# genetic_bees_before.py): limit_factor 0.004 (limit 1.8) makes scouts fire. 30-D F4 (F1 was
# checked too when they were pinned, and left out to keep the suite short). The bee colony's
# code is unchanged since, so the pins guard against a change of what it computes. They were
# sha256 digests of the runs, taken on one machine; XLA's CPU code follows the host's
# instruction set (a digest fails on a CPU without FMA), so the same runs are pinned by their
# sums (taken where the digests held) to rounding: tests/helpers.py, PINNED_RTOL. ABC with
# scouts in float32 is not pinned: on SSE4.2 (XLA_FLAGS=--xla_cpu_max_isa=SSE4_2) an onlooker's
# choice at step 9, between values within float32 rounding of each other, goes the other way
# and the run follows another path, so no value of it holds across machines (the float64 run,
# and IABC's float32 one, are pinned).
_SCOUT = {"limit_factor": 0.004}
_PINNED = {
    ("abc", "F4", "float32", ""): [1090.7230224609375, 15840.10498046875, 41244.9450378418,
                                   20277.191449807386],
    ("abc", "F4", "float64", ""): [1126.9792102544432, 15799.255496530403, 41555.73790884955,
                                   20665.397169231142],
    ("iabc", "F4", "float32", ""): [1051.531005859375, 15647.622192382812, 39385.581298828125,
                                    17806.594546031538],
    ("iabc", "F4", "float64", ""): [1095.4998688252451, 15689.326523259275, 40010.92537912834,
                                    18572.181972586695],
    ("abc", "F4", "float64", "scout"): [1129.170588315479, 15977.64386468093, 45459.878487014576,
                                        22132.588789268182],
    ("iabc", "F4", "float32", "scout"): [1138.1095581054688, 15923.21728515625, 42928.08889770508,
                                         20278.21687527373],
    ("iabc", "F4", "float64", "scout"): [1083.3114810820466, 15652.191784481789, 42305.91011285825,
                                         19747.5413684958],
}


@pytest.mark.parametrize("name,fn,dtype,variant", sorted(_PINNED))
def test_pinned_runs_equal_the_code_before_to_rounding(name, fn, dtype, variant):
    params = _SCOUT if variant == "scout" else None
    assert_pinned_run(*before.seeded_run(name, fn, dtype, params),
                      _PINNED[name, fn, dtype, variant], dtype)
