"""DE (DE/rand/1/bin) and SHADE: steps against NumPy oracles given the same random draws,
properties over a fixed set of shapes, convergence on the 10-D sphere, parameter checks."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

import jiwoa
from jiwoa import compilation, core
from jiwoa.algorithms import de, shade
from tests.reference import de_np, functions_np, shade_np

N, D = 6, 4
# a small, lopsided box: mutants leave it often, so the midpoint repair is exercised
LOWER = np.array([-1.0, -2.0, 0.0, 0.5])
UPPER = np.array([2.0, 1.0, 1.0, 3.0])
RASTRIGIN = jiwoa.Problem(jiwoa.problems.get("F4").fitness, LOWER, UPPER, "F4-box-4d")

_step = jax.jit(
    lambda opt, key, state, problem, params: opt.step(key, state, problem, params),
    static_argnums=0)  # one compiled step per (optimizer, dtype)


def _np(tree) -> dict:
    return {k: np.asarray(v) for k, v in tree._asdict().items()}


# ----------------------------------------------------------------------------------------------
# DE against its oracle


@pytest.mark.parametrize("F,CR", [(0.5, 0.9), (1.9, 0.25)])
def test_de_steps_match_oracle(F, CR):
    """Five chained generations, in float64: the oracle runs on its own state, fed the JAX
    module's draws (``de.draw`` with the step's key)."""
    repaired = 0
    with jax.enable_x64(True):
        opt = de.make(N, 10)
        problem, params = core.prepare(opt, RASTRIGIN, de.Params(F=F, CR=CR), "float64")
        state = opt.init(jax.random.key(1), problem, params)
        want = _np(state)
        for t in range(5):
            key = jax.random.key(100 + t)
            state, info = _step(opt, key, state, problem, params)
            dr = _np(de.draw(key, N, D, jnp.float64))
            before = want
            want = de_np.step(before["positions"], before["fitness"], before["best_position"],
                              before["best_fitness"], dr["donor_words"], dr["j_rand_words"],
                              dr["crossover"], F, CR, LOWER, UPPER, functions_np.rastrigin)
            repaired += want["repaired"]
            for name in ("positions", "fitness", "best_position", "best_fitness"):
                np.testing.assert_allclose(np.asarray(getattr(state, name)), want[name],
                                           rtol=1e-12, atol=1e-12, err_msg=f"{name}, step {t}")
            successes = np.mean(want["trial_fitness"] < before["fitness"])
            np.testing.assert_allclose(float(info.success_rate), successes)
            assert int(state.num_evals) == N * (t + 2) and int(state.iteration) == t + 1
    if F > 1:
        assert repaired > 0  # the box rule was exercised


def test_de_donors_distinct_and_uniform():
    """r1, r2, r3 distinct and != i; for N = 5 each of the 4 * 3 * 2 ordered triples of a target
    is equally likely (chi-square over 24,000 draws)."""
    n, draws = 5, 24_000
    words = np.random.default_rng(0).integers(0, 2**32, (draws, n, 3), dtype=np.uint32)
    r = jax.jit(jax.vmap(lambda w: jnp.stack(de.donor_indices(w, n), axis=-1)))(words)
    r = np.asarray(r)  # [draws, n, 3]
    i = np.arange(n)[None, :, None]
    assert np.all(r != i)
    assert np.all((r[..., 0] != r[..., 1]) & (r[..., 0] != r[..., 2]) & (r[..., 1] != r[..., 2]))
    codes = r[:, 0, 0] * 25 + r[:, 0, 1] * 5 + r[:, 0, 2]
    counts = np.unique(codes, return_counts=True)[1]
    assert counts.size == 24
    assert stats.chisquare(counts).pvalue > 1e-3
    # the mapping is the oracle's: the k-th remaining member
    for target in range(n):
        for row in range(5):
            w = words[row, target]
            assert tuple(r[row, target]) == de_np.donors(target, w, n)


# ----------------------------------------------------------------------------------------------
# SHADE against its oracle


def _shade_state_np(state) -> dict:
    s = _np(state)
    return dict(positions=s["positions"], fitness=s["fitness"],
                archive=list(s["archive"][:int(s["archive_size"])]),
                memory_f=list(s["memory_f"]), memory_cr=list(s["memory_cr"]),
                memory_index=int(s["memory_index"]), best_position=s["best_position"],
                best_fitness=float(s["best_fitness"]))


@pytest.mark.parametrize("memory_f_init,p_max", [(0.5, 0.2), (0.03, 0.9)])
def test_shade_steps_match_oracle(memory_f_init, p_max):
    """Eight chained generations in float64 with N = 6 and H = 3: the archive fills and
    overflows, the memory slot cycles; M_F starting at 0.03 makes F <= 0 draws common (the
    redraws and, now and then, the conditional fallback); p_max = 0.9 varies the number of
    pbest candidates (with N = 6 and p_max = 0.2, p_i = p_min = 1/3: always the best 2)."""
    params_np = dict(p_max=p_max, scale_f=0.1, scale_cr=0.1)
    overflowed = False
    with jax.enable_x64(True):
        opt = shade.make(N, 10, memory_size=3)
        problem, params = core.prepare(opt, RASTRIGIN,
                                       shade.Params(memory_f_init=memory_f_init, p_max=p_max),
                                       "float64")
        state = opt.init(jax.random.key(2), problem, params)
        want = _shade_state_np(state)
        for t in range(8):
            key = jax.random.key(200 + t)
            state, info = _step(opt, key, state, problem, params)
            dr = _np(shade.draw(key, N, D, jnp.float64))
            before = want
            out = shade_np.step(before, dr, params_np, LOWER, UPPER, functions_np.rastrigin)
            got = _shade_state_np(state)
            for name in ("positions", "fitness", "best_position", "best_fitness", "memory_f",
                         "memory_cr"):
                np.testing.assert_allclose(np.asarray(got[name]), np.asarray(out[name]),
                                           rtol=1e-12, atol=1e-12, err_msg=f"{name}, step {t}")
            assert got["memory_index"] == out["memory_index"]
            assert len(got["archive"]) == len(out["archive"])
            np.testing.assert_allclose(np.asarray(got["archive"]).reshape(-1, D),
                                       np.asarray(out["archive"]).reshape(-1, D),
                                       rtol=1e-12, atol=1e-12, err_msg=f"archive, step {t}")
            np.testing.assert_allclose(float(info.mean_f), np.mean(out["f"]), rtol=1e-12)
            np.testing.assert_allclose(float(info.mean_cr), np.mean(out["cr"]), rtol=1e-12)
            successes = int(np.sum(out["trial_fitness"] < before["fitness"]))
            overflowed |= len(before["archive"]) + successes > N
            want = {k: out[k] for k in before}
            assert int(state.num_evals) == N * (t + 2)
    assert overflowed  # random deletion from a full archive was exercised


def test_shade_population_reduction_matches_oracle():
    """L-SHADE's linear reduction under the mask: N = 8 shrinks to 4 over T = 6 steps; the
    first ``active_size`` rows are the oracle's population, the archive follows its capacity."""
    n, steps = 8, 6
    params_np = dict(p_max=0.2, scale_f=0.1, scale_cr=0.1)
    sizes = []
    with jax.enable_x64(True):
        opt = shade.make(n, steps, population_reduction=True)
        problem, params = core.prepare(opt, RASTRIGIN, None, "float64")
        state = opt.init(jax.random.key(3), problem, params)
        want = _shade_state_np(state)
        for t in range(steps):
            key = jax.random.key(300 + t)
            state, info = _step(opt, key, state, problem, params)
            dr = _np(shade.draw(key, n, D, jnp.float64))
            expected = math.floor(n + (4 - n) * (t + 2) / (steps + 1) + 0.5)
            out = shade_np.step(want, dr, params_np, LOWER, UPPER, functions_np.rastrigin,
                                next_size=expected)
            m = int(state.active_size)
            sizes.append(m)
            assert m == expected == len(out["positions"]) == int(info.active_size)
            got = _shade_state_np(state)
            for name in ("positions", "fitness"):
                np.testing.assert_allclose(got[name][:m], out[name], rtol=1e-12, atol=1e-12,
                                           err_msg=f"{name}, step {t}")
            for name in ("best_position", "best_fitness", "memory_f", "memory_cr"):
                np.testing.assert_allclose(np.asarray(got[name]), np.asarray(out[name]),
                                           rtol=1e-12, atol=1e-12, err_msg=f"{name}, step {t}")
            assert len(got["archive"]) == len(out["archive"]) <= m
            np.testing.assert_allclose(np.asarray(got["archive"]).reshape(-1, D),
                                       np.asarray(out["archive"]).reshape(-1, D),
                                       rtol=1e-12, atol=1e-12, err_msg=f"archive, step {t}")
            want = {k: out[k] for k in want}
            want["archive"] = list(want["archive"])
    assert sizes == [7, 6, 6, 5, 5, 4]
    assert int(state.num_evals) == n * (steps + 1)  # masked rows are evaluated all the same


