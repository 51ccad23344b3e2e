"""GA and IGA: the genetic operators and the adaptive probabilities against a NumPy
transcription, whole generations, and search quality."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jiwoa
from jiwoa import algorithms, compilation, core
from jiwoa.algorithms import ga, iga
from jiwoa.keys import trial_keys
from jiwoa.ops import genetic
from tests.helpers import assert_pinned_run
from tests.reference import functions_np, ga_np
from tests.reference import genetic_bees_before as before

for _mod in (ga, iga):
    if _mod.SPEC.name not in algorithms.names():
        algorithms.register(_mod.SPEC)

P, D = 4, 5  # pairs, dimensions
_tournament = jax.jit(genetic.tournament)
_sbx = jax.jit(genetic.sbx_crossover)
_mutation = jax.jit(genetic.polynomial_mutation)
_mask = jax.jit(genetic.mutation_mask)
_elitism = jax.jit(genetic.elitism, static_argnums=4)
_adaptive = jax.jit(iga.adaptive_probability)


def _box(rng):
    lower = rng.uniform(-5, 0, D)
    return lower, lower + rng.uniform(0.5, 5, D)


@given(seed=st.integers(0, 2**31 - 1))
def test_tournament_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    fitness = rng.integers(0, 4, 7).astype(np.float64)  # ties happen
    fitness[rng.integers(0, 7)] = np.inf
    candidates = rng.integers(0, 7, (12, 2))
    got = np.asarray(_tournament(jnp.asarray(fitness), jnp.asarray(candidates, jnp.int32)))
    np.testing.assert_array_equal(got, ga_np.tournament(fitness, candidates))


@given(seed=st.integers(0, 2**31 - 1))
def test_sbx_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    lower, upper = _box(rng)
    p1, p2 = rng.uniform(lower, upper, (2, P, D))
    u = rng.uniform(0, 1, (P, D))
    u[0, :2] = [0.0, 0.5]  # the branch point and the lower end
    cross = rng.uniform(0, 1, P) < 0.7
    eta = rng.uniform(0, 30)
    with jax.enable_x64(True):
        c1, c2 = _sbx(*map(jnp.asarray, (p1, p2, u, cross, eta)))
    w1, w2 = ga_np.sbx(p1, p2, u, cross, eta)
    np.testing.assert_allclose(np.asarray(c1), w1, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(c2), w2, rtol=1e-12, atol=1e-12)
    # SBX keeps the parents' mean (Deb & Agrawal 1995)
    np.testing.assert_allclose(np.asarray(c1 + c2), p1 + p2, rtol=1e-12, atol=1e-12)


@given(seed=st.integers(0, 2**31 - 1))
def test_polynomial_mutation_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    lower, upper = _box(rng)
    x = rng.uniform(lower, upper, (2 * P, D))
    u = rng.uniform(0, 1, (2 * P, D))
    u[0, :3] = [0.0, 0.5, 1.0]
    mask = rng.uniform(0, 1, (2 * P, D)) < 0.5
    mask[0, :3] = True
    eta = rng.uniform(0, 30)
    with jax.enable_x64(True):
        got = _mutation(*map(jnp.asarray, (x, lower, upper, u, mask, eta)))
    want = ga_np.polynomial_mutation(x, lower, upper, u, mask, eta)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12, atol=1e-12)
    # |delta| <= 1: a mutation moves a gene by at most the box width
    assert np.all(np.abs(np.asarray(got) - x) <= (upper - lower)[None, :] * (1 + 1e-12))


@given(seed=st.integers(0, 2**31 - 1))
def test_mutation_mask_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    v = rng.uniform(0, 1, (2 * P, D))
    pm = rng.uniform(0, 0.6, 2 * P)
    pm[0] = 0.0
    with jax.enable_x64(True):
        mask, u = _mask(jnp.asarray(v), jnp.asarray(pm)[:, None])
    want_mask, want_u = ga_np.mutation_mask(v, pm)
    np.testing.assert_array_equal(np.asarray(mask), want_mask)
    np.testing.assert_allclose(np.asarray(u), want_u, rtol=1e-13)
    assert not np.any(np.asarray(mask)[0])


@pytest.mark.parametrize("num_elites", [0, 1, 2, 3])
@given(seed=st.integers(0, 2**31 - 1))
def test_elitism_matches_numpy(num_elites, seed):
    rng = np.random.default_rng(seed)
    n = 7
    parents, children = rng.uniform(-1, 1, (2, n, D))
    pf = rng.integers(0, 6, n).astype(np.float64)  # ties happen
    cf = rng.integers(0, 6, n).astype(np.float64)
    cf[rng.integers(0, n)] = np.inf
    with jax.enable_x64(True):
        pos, fit = _elitism(*map(jnp.asarray, (parents, pf, children, cf)), num_elites)
    want_pos, want_fit = ga_np.elitism(parents, pf, children, cf, num_elites)
    np.testing.assert_array_equal(np.asarray(pos), want_pos)
    np.testing.assert_array_equal(np.asarray(fit), want_fit)
    # the best num_elites values of parents and children together survive
    union = np.sort(np.concatenate([pf, cf]))[:num_elites]
    np.testing.assert_array_equal(np.sort(np.asarray(fit))[:num_elites], union)


@given(seed=st.integers(0, 2**31 - 1))
def test_adaptive_probability_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    fitness = rng.uniform(-3, 10, 9)
    fitness[rng.integers(0, 9)] = np.inf
    f_min, f_avg = ga_np.population_statistics(fitness)
    k_scaled, k_constant = rng.uniform(0, 1, 2)
    with jax.enable_x64(True):
        got_min, got_avg = iga.population_statistics(jnp.asarray(fitness))
        got = _adaptive(jnp.asarray(fitness), got_min, got_avg, k_scaled, k_constant)
    np.testing.assert_allclose([float(got_min), float(got_avg)], [f_min, f_avg], rtol=1e-13)
    want = [ga_np.adaptive_probability(f, f_min, f_avg, k_scaled, k_constant) for f in fitness]
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12, atol=1e-15)


def test_adaptive_probability_endpoints_and_division_guard():
    f = jnp.asarray([0.0, 1.0, 2.0, 3.0, jnp.inf])  # f_min = 0, f_avg = 1.5 (finite values)
    f_min, f_avg = iga.population_statistics(f)
    got = np.asarray(iga.adaptive_probability(f, f_min, f_avg, 0.8, 0.3))
    np.testing.assert_allclose(got, [0.0, 0.8 / 1.5, 0.3, 0.3, 0.3], rtol=1e-6)
    same = jnp.full(5, 2.0)  # converged: f_avg == f_min -> every solution counts as average
    got = np.asarray(iga.adaptive_probability(same, *iga.population_statistics(same), 0.8, 0.3))
    np.testing.assert_allclose(got, 0.8)
    assert np.all(np.isfinite(got))


def test_draw_generation_distribution():
    n, dims = 7, 6
    draws = jax.jit(jax.vmap(lambda k: genetic.draw_generation(k, n, dims, jnp.float32)))(
        jax.random.split(jax.random.key(2), 500))
    assert draws.candidates.shape == (500, 8, 2) and draws.sbx.shape == (500, 4, dims)
    assert draws.mutation.shape == (500, 8, dims) and draws.crossover.shape == (500, 4)
    counts = np.bincount(np.asarray(draws.candidates).ravel(), minlength=n)
    assert counts.size == n
    expected = counts.sum() / n
    assert np.sum((counts - expected) ** 2 / expected) < 30  # 6 degrees of freedom
    for u in (draws.crossover, draws.sbx, draws.mutation):
        u = np.asarray(u).ravel()
        assert u.min() >= 0 and u.max() < 1 and abs(u.mean() - 0.5) < 0.02
    r = np.corrcoef(np.asarray(draws.sbx[:, :, 0]).ravel(),
                    np.asarray(draws.mutation[:, :4, 0]).ravel())[0, 1]
    assert abs(r) < 0.05


_step = jax.jit(
    lambda opt, key, state, problem, params: opt.step(key, state, problem, params),
    static_argnums=0)  # one compiled step per (optimizer, dtype)


def _problem():
    base = jiwoa.problems.get("F4")
    return jiwoa.Problem(base.fitness, np.asarray(base.lower)[:D], np.asarray(base.upper)[:D],
                         "F4-5d")


def _probabilities(name, params, fitness, num_dims):
    """The (pc, pm) rules of the NumPy oracle for GA or IGA."""
    if name == "ga":
        pm = min(params.mutations_per_individual / num_dims, 1.0)
        return (lambda fa, fb: params.pc), (lambda f: pm)
    f_min, f_avg = ga_np.population_statistics(fitness)
    return ((lambda fa, fb: ga_np.adaptive_probability(min(fa, fb), f_min, f_avg, params.k1,
                                                       params.k3)),
            (lambda f: max(ga_np.adaptive_probability(f, f_min, f_avg, params.k2, params.k4)
                           / num_dims, params.pm_min)))


@pytest.mark.parametrize("name", ["ga", "iga"])
@pytest.mark.parametrize("n", [8, 7])
@pytest.mark.parametrize("t", [0, 9])
def test_step_matches_numpy(name, n, t):
    """A whole generation: draws, selection, SBX, mutation, clipping, elitism, best update."""
    mod = {"ga": ga, "iga": iga}[name]
    params = mod.Params()
    if name == "ga":
        params = params._replace(pc=0.8, mutations_per_individual=2.0)  # both branches occur
    with jax.enable_x64(True):
        opt = mod.make(n, 20)
        problem, p = jiwoa.core.prepare(opt, _problem(), params, "float64")
        state = opt.init(jax.random.key(1), problem, p)
        for i in range(t):  # a population shaped by selection, for IGA's statistics
            state, _ = _step(opt, jax.random.key(1000 + i), state, problem, p)
        key = jax.random.key(100 + t)
        new_state, info = _step(opt, key, state, problem, p)
        draws = genetic.draw_generation(key, n, D, jnp.float64)
    s = {k: np.asarray(v) for k, v in state._asdict().items()}
    lower, upper = np.asarray(problem.lower), np.asarray(problem.upper)
    pc, pm = _probabilities(name, params, s["fitness"], D)
    children, pcs, pms = ga_np.generation(
        s["positions"], s["fitness"], np.asarray(draws.candidates), np.asarray(draws.crossover),
        np.asarray(draws.sbx), np.asarray(draws.mutation), pc, pm, lower, upper, params.eta_c,
        params.eta_m)
    child_fit = functions_np.rastrigin(children)
    want_pos, want_fit = ga_np.elitism(s["positions"], s["fitness"], children, child_fit,
                                       opt.config.num_elites)
    np.testing.assert_allclose(np.asarray(new_state.positions), want_pos, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(new_state.fitness), want_fit, rtol=1e-12, atol=1e-12)
    expect_best = min(float(s["best_fitness"]), float(child_fit.min()))
    np.testing.assert_allclose(float(new_state.best_fitness), expect_best, rtol=1e-12)
    np.testing.assert_allclose(float(info.crossover_probability), pcs.mean(), rtol=1e-12)
    np.testing.assert_allclose(float(info.mutation_probability), pms.mean(), rtol=1e-12)
    assert new_state.positions.shape == (n, D)  # an odd n drops the last child
    assert int(new_state.num_evals) == int(state.num_evals) + n
    assert int(new_state.iteration) == t + 1


@pytest.mark.parametrize("name", ["ga", "iga"])
@pytest.mark.parametrize("fn", ["F1", "F4", "F7"])
def test_beats_random_search(name, fn):
    pop, steps, trials = 30, 200, 10
    state, _ = jiwoa.run_trials(algorithms.get(name).make(pop, steps), 0, jiwoa.problems.get(fn),
                                num_trials=trials)
    ours = float(np.median(np.asarray(state.best_fitness)))
    random = functions_np.random_search_median(fn, pop * (steps + 1), trials)
    assert ours < random, (ours, random)


@pytest.mark.parametrize("name,field,value", [
    ("ga", "pc", 1.5), ("ga", "eta_c", -1.0), ("ga", "eta_m", float("nan")),
    ("ga", "mutations_per_individual", -0.5), ("iga", "k1", 1.2), ("iga", "k4", -0.1),
    ("iga", "pm_min", 2.0), ("iga", "eta_c", float("inf"))])
def test_check_params_rejects(name, field, value):
    with pytest.raises(ValueError, match=field):
        algorithms.get(name).params(**{field: value})


@pytest.mark.parametrize("num_elites", [-1, 8, 2.0])
def test_num_elites_validated(num_elites):
    opt = ga.make(8, 3, num_elites=num_elites)
    with pytest.raises(ValueError, match="num_elites"):
        jiwoa.run_trials(opt, 0, _problem(), num_trials=1)


def test_iga_mutates_about_half_a_gene_per_child():
    """k2 = k4 = 0.5 are per-bit rates: per gene they are divided by D (iga docstring)."""
    problem = jiwoa.problems.get("F1")  # 30-D
    _, trace = jiwoa.run_trials(iga.make(30, 20), 0, problem, num_trials=2)
    pm = np.asarray(trace.info.mutation_probability)
    assert pm.max() <= 0.5 / problem.num_dims + 1e-7
    assert pm.min() >= iga.Params().pm_min - 1e-7


# ----------------------------------------------------------------------------------------------
# The rewritten elitism against the formulation it replaced (tests/reference/
# genetic_bees_before.py), bit for bit, and whole seeded runs against the old code

_elitism_before = jax.jit(before.elitism, static_argnums=4)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("num_elites", [0, 1, 2, 3])
@given(seed=st.integers(0, 2**31 - 1))
def test_elitism_is_bit_identical_to_before(dtype, num_elites, seed):
    """Ties, +-inf and NaN fitness (also all children -inf, where the slots repeat)."""
    rng = np.random.default_rng(seed)
    n = 7
    parents, children = rng.uniform(-1, 1, (2, n, D))
    specials = np.array([np.inf, -np.inf, np.nan])
    pf = rng.integers(0, 4, n).astype(np.float64)  # ties happen
    cf = rng.integers(0, 4, n).astype(np.float64)
    for f in (pf, cf):
        hit = rng.uniform(size=n) < 0.3
        f[hit] = rng.choice(specials, hit.sum())
    if seed % 5 == 0:
        cf[:] = -np.inf
    args = [np.asarray(a, dtype) for a in (parents, pf, children, cf)]
    with jax.enable_x64(dtype == "float64"):
        got = _elitism(*map(jnp.asarray, args), num_elites)
        want = _elitism_before(*map(jnp.asarray, args), num_elites)
    for g, w in zip(got, want):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))


# Whole seeded runs of GA and IGA (30-D F4; F1 was checked too when they were pinned, and left
# out to keep the suite short). Bit for bit where that holds, on one machine: the run with the
# rewritten elitism against the same run traced with the old one, in this process. Against the
# code before the rewrite, to rounding: its runs were pinned as sha256 digests on one machine,
# and XLA's CPU code follows the host's instruction set (a digest fails on a CPU without FMA),
# so they are pinned here by the run sums of those same runs (taken where the digests held;
# tests/helpers.py, PINNED_RTOL: 2e-5 relative in float32, 1e-12 in float64).
_PINNED = {
    ("ga", "F4", "float32"): [1022.3348388671875, 15040.974182128906, 32414.541595458984,
                              15448.691023600699],
    ("ga", "F4", "float64"): [1033.6292016880598, 15090.38725360695, 33637.01470459908,
                              17700.800441175863],
    ("iga", "F4", "float32"): [1131.1270446777344, 15876.018249511719, 35188.615234375,
                               15518.456749513625],
    ("iga", "F4", "float64"): [1121.023664551086, 15880.49299876486, 35352.13299991327,
                               18675.575878996755],
}


@pytest.mark.parametrize("name,fn,dtype", sorted(_PINNED))
def test_pinned_runs_equal_the_code_before_to_rounding(name, fn, dtype):
    assert_pinned_run(*before.seeded_run(name, fn, dtype), _PINNED[name, fn, dtype], dtype)


def _traced_run(name, dtype):
    """The pinned run's (state, trace) and jaxpr, traced now (so that a swapped module
    attribute is what it runs) and compiled at run_trials' level for it ("fast")."""
    spec = algorithms.get(name)
    opt = spec.make(30, 12)
    with jax.enable_x64(True):
        problem, params = core.prepare(opt, jiwoa.problems.get("F4"), spec.params(), dtype)
        keys = trial_keys(11, 3)

        def run(k):
            return core.run_batch(opt, k, problem, params)

        options = {"xla_backend_optimization_level": compilation.FAST_LEVEL}
        out = jax.jit(run, compiler_options=options)(keys)
        return jax.tree_util.tree_map(np.asarray, out), str(jax.make_jaxpr(run)(keys))


@pytest.mark.parametrize("name", ["ga", "iga"])
@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_whole_runs_are_bit_identical_to_the_old_elitism(monkeypatch, name, dtype):
    new, new_jaxpr = _traced_run(name, dtype)
    monkeypatch.setattr(genetic, "elitism", before.elitism)
    old, old_jaxpr = _traced_run(name, dtype)
    assert old_jaxpr != new_jaxpr   # the old elitism is what the second run traced
    for o, n in zip(jax.tree_util.tree_leaves(old), jax.tree_util.tree_leaves(new)):
        assert o.dtype == n.dtype
        np.testing.assert_array_equal(o, n)
