"""ACO_R (Socha & Dorigo 2008): each rule and a whole step against a NumPy transcription."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jiwoa
from jiwoa import algorithms
from jiwoa.algorithms import aco as mod
from jiwoa.ops import sorting
from tests.reference import aco_np, functions_np

if mod.SPEC.name not in algorithms.names():
    algorithms.register(mod.SPEC)

K, D = 8, 5
LOWER = np.array([-5.0, -1.0, 0.0, 2.0, -3.0])
UPPER = np.array([5.0, 3.0, 1.0, 4.0, 3.0])

_weights = jax.jit(mod.guide_probabilities, static_argnums=(0, 2))
_select = jax.jit(mod.select_guides)
_sample = jax.jit(mod.sample_solutions)
_update = jax.jit(mod.update_archive)
_draw = jax.jit(mod._draw, static_argnums=(1, 2, 3))


@pytest.mark.parametrize("k", [2, 8, 30, 50])
@pytest.mark.parametrize("q", [1e-4, 0.1, 0.5, 3.0])
def test_rank_weights_match_the_paper(k, q):
    with jax.enable_x64(True):
        w = np.asarray(mod.rank_weights(k, q, jnp.float64))
        p = np.asarray(_weights(k, q, jnp.float64))
    np.testing.assert_allclose(w, aco_np.rank_weights(k, q), rtol=1e-13, atol=0)
    np.testing.assert_allclose(p, aco_np.guide_probabilities(k, q), rtol=1e-13, atol=1e-300)
    assert np.all(np.diff(p) <= 0) and abs(p.sum() - 1) < 1e-12


@given(seed=st.integers(0, 2**31 - 1))
def test_guide_selection_matches_inverse_cdf(seed):
    rng = np.random.default_rng(seed)
    q = rng.choice([1e-4, 0.05, 0.1, 0.3, 1.0])
    u = rng.uniform(0, 1, 40)
    u[:3] = [0.0, 1 - 2.0**-23, 0.5]
    with jax.enable_x64(True):
        p = _weights(K, q, jnp.float64)
        got = np.asarray(_select(p, jnp.asarray(u)))
    want = aco_np.select_guides(aco_np.guide_probabilities(K, q), u)
    np.testing.assert_array_equal(got, want)
    assert got.min() >= 0 and got.max() < K


@pytest.mark.parametrize("q", [0.1, 1e-4])
def test_guide_search_counts_like_the_dense_comparison(q):
    """Above the dense limit the guides come from a binary search in the sorted cdf: the same
    integers as the dense count, also for k = 4,096, q = 0.1, whose float32 cdf (a parallel
    prefix sum) is not monotone in its flat tail."""
    k = 4096
    p = mod.guide_probabilities(k, q, jnp.float32)
    cdf = jnp.cumsum(p)
    u = jnp.concatenate([jax.random.uniform(jax.random.key(0), (k - 3,)),
                         jnp.asarray([0.0, 1.0 - 2.0**-23, 0.999999])])
    got = np.asarray(_select(p, u))
    want = np.minimum(np.sum(np.asarray(cdf)[None, :] <= np.asarray(u * cdf[-1])[:, None],
                             axis=1), k - 1)
    np.testing.assert_array_equal(got, want)


def test_guide_selection_never_picks_a_zero_weight_rank():
    # q = 1e-4: only rank 0 has weight; even u just below 1 must choose it
    with jax.enable_x64(True):
        p = _weights(30, 1e-4, jnp.float64)
        got = np.asarray(_select(p, jnp.asarray([0.0, 0.5, 1 - 2.0**-23])))
    np.testing.assert_array_equal(got, [0, 0, 0])


def test_guide_frequencies_follow_the_weights():
    p = np.asarray(mod.guide_probabilities(K, 0.3, jnp.float32))
    u = (np.arange(100000) + 0.5) / 100000  # evenly spread: frequencies = probabilities
    counts = np.bincount(np.asarray(_select(jnp.asarray(p), jnp.asarray(u, jnp.float32))),
                         minlength=K)
    np.testing.assert_allclose(counts / u.size, p, atol=1e-4)


def _archive(rng):
    archive = rng.uniform(LOWER, UPPER, (K, D))
    archive[3] = archive[1]  # a duplicate member: zero distance terms
    return archive


@given(seed=st.integers(0, 2**31 - 1))
def test_gaussian_sampling_matches_the_kernel(seed):
    rng = np.random.default_rng(seed)
    archive = _archive(rng)
    guides = rng.integers(0, K, K)
    z = rng.normal(size=(K, D)) * 2.0  # large enough that some coordinates clip
    xi = rng.uniform(0.1, 2.0)
    with jax.enable_x64(True):
        got, sigma = _sample(jnp.asarray(archive), jnp.asarray(guides, jnp.int32), jnp.asarray(z),
                             jnp.asarray(xi), jnp.asarray(LOWER), jnp.asarray(UPPER))
    want, want_sigma = aco_np.sample_solutions(archive, guides, z, xi, LOWER, UPPER)
    np.testing.assert_allclose(np.asarray(sigma), want_sigma, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12, atol=1e-14)


def test_gaussian_sampling_large_archive_path():
    """Archives above the unroll limit take the sorted prefix-sum form: same numbers."""
    rng = np.random.default_rng(5)
    k = mod._UNROLL_MAX_ARCHIVE + 7
    archive = rng.uniform(-1, 1, (k, 3))
    guides = rng.integers(0, k, 11)
    z = rng.normal(size=(11, 3))
    lo, hi = -np.ones(3), np.ones(3)
    with jax.enable_x64(True):
        got, sigma = _sample(jnp.asarray(archive), jnp.asarray(guides, jnp.int32), jnp.asarray(z),
                             jnp.asarray(0.85), jnp.asarray(lo), jnp.asarray(hi))
    want, want_sigma = aco_np.sample_solutions(archive, guides, z, 0.85, lo, hi)
    np.testing.assert_allclose(np.asarray(sigma), want_sigma, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12)


_sum_sorted = jax.jit(sorting.sum_abs_deviation_sorted)


def _direct_sum(archive, centres):  # float64 NumPy: sum_e |s_e - v| term by term
    a, c = np.asarray(archive, np.float64), np.asarray(centres, np.float64)
    return np.abs(a[None, :, :] - c[:, None, :]).sum(axis=1)


@given(seed=st.integers(0, 2**31 - 1))
def test_sorted_deviation_sum_equals_the_direct_sum_with_ties(seed):
    """Guides are archive members, archives hold duplicates: the prefix-sum form is exact to
    rounding (float64), whatever the split among tied entries."""
    rng = np.random.default_rng(seed)
    archive = rng.integers(-3, 4, (70, 3)).astype(np.float64)  # many ties per coordinate
    centres = np.concatenate([archive[rng.integers(0, 70, 9)], rng.uniform(-4, 4, (2, 3))])
    with jax.enable_x64(True):
        got = np.asarray(_sum_sorted(jnp.asarray(archive), jnp.asarray(centres)))
    np.testing.assert_allclose(got, _direct_sum(archive, centres), rtol=1e-13, atol=1e-12)
    assert np.all(got >= 0)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_integer_keyed_row_sort_equals_jnp_sort(dtype):
    rng = np.random.default_rng(3)
    x = rng.normal(size=(4, 50)) * 10.0 ** rng.integers(-30, 30, (4, 50))
    x[0, :6] = [0.0, -0.0, np.inf, -np.inf, -1e-300, 5e-324]  # signs, infinities, subnormals
    with jax.enable_x64(dtype == "float64"):
        x = jnp.asarray(x.astype(dtype))
        got = np.asarray(jax.jit(sorting.sort_rows)(x))
        want = np.asarray(jnp.sort(x, axis=1))
    assert got.dtype == want.dtype
    np.testing.assert_array_equal(got, want)


def test_sorted_deviation_sum_keeps_a_converged_spread_in_float32():
    """An archive converged far from the origin (offset 300, spread 1e-3) in float32: the sum
    keeps its spread (the column is shifted by its median before the prefix sums)."""
    rng = np.random.default_rng(2)
    archive = (300.0 + 1e-3 * rng.normal(size=(200, 4))).astype(np.float32)
    archive[:3] = archive[3]  # identical members: their mutual terms are 0
    centres = archive[rng.integers(0, 200, 16)]
    got = np.asarray(_sum_sorted(jnp.asarray(archive), jnp.asarray(centres)))
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, _direct_sum(archive, centres), rtol=2e-4)
    same = np.full((100, 2), 7.25, np.float32)  # every term 0: exactly 0, never below
    assert np.all(np.asarray(_sum_sorted(jnp.asarray(same), jnp.asarray(same[:5]))) == 0)


@pytest.mark.parametrize("n", [13, 60, 100, 200])
def test_stable_order_equals_the_dense_ranks(n):
    """Both sides of the switch give the same indices as ranking by one dense comparison, with
    ties, infinities and both signed zeros (equal for ``<`` and for the sort's comparator)."""
    rng = np.random.default_rng(n)
    order = jax.jit(mod.stable_order, static_argnums=1)
    dense = jax.jit(lambda f, c: mod._order(mod.stable_ranks(f), c), static_argnums=1)
    for _ in range(5):
        f = rng.integers(-2, 3, n).astype(np.float32)
        f[rng.integers(0, n, 4)] = np.inf
        f[rng.integers(0, n, 3)] = -0.0
        for count in (n // 2, n):
            want = np.asarray(dense(jnp.asarray(f), count))
            np.testing.assert_array_equal(np.asarray(order(jnp.asarray(f), count)), want)
            np.testing.assert_array_equal(want, np.argsort(f + 0.0, kind="stable")[:count])


@given(seed=st.integers(0, 2**31 - 1))
def test_archive_update_keeps_the_best_k_sorted(seed):
    rng = np.random.default_rng(seed)
    archive, new = rng.normal(size=(K, D)), rng.normal(size=(K, D))
    fit = rng.integers(0, 6, K).astype(float)  # many ties between and within the two sets
    new_fit = rng.integers(0, 6, K).astype(float)
    fit[0], new_fit[1] = np.inf, np.inf
    with jax.enable_x64(True):
        got, got_f = _update(*map(jnp.asarray, (archive, fit, new, new_fit)))
    want, want_f = aco_np.update_archive(archive, fit, new, new_fit)
    np.testing.assert_array_equal(np.asarray(got_f), want_f)
    np.testing.assert_array_equal(np.asarray(got), want)


@given(seed=st.integers(0, 2**31 - 1))
def test_stable_ranks_equal_a_stable_argsort(seed):
    f = np.random.default_rng(seed).integers(0, 5, 13).astype(np.float32)
    f[2] = np.inf
    ranks = np.asarray(mod.stable_ranks(jnp.asarray(f)))
    np.testing.assert_array_equal(np.argsort(ranks), np.argsort(f, kind="stable"))


def test_draws_are_uniform_and_standard_normal():
    keys = jax.random.split(jax.random.key(3), 200)
    u, z = jax.vmap(lambda k: mod._draw(k, 30, 7, jnp.float32))(keys)
    u, z = np.asarray(u).ravel(), np.asarray(z).ravel()  # 6,000 and 42,000 numbers
    assert u.min() >= 0 and u.max() < 1 and abs(u.mean() - 0.5) < 0.01
    assert abs(z.mean()) < 0.02 and abs(z.std() - 1) < 0.02
    assert abs(np.mean(np.abs(z) < 1) - 0.6827) < 0.01  # shape, not just moments
    assert np.all(np.isfinite(z)) and np.abs(z).max() < 5.4
    with jax.enable_x64(True):  # the same numbers in a float64 run
        u64, z64 = mod._draw(keys[0], 30, 7, jnp.float64)
    np.testing.assert_array_equal(np.asarray(z64, np.float32), np.asarray(z[:210]).reshape(30, 7))
    np.testing.assert_array_equal(np.asarray(u64, np.float32), u[:30])


@pytest.mark.parametrize("k, dims, t", [(K, D, 0), (K, D, 1), (K, D, 6), (80, 3, 0)])
def test_step_matches_numpy_transcription(k, dims, t):
    """A whole step from an unsorted (init) and a sorted archive: draws, guides, archive, best.
    k = 80 > 64 takes the large-archive paths (sorted sums, sorted ranks, guide search)."""
    with jax.enable_x64(True):
        base = jiwoa.problems.get("F4").with_dtype("float64")
        problem = jiwoa.Problem(base.fitness, base.lower[:dims], base.upper[:dims],
                                f"F4-{dims}d")
        opt = mod.make(k, 20)
        params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64),
                                        mod.SPEC.params(q=0.3, xi=0.85))
        state = opt.init(jax.random.key(1), problem, params)
        step = jax.jit(opt.step)
        for i in range(t):
            state, _ = step(jax.random.key(50 + i), state, problem, params)
        key = jax.random.key(100 + t)
        new_state, info = step(key, state, problem, params)
        u, z = _draw(key, k, dims, jnp.float64)
    lo, hi = np.asarray(problem.lower), np.asarray(problem.upper)
    archive, fit, new, best_pos, best_f = aco_np.step(
        np.asarray(state.positions), np.asarray(state.fitness), np.asarray(state.best_position),
        float(state.best_fitness), np.asarray(u), np.asarray(z), 0.3, 0.85, lo, hi,
        functions_np.rastrigin)
    np.testing.assert_allclose(np.asarray(new_state.positions), archive, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(new_state.fitness), fit, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(new_state.best_position), best_pos, rtol=1e-12)
    np.testing.assert_allclose(float(new_state.best_fitness), best_f, rtol=1e-12)
    assert np.all(np.diff(np.asarray(new_state.fitness)) >= 0)  # sorted after a step
    assert float(new_state.best_fitness) == float(new_state.fitness[0])
    assert int(new_state.num_evals) == int(state.num_evals) + k
    assert int(new_state.iteration) == t + 1
    assert np.isfinite(float(info.mean_sigma)) and float(info.mean_sigma) > 0