@given(m=st.floats(0.01, 1.0), units=st.lists(st.floats(0.0, 1.0 - 2**-23), min_size=4,
                                               max_size=4),
       fallback=st.floats(0.0, 0.999), negative=st.booleans())
def test_cauchy_f_matches_oracle(m, units, fallback, negative):
    """First positive attempt, else the conditional fallback; ``negative`` forces every
    attempt below 0 (u near 0), so the fallback is compared too."""
    if negative:
        units = [u * 1e-3 for u in units]
    with jax.enable_x64(True):
        got = float(_cauchy(jnp.asarray([m]), 0.1, jnp.asarray([units]), jnp.asarray([fallback]))
                    [0])
    want = shade_np.cauchy_f(m, 0.1, units, fallback)
    assert 0 < got <= 1
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


_cauchy = jax.jit(shade.cauchy_f)


def test_cauchy_f_has_the_law_of_the_unbounded_redraw_loop():
    """Four attempts plus the conditional fallback against NumPy's unbounded 'redraw while <= 0'
    loop, two-sample Kolmogorov-Smirnov, at M_F = 0.02 (44% of the Cauchy draws are <= 0, so
    3.6% of the members take the fallback)."""
    n, m, s = 40_000, 0.02, 0.1
    rng = np.random.default_rng(3)
    with jax.enable_x64(True):
        got = np.asarray(_cauchy(jnp.full(n, m), s, jnp.asarray(rng.uniform(size=(n, 4))),
                                 jnp.asarray(rng.uniform(size=n))))
    want = np.empty(n)
    for k in range(n):
        while True:
            f = m + s * rng.standard_cauchy()
            if f > 0:
                break
        want[k] = min(f, 1.0)
    assert np.all((got > 0) & (got <= 1))
    assert stats.ks_2samp(got, want).pvalue > 1e-3


