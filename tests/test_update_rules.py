"""The whale update against a NumPy transcription of the equations, with injected numbers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jax.extend.random import threefry_2x32

import jiwoa
from jiwoa.ops import random as jrandom
from jiwoa.ops import whale
from tests.helpers import assert_pinned_run
from tests.reference import whale_np

N, D = 8, 5

_move_jit = jax.jit(whale.whale_move)


def _numbers(seed, dtype):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-10, 10, (N, D))
    best = rng.uniform(-10, 10, D)
    idx = rng.integers(0, N, N)
    A = rng.uniform(-2.5, 2.5, N)  # both |A| < 1 and |A| >= 1
    C = rng.uniform(0, 2, N)
    l = rng.uniform(-1, 1, N)
    p = rng.uniform(0, 1, N)
    gamma = rng.uniform(0.1, 1.6)
    b = rng.uniform(0.5, 1.5)
    cast = lambda a: np.asarray(a, dtype)  # noqa: E731
    return [cast(v) for v in (X, best)] + [idx] + [cast(v) for v in (A, C, l, p)] + [gamma, b]


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@given(seed=st.integers(0, 2**31 - 1))
def test_move_matches_numpy_transcription(dtype, seed):
    with jax.enable_x64(dtype == "float64"):
        X, best, idx, A, C, l, p, gamma, b = _numbers(seed, dtype)
        got = _move_jit(jnp.asarray(X), jnp.asarray(best), jnp.asarray(idx, jnp.int32),
                        jnp.asarray(A), jnp.asarray(C), jnp.asarray(l), jnp.asarray(p >= 0.5),
                        jnp.asarray(gamma, dtype), jnp.asarray(b, dtype))
        assert got.dtype == np.dtype(dtype)
    want = whale_np.move(X.astype(np.float64), best.astype(np.float64), X[idx].astype(np.float64),
                         A, C, l, p, gamma, b)
    tol = 1e-12 if dtype == "float64" else 2e-5
    np.testing.assert_allclose(np.asarray(got), want, rtol=tol, atol=tol * 20)


def test_move_covers_every_branch():
    # with these numbers each whale takes a known branch; a swapped branch changes the result
    X, best, idx, A, C, l, p, gamma, b = _numbers(0, "float64")
    A[:3], p[:3] = 0.5, 0.1  # encircling
    A[3:6], p[3:6] = 1.5, 0.1  # search
    p[6:] = 0.9  # spiral
    with jax.enable_x64(True):
        got = np.asarray(_move_jit(*map(jnp.asarray, (X, best, idx, A, C, l)), jnp.asarray(p >= 0.5),
                                   gamma, b))
    want = whale_np.move(X, best, X[idx], A, C, l, p, gamma, b)
    np.testing.assert_allclose(got, want, rtol=1e-12)
    enc = best - gamma * A[0] * np.abs(C[0] * best - X[0])
    np.testing.assert_allclose(got[0], enc, rtol=1e-12)


def test_threefry_words_equal_jax_threefry():
    key = jnp.array([0x12345678, 0x9ABCDEF0], jnp.uint32)
    counter = jnp.arange(101, dtype=jnp.uint32)
    hi, lo = jrandom.threefry2x32(key[0], key[1], counter, jnp.zeros_like(counter))
    ref = threefry_2x32(key, jnp.concatenate([counter, jnp.zeros_like(counter)]))
    np.testing.assert_array_equal(np.concatenate([hi, lo]), np.asarray(ref))
    typed = jax.random.wrap_key_data(key)
    a, b = jrandom.threefry_words(typed, 101)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(hi))
    np.testing.assert_array_equal(np.asarray(b), np.asarray(lo))


@pytest.mark.parametrize("num_bits,n", [(17, 30), (17, 256), (32, 30), (32, 65536), (32, 7), (8, 3)])
def test_index_from_bits_is_exact_floor(num_bits, n):
    rng = np.random.default_rng(n + num_bits)
    field = rng.integers(0, 2**num_bits, 5000, dtype=np.uint64)
    field[:2] = [0, 2**num_bits - 1]
    got = np.asarray(jrandom.index_from_bits(jnp.asarray(field.astype(np.uint32)), num_bits, n))
    want = (field * n) >> np.uint64(num_bits)
    np.testing.assert_array_equal(got, want.astype(np.int64))
    assert got.min() >= 0 and got.max() < n


def test_uniform_from_bits_range_and_resolution():
    words = jnp.array([0, 511, 512, 2**32 - 1], jnp.uint32)
    u = np.asarray(jrandom.uniform_from_bits(words, jnp.float32))
    np.testing.assert_array_equal(u, [0.0, 0.0, 2.0**-23, 1 - 2.0**-23])


@pytest.mark.parametrize("with_r2", [True, False])
def test_draw_whales_distribution(with_r2):
    P = 30
    keys = jax.random.split(jax.random.key(3), 400)
    draws, _ = jax.jit(jax.vmap(lambda k: whale.draw_whales(k, P, jnp.float32, with_r2)))(keys)
    spiral = np.asarray(draws.spiral).ravel()
    assert abs(spiral.mean() - 0.5) < 0.01  # 12,000 coins
    for u in (draws.r1, draws.l, draws.r2) if with_r2 else (draws.r1, draws.l):
        u = np.asarray(u).ravel()
        lo = -1.0 if u.min() < 0 else 0.0
        assert u.min() >= lo and u.max() < 1.0
        assert abs(np.mean(u) - (lo + 1) / 2) < 0.02
    counts = np.bincount(np.asarray(draws.rand_index).ravel(), minlength=P)
    assert counts.size == P
    expected = 12000 / P
    chi2 = np.sum((counts - expected) ** 2 / expected)
    assert chi2 < 70  # 29 degrees of freedom: p < 1e-4 for a fair index
    if with_r2:  # r1 and r2 come from different words: uncorrelated
        r = np.corrcoef(np.asarray(draws.r1).ravel(), np.asarray(draws.r2).ravel())[0, 1]
        assert abs(r) < 0.05


STEP_CASES = {
    "woa": dict(),
    "iwoa": dict(),
    "iwoa-linear": dict(weight="linear"),
    "iwoa-fixed": dict(weight="fixed"),
    "woa-vector": dict(coefficients="vector"),
    "iwoa-vector": dict(coefficients="vector"),
    "woa-mirjalili": dict(spiral="mirjalili"),
    "iwoa-vector-mirjalili": dict(coefficients="vector", spiral="mirjalili"),
}


def _optimizer(case):
    name = case.split("-")[0]
    return jiwoa.algorithms.get(name).make(N, 20, **STEP_CASES[case])


@pytest.mark.parametrize("case", sorted(STEP_CASES))
@pytest.mark.parametrize("t", [0, 7, 19])
def test_step_matches_numpy_transcription(case, t):
    """A whole step: schedules, draws, branch choice, clipping, best update."""
    with jax.enable_x64(True):
        opt = _optimizer(case)
        cfg = opt.config
        problem = jiwoa.problems.get("F4").with_dtype("float64")
        problem = jiwoa.Problem(problem.fitness, problem.lower[:D], problem.upper[:D], "F4-5d")
        params = jiwoa.algorithms.get("iwoa").params(p_alpha=0.4, b=1.0)
        params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64), params)
        state = opt.init(jax.random.key(1), problem, params)
        state = state._replace(iteration=jnp.asarray(t, jnp.int32))
        key = jax.random.key(100 + t)
        new_state, info = jax.jit(opt.step)(key, state, problem, params)
        vector = cfg.coefficients == "vector"
        draws, extra = whale.draw_whales(key, N, jnp.float64, cfg.coefficient == "random",
                                         extra=cfg.convergence == "cosine",
                                         num_dims=D if vector else None)
    T = cfg.num_steps
    r1, l = np.asarray(draws.r1), np.asarray(draws.l)
    if cfg.spiral == "mirjalili":
        l = whale_np.mirjalili_l(t, T, (l + 1) / 2)
    p = np.where(np.asarray(draws.spiral), 0.75, 0.25)
    if cfg.convergence == "cosine":
        u, n = np.asarray(extra, np.float64) // 512 * 2.0**-23
        a = whale_np.iwoa_alpha(t, T, u, n, 0.4)
    else:
        a = whale_np.woa_a(t, T)
    A = 2 * a * r1 - a
    C = (2 * np.asarray(draws.r2) if cfg.coefficient == "random"
         else np.full(A.shape, whale_np.iwoa_c(t, T)))
    g = whale_np.gamma(cfg.weight, t, T)
    X = np.asarray(state.positions)
    best = np.asarray(state.best_position)
    move = whale_np.move_vector if vector else whale_np.move
    assert A.shape == ((N, D) if vector else (N,))
    want = move(X, best, X[np.asarray(draws.rand_index)], A, C, l, p, g, 1.0)
    want = np.clip(want, np.asarray(problem.lower), np.asarray(problem.upper))
    np.testing.assert_allclose(np.asarray(new_state.positions), want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(float(info.convergence), a, rtol=1e-12)
    np.testing.assert_allclose(float(info.gamma), g, rtol=1e-12)
    with jax.enable_x64(True):
        fit = np.array([float(problem.fitness(jnp.asarray(x))) for x in want])
    expect_best = min(float(state.best_fitness), fit.min())
    np.testing.assert_allclose(float(new_state.best_fitness), expect_best, rtol=1e-12)
    assert int(new_state.num_evals) == int(state.num_evals) + N
    assert int(new_state.iteration) == t + 1


def test_iwoa_with_every_change_off_is_woa():
    """WOA is the whale family with IWOA's four changes switched off, draw for draw."""
    problem = jiwoa.problems.get("F1")
    woa = jiwoa.algorithms.get("woa").make(N, 15)
    plain = jiwoa.algorithms.get("iwoa").make(N, 15, init="uniform", coefficient="random",
                                              convergence="linear", weight="fixed")
    a, ta = jiwoa.run_trials(woa, 5, problem, num_trials=2)
    b, tb = jiwoa.run_trials(plain, 5, problem, num_trials=2)
    np.testing.assert_array_equal(np.asarray(a.positions), np.asarray(b.positions))
    np.testing.assert_array_equal(np.asarray(ta.curve), np.asarray(tb.curve))