def test_check_params_names_the_parameter():
    for bad in (dict(q=0.0), dict(q=-1.0), dict(xi=float("nan")), dict(xi=0.0)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            mod.SPEC.params(**bad)
    mod.SPEC.params(q=1e-4, xi=2.0)




@pytest.mark.parametrize("name", ["F1", "F4", "F7"])
def test_beats_uniform_random_search(name):
    N, T = 30, 200
    problem = jiwoa.problems.get(name)
    state, _ = jiwoa.run_trials(mod.make(N, T), 0, problem, num_trials=10)
    ours = float(np.median(np.asarray(state.best_fitness)))
    assert ours < functions_np.random_search_median(name, N * (T + 1), 10)


def test_ants_per_step_runs_inner_iterations_of_m_ants():
    """ants_per_step = m: N / m archive updates of m ants per step, N evaluations per step."""
    with jax.enable_x64(True):
        base = jiwoa.problems.get("F4").with_dtype("float64")
        problem = jiwoa.Problem(base.fitness, base.lower[:D], base.upper[:D], "F4-5d")
        opt = mod.make(K, 20, ants_per_step=2)
        params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64),
                                        mod.SPEC.params(q=0.3, xi=0.85))
        state = opt.init(jax.random.key(1), problem, params)
        key = jax.random.key(7)
        new_state, info = jax.jit(opt.step)(key, state, problem, params)
        u, z = _draw(key, K, D, jnp.float64)
    lo, hi = np.asarray(problem.lower), np.asarray(problem.upper)
    archive, fit = np.asarray(state.positions), np.asarray(state.fitness)
    best_pos, best_f = np.asarray(state.best_position), float(state.best_fitness)
    u, z = np.asarray(u), np.asarray(z)
    for i in range(K // 2):  # consecutive rows of the step's draws, two ants each
        archive, fit, _, best_pos, best_f = aco_np.step(
            archive, fit, best_pos, best_f, u[2 * i:2 * i + 2], z[2 * i:2 * i + 2], 0.3, 0.85,
            lo, hi, functions_np.rastrigin)
    np.testing.assert_allclose(np.asarray(new_state.positions), archive, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(new_state.fitness), fit, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(float(new_state.best_fitness), best_f, rtol=1e-12)
    assert int(new_state.num_evals) == int(state.num_evals) + K
    assert np.isfinite(float(info.mean_sigma))


def test_ants_per_step_default_is_one_iteration_of_n_ants():
    problem = jiwoa.problems.get("F8")
    a, ta = jiwoa.run_trials(mod.make(K, 6), 4, problem, num_trials=2)
    b, tb = jiwoa.run_trials(mod.make(K, 6, ants_per_step=K), 4, problem, num_trials=2)
    np.testing.assert_array_equal(np.asarray(a.positions), np.asarray(b.positions))
    np.testing.assert_array_equal(np.asarray(ta.curve), np.asarray(tb.curve))


@pytest.mark.parametrize("m", [3, -1, 9, 2.0])
def test_ants_per_step_validated(m):
    with pytest.raises(ValueError, match="ants_per_step"):
        jiwoa.run_trials(mod.make(K, 3, ants_per_step=m), 0, jiwoa.problems.get("F8"),
                         num_trials=1)