def test_archive_update_deletes_at_random_when_full():
    """A full archive and N successes: N of the 2 N candidates survive, those with the smallest
    keys, in entry order (the oracle's deletion of the largest key)."""
    n = 5
    rng = np.random.default_rng(4)
    archive = rng.normal(size=(n, 2))
    parents = rng.normal(size=(n, 2))
    success = np.array([True, False, True, True, True])
    keys = rng.integers(0, 2**32, 2 * n, dtype=np.uint32)
    keys[1] = keys[7]  # a tie between an old member and a new one
    got, size = jax.jit(shade.archive_update)(archive, jnp.int32(n), parents, success, keys)
    entries = [(int(keys[j]), archive[j]) for j in range(n)]
    entries += [(int(keys[n + i]), parents[i]) for i in range(n) if success[i]]
    while len(entries) > n:
        top = max(k for k, _ in entries)
        del entries[max(j for j, (k, _) in enumerate(entries) if k == top)]
    assert int(size) == n
    np.testing.assert_allclose(np.asarray(got), np.array([a for _, a in entries]), rtol=1e-6)


def test_memory_update_with_infinite_improvement():
    """A success from a target at +inf (NaN region) takes the whole weight; memories stay
    finite; no success leaves the memories and the slot alone."""
    f = jnp.asarray([0.3, 0.6, 0.9])
    cr = jnp.asarray([0.1, 0.5, 0.8])
    mf, mcr = jnp.full(2, 0.5), jnp.full(2, 0.5)
    update = jax.jit(shade.memory_update)
    new_f, new_cr, k = update(mf, mcr, jnp.int32(1), jnp.asarray([True, True, False]), f, cr,
                              jnp.asarray([jnp.inf, 2.0, 0.0]))
    np.testing.assert_allclose(np.asarray(new_f), [0.5, 0.3], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(new_cr), [0.5, 0.1], rtol=1e-6)
    assert int(k) == 0
    same_f, same_cr, k = update(mf, mcr, jnp.int32(1), jnp.zeros(3, bool), f, cr, jnp.zeros(3))
    np.testing.assert_array_equal(np.asarray(same_f), np.asarray(mf))
    assert int(k) == 1


# ----------------------------------------------------------------------------------------------
# Properties over a fixed set of shapes (each shape compiles once per algorithm)

SHAPES = {"n8-d4": (8, 4), "n5-d2": (5, 2)}
STEPS = 12


def _box(d):
    lower = np.array([-5.0, -1.0, 0.0, 2.0])[:d]
    upper = np.array([5.0, 3.0, 1.0, 4.0])[:d]
    centre = np.array([4.9, -0.95, 0.9, 3.99])[:d]  # optimum near the faces
    return lower, upper, centre


@functools.lru_cache(maxsize=None)
def _shifted_problem(d):
    lower, upper, centre = _box(d)
    return jiwoa.Problem(lambda x: jnp.sum((x - jnp.asarray(centre, x.dtype)) ** 2), lower,
                         upper, name=f"shifted-sphere-{d}d")