@pytest.mark.parametrize("name", ["woa", "iwoa"])
def test_diagnostics_do_not_change_the_search(name):
    spec = jiwoa.algorithms.get(name)
    problem = jiwoa.problems.get("F8")
    full, tf = jiwoa.run_trials(spec.make(N, 15), 2, problem, num_trials=3)
    lite, tl = jiwoa.run_trials(spec.make(N, 15, diagnostics=False), 2, problem, num_trials=3)
    np.testing.assert_allclose(np.asarray(full.positions), np.asarray(lite.positions), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(tf.curve), np.asarray(tl.curve), rtol=1e-6)
    assert isinstance(tl.info, whale.WhaleBestInfo) and isinstance(tf.info, whale.WhaleInfo)
    np.testing.assert_allclose(np.asarray(tf.info.gamma), np.asarray(tl.info.gamma))


# ----------------------------------------------------------------------------------------------
# The vector reading of A and C, Mirjalili's spiral parameter, and the scalar reading pinned


@pytest.mark.parametrize("scalar_c", [False, True])
@given(seed=st.integers(0, 2**31 - 1))
def test_vector_move_matches_numpy_transcription(scalar_c, seed):
    rng = np.random.default_rng(seed)
    X, best, idx, _, _, l, p, gamma, b = _numbers(seed, "float64")
    A = rng.uniform(-2.5, 2.5, (N, D))  # both branches within one whale
    C = np.full((N, D), rng.uniform(0, 2)) if scalar_c else rng.uniform(0, 2, (N, D))
    with jax.enable_x64(True):
        got = _move_jit(*map(jnp.asarray, (X, best, idx, A, C[0, 0] if scalar_c else C, l)),
                        jnp.asarray(p >= 0.5), gamma, b)
    want = whale_np.move_vector(X, best, X[idx], A, C, l, p, gamma, b)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12, atol=1e-11)