@functools.partial(jax.jit, static_argnums=0)
def _trajectory(opt, key, problem, params):
    """Like core.run, recording each step's population, best, evaluation count and state."""
    init_key, steps_key = jax.random.split(key)
    state = opt.init(init_key, problem, params)

    def body(s, t):
        s, _ = opt.step(jax.random.fold_in(steps_key, t), s, problem, params)
        return s, s

    _, states = jax.lax.scan(body, state, jnp.arange(opt.num_steps))
    return state, states


def _params(mod, a, b):
    if mod is de:
        return de.Params(F=0.05 + 1.95 * a, CR=b)
    return shade.Params(p_max=0.05 + 0.95 * a, memory_cr_init=b)


CASES = {f"{name}-{shape}": (mod, config, shape)
         for name, mod, config in (("de", de, {}), ("shade", shade, {}))
         for shape in SHAPES}
CASES["shade-reduction-n8-d4"] = (shade, {"population_reduction": True}, "n8-d4")


@pytest.mark.parametrize("case", list(CASES))
@settings(max_examples=10)
@given(seed=st.integers(0, 2**32 - 1), a=st.floats(0.0, 1.0), b=st.floats(0.0, 1.0))
def test_properties(case, seed, a, b):
    """Inside the box at every step, best-so-far never worsens and is the fitness of
    best_position, num_evals = N (t + 1) after t steps; for SHADE the archive holds at most as
    many as the population and the memories stay in (0, 1] and [0, 1]."""
    mod, config, shape = CASES[case]
    n, d = SHAPES[shape]
    problem = _shifted_problem(d)
    opt = mod.make(n, STEPS, **config)
    problem, params = core.prepare(opt, problem, _params(mod, a, b))
    state0, states = _trajectory(opt, jax.random.key(seed), problem, params)
    lower, upper = np.asarray(problem.lower), np.asarray(problem.upper)
    for p in (np.asarray(state0.positions), np.asarray(states.positions)):
        assert np.all(p >= lower) and np.all(p <= upper)
    best = np.concatenate([[float(state0.best_fitness)], np.asarray(states.best_fitness)])
    assert np.all(np.diff(best) <= 0)
    recomputed = np.asarray(jax.vmap(problem.point_fitness)(states.best_position))
    np.testing.assert_allclose(best[1:], recomputed, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(np.asarray(states.num_evals), n * np.arange(2, STEPS + 2))
    assert int(state0.num_evals) == n
    if mod is shade:
        active = np.asarray(states.active_size)
        assert np.all(np.asarray(states.archive_size) <= active)
        mf, mcr = np.asarray(states.memory_f), np.asarray(states.memory_cr)
        assert np.all((mf > 0) & (mf <= 1)) and np.all((mcr >= 0) & (mcr <= 1))
        if config:
            assert np.all(np.diff(active) <= 0) and active[-1] == 4
        else:
            assert np.all(active == n)
    else:
        active = np.full(STEPS, n)
    # greedy selection keeps the best-so-far in the population (and the reduction never drops it)
    fit = np.asarray(states.fitness)
    np.testing.assert_array_equal([fit[t, :active[t]].min() for t in range(STEPS)], best[1:])


@pytest.mark.parametrize("mod", [de, shade], ids=["de", "shade"])
def test_same_seed_same_result_and_batch_size_independent(mod):
    opt = mod.make(8, STEPS)
    problem = _shifted_problem(4)
    three, trace3 = jiwoa.run_trials(opt, 11, problem, num_trials=3)
    again, _ = jiwoa.run_trials(opt, 11, problem, num_trials=3)
    five, trace5 = jiwoa.run_trials(opt, 11, problem, num_trials=5)
    other, _ = jiwoa.run_trials(opt, 12, problem, num_trials=3)
    for a, b in zip(jax.tree_util.tree_leaves(three), jax.tree_util.tree_leaves(again)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for a, b in zip(jax.tree_util.tree_leaves(three), jax.tree_util.tree_leaves(five)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b)[:3], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(trace3.curve), np.asarray(trace5.curve)[:3],
                               rtol=1e-5, atol=1e-6)
    assert not np.array_equal(np.asarray(three.positions), np.asarray(other.positions))
    assert not np.array_equal(np.asarray(three.positions[0]), np.asarray(three.positions[1]))
    assert np.all(np.asarray(five.num_evals) == 8 * (STEPS + 1))


def test_nan_fitness_never_becomes_the_best():
    """NaN on half of the box is +inf: never the best, and SHADE's memories stay finite."""
    lower, upper = np.array([-5.0, -1.0, 0.0, 2.0]), np.array([5.0, 3.0, 1.0, 4.0])
    problem = jiwoa.Problem(lambda x: jnp.where(x[0] > 0, jnp.nan, jnp.sum(x * x)), lower,
                            upper, name="nan-half")
    for mod in (de, shade):
        state, trace = jiwoa.run_trials(mod.make(8, STEPS), 3, problem, num_trials=4)
        assert np.all(np.isfinite(np.asarray(state.best_fitness)))
        assert np.all(np.asarray(state.best_position)[:, 0] <= 0)
        assert not np.any(np.isnan(np.asarray(trace.curve)))
    assert np.all(np.isfinite(np.asarray(state.memory_f)))
    assert np.all(np.isfinite(np.asarray(state.memory_cr)))


# ----------------------------------------------------------------------------------------------
# They work: the 10-D sphere to below 1e-6 within a stated budget


SPHERE_10D = jiwoa.Problem(lambda x: jnp.sum(x * x), np.full(10, -100.0), np.full(10, 100.0),
                           name="sphere-10d")


@pytest.mark.parametrize("mod,steps", [(de, 400), (shade, 300)], ids=["de", "shade"])
def test_converges_on_the_10d_sphere(mod, steps):
    """N = 50 on [-100, 100]^10, float32: DE within 50 x 401 = 20,050 evaluations, SHADE
    within 15,050, every one of 5 trials below 1e-6 (measured: 1e-8 is reached after about
    13,400 and 9,800 evaluations, medians of 10 trials)."""
    state, _ = jiwoa.run_trials(mod.make(50, steps), 0, SPHERE_10D, num_trials=5,
                                trace="curve")
    assert np.all(np.asarray(state.best_fitness) < 1e-6), np.asarray(state.best_fitness)


# ----------------------------------------------------------------------------------------------
# Bad settings raise ValueError naming the parameter, before anything is compiled


@pytest.mark.parametrize("field,value", [("F", 0.0), ("F", -0.5), ("F", 2.5), ("F", math.nan),
                                         ("CR", -0.1), ("CR", 1.5), ("CR", math.inf)])
def test_de_rejects_bad_params(field, value):
    with pytest.raises(ValueError, match=f"{field} must"):
        de.SPEC.params(**{field: value})


@pytest.mark.parametrize("field,value", [("p_max", 0.0), ("p_max", 1.5), ("scale_f", 0.0),
                                         ("scale_cr", -0.1), ("memory_f_init", 0.0),
                                         ("memory_f_init", 1.2), ("memory_cr_init", 1.5)])
def test_shade_rejects_bad_params(field, value):
    with pytest.raises(ValueError, match=f"{field} must"):
        shade.SPEC.params(**{field: value})


def test_bad_settings_raise_before_compiling():
    before = compilation.compile_count()
    for mod in (de, shade):
        with pytest.raises(ValueError, match="population_size"):
            mod.make(3, 10)
        with pytest.raises(ValueError, match="population_size"):
            mod.SPEC.build(2, 10)
    for h in (0, 2.5, -1):
        with pytest.raises(ValueError, match="memory_size"):
            shade.make(8, 10, memory_size=h)
    with pytest.raises(ValueError, match="F must"):
        jiwoa.run_trials(de.make(8, 10), 0, SPHERE_10D, de.Params(F=0.0), num_trials=1)
    with pytest.raises(ValueError, match="p_max must"):
        jiwoa.run_trials(shade.make(8, 10), 0, SPHERE_10D, shade.Params(p_max=2.0),
                         num_trials=1)
    # a Config built by hand (without make) is checked where init is traced
    opt = core.Optimizer("de", de.Config(population_size=3, num_steps=5), de.init, de.step,
                         de.Params())
    with pytest.raises(ValueError, match="population_size"):
        jiwoa.run_trials(opt, 0, SPHERE_10D, num_trials=1)
    assert compilation.compile_count() == before


def test_state_layout_and_spec():
    for mod, label in ((de, "DE"), (shade, "SHADE")):
        assert mod.SPEC.label == label and mod.SPEC.name == label.lower()
        state = mod.make(8, 3).init(jax.random.key(0), _shifted_problem(4).with_dtype("float32"),
                                    mod.Params())
        for field in ("positions", "fitness", "best_position", "best_fitness", "num_evals",
                      "iteration"):
            assert hasattr(state, field)
        assert state.num_evals.dtype == np.int32 and int(state.num_evals) == 8
    assert shade.memory_size(shade.make(8, 3).config) == 8
    assert shade.memory_size(shade.make(8, 3, memory_size=6).config) == 6