def test_vector_move_chooses_the_branch_per_coordinate():
    X, best, idx, _, _, l, p, gamma, b = _numbers(1, "float64")
    p[:] = 0.1  # no spiral
    A = np.full((N, D), 0.5)
    A[:, 0] = 1.5  # coordinate 0 searches, the others encircle
    C = np.full((N, D), 0.7)
    with jax.enable_x64(True):
        got = np.asarray(_move_jit(*map(jnp.asarray, (X, best, idx, A, C, l)),
                                   jnp.asarray(p >= 0.5), gamma, b))
    Xr = X[idx]
    np.testing.assert_allclose(got[:, 0], Xr[:, 0] - gamma * 1.5 * np.abs(0.7 * Xr[:, 0] - X[:, 0]),
                               rtol=1e-12)
    np.testing.assert_allclose(got[:, 1:], best[1:] - gamma * 0.5 * np.abs(0.7 * best[1:] - X[:, 1:]),
                               rtol=1e-12)


@pytest.mark.parametrize("with_r2,extra", [(True, False), (False, True)])
def test_draw_whales_vector_layout(with_r2, extra):
    """The documented layout: per-whale words first, the extra row, then N D (x2) words."""
    P, dims = 7, 3
    key = jax.random.key(11)
    draws, extra_words = whale.draw_whales(key, P, jnp.float32, with_r2, extra=extra,
                                           num_dims=dims)
    head = P + int(extra)
    num = P * dims * (2 if with_r2 else 1)
    first, second = map(np.asarray, jrandom.threefry_words(key, head + -(-num // 2)))
    words = np.concatenate([first[head:], second[head:]])
    u = lambda w: (w >> 9).astype(np.float64) * 2.0**-23  # noqa: E731
    np.testing.assert_array_equal(np.asarray(draws.r1), u(words[:P * dims]).reshape(P, dims))
    if with_r2:
        np.testing.assert_array_equal(np.asarray(draws.r2),
                                      u(words[P * dims:2 * P * dims]).reshape(P, dims))
    else:
        assert draws.r2 is None
    np.testing.assert_array_equal(np.asarray(draws.l), 2 * u(first[:P]) - 1)
    np.testing.assert_array_equal(np.asarray(draws.spiral), (first[:P] >> 8) & 1 == 1)
    np.testing.assert_array_equal(np.asarray(draws.rand_index),
                                  (second[:P].astype(np.uint64) * P) >> np.uint64(32))
    if extra:
        np.testing.assert_array_equal(np.asarray(extra_words), [first[P], second[P]])


def test_draw_whales_vector_distribution():
    P, dims = 30, 10
    keys = jax.random.split(jax.random.key(5), 200)
    draws, _ = jax.jit(jax.vmap(lambda k: whale.draw_whales(k, P, jnp.float32, True,
                                                            num_dims=dims)))(keys)
    assert draws.r1.shape == (200, P, dims) and draws.r2.shape == (200, P, dims)
    r1, r2 = np.asarray(draws.r1), np.asarray(draws.r2)
    for u in (r1, r2):
        assert u.min() >= 0 and u.max() < 1 and abs(u.mean() - 0.5) < 0.01
    # independent across dimensions of a whale and between r1 and r2
    assert abs(np.corrcoef(r1[:, :, 0].ravel(), r1[:, :, 1].ravel())[0, 1]) < 0.05
    assert abs(np.corrcoef(r1.ravel(), r2.ravel())[0, 1]) < 0.02
    assert abs(np.asarray(draws.spiral).mean() - 0.5) < 0.02


@pytest.mark.parametrize("t", [0, 3, 9])
def test_mirjalili_spiral_parameter(t):
    u = np.array([0.0, 0.25, 0.5, 1 - 2.0**-23])
    with jax.enable_x64(True):
        got = np.asarray(whale.spiral_l(jnp.asarray(u), jnp.asarray(t, jnp.int32), 10,
                                        jnp.float64))
    np.testing.assert_allclose(got, whale_np.mirjalili_l(t, 10, u), rtol=1e-15)
    a2 = -1 - t / 10
    assert got[0] == 1.0 and a2 <= got.min() < a2 + 1e-6 * (1 - a2)


@pytest.mark.parametrize("name", ["woa", "iwoa"])
def test_whale_specs_accept_the_readings(name):
    spec = jiwoa.algorithms.get(name)
    cfg = spec.make(N, 5, coefficients="vector", spiral="mirjalili").config
    assert (cfg.coefficients, cfg.spiral) == ("vector", "mirjalili")
    assert spec.make(N, 5).config.coefficients == "scalar"
    assert spec.make(N, 5).config.spiral == "paper"
    with pytest.raises(ValueError, match="coefficients"):
        spec.make(N, 5, coefficients="matrix")
    with pytest.raises(ValueError, match="spiral"):
        spec.make(N, 5, spiral="log")
    if name == "woa":  # WOA pins IWOA's four switches, not the readings
        assert spec.make(N, 5, coefficients="vector").config.coefficient == "random"
        with pytest.raises(ValueError, match="init"):
            spec.make(N, 5, init="tent")


# Runs of 3 trials x 15 steps, N = 8, seed 7, float64, with the code before the
# ``coefficients`` and ``spiral`` fields existed: the defaults ("scalar", "paper") must stay
# draw for draw the same. They were pinned as sha256 digests of the final positions and curves
# on one machine; XLA's CPU code follows the host's instruction set (a digest fails on a CPU
# without FMA), so the same runs are pinned by their sums (taken where the digests held) to
# rounding (tests/helpers.py, PINNED_RTOL), and the default and the explicit reading are
# compared bit for bit with each other, in this process.
_PINNED = {
    ("woa", "F1"): [15591.441333912286, 1427453.5521209845, 164927.54649741252,
                    164927.54649741255],
    ("woa", "F8"): [-10.020084205566542, 153.47986135887803, 72.34559358726126,
                    34.068444092985445],
    ("iwoa", "F1"): [8143.31238002174, 961918.376812635, 65472.87149283639, 65472.87149283639],
    ("iwoa", "F8"): [-9.829339110391654, 154.35712498339927, 78.4506716175413, 27.57347132844788],
}


@pytest.mark.parametrize("name,fn", sorted(_PINNED))
def test_scalar_reading_is_the_code_before(name, fn):
    spec = jiwoa.algorithms.get(name)
    with jax.enable_x64(True):
        default, explicit = [jiwoa.run_trials(opt, 7, jiwoa.problems.get(fn), num_trials=3,
                                              dtype="float64")
                             for opt in (spec.make(8, 15),
                                         spec.make(8, 15, coefficients="scalar", spiral="paper"))]
    for a, b in zip(jax.tree_util.tree_leaves(default), jax.tree_util.tree_leaves(explicit)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert_pinned_run(*default, _PINNED[name, fn], "float64")


@pytest.mark.parametrize("name", ["woa", "iwoa"])
def test_vector_reading_runs_and_counts_evaluations(name):
    opt = jiwoa.algorithms.get(name).make(N, 10, coefficients="vector")
    state, trace = jiwoa.run_trials(opt, 3, jiwoa.problems.get("F1"), num_trials=2)
    assert int(state.num_evals[0]) == N * 11
    assert np.all(np.isfinite(np.asarray(trace.curve)))
    assert np.all(np.diff(np.asarray(trace.curve), axis=1) <= 0)
