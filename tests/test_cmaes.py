"""CMA-ES (jiwoa.algorithms.cmaes): one generation against the NumPy oracle of Hansen's tutorial,
its Table 1, restarts, the box, and the `cmaes` package's behaviour on the sphere and the
ellipsoid.

Programs compiled: one generation per (n, lambda, variant) in float64, and a few whole runs.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jiwoa import core
from jiwoa.algorithms import cmaes
from jiwoa.objective import Problem
from tests.reference import cmaes_np


def _rosen(x):
    return jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2)


def _rosen_np(x):
    return float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2))


@pytest.mark.parametrize("n,lam", [(2, 6), (5, 8), (10, 10), (20, 12), (40, 15)])
def test_default_population_and_table1(n, lam):
    assert cmaes.default_population(n) == lam
    for diagonal in (False, True):
        st = cmaes.strategy(n, lam, diagonal)
        ref = cmaes_np.table1(n, lam, diagonal)
        assert st.mu == ref["mu"] == lam // 2
        np.testing.assert_allclose(st.weights, ref["w"], rtol=1e-14)
        for ours, theirs in (("mu_eff", "mu_eff"), ("c_sigma", "c_s"), ("d_sigma", "d_s"),
                             ("c_c", "c_c"), ("c_1", "c_1"), ("c_mu", "c_mu"),
                             ("chi_n", "chi")):
            assert math.isclose(getattr(st, ours), ref[theirs], rel_tol=1e-14), ours


@pytest.mark.parametrize("diagonal", [False, True])
def test_one_generation_matches_the_tutorial_oracle(diagonal):
    """Five generations into a run on a shifted Rosenbrock in a box of unequal sides (the state
    far from its start), one more generation in JAX and in the oracle from the same draws."""
    n, lam = 5, 8
    lower = np.array([-5.0, -2.0, -3.0, -4.0, -1.0])
    upper = np.array([5.0, 3.0, 2.0, 4.0, 6.0])
    with jax.enable_x64(True):
        prob = Problem(fitness=_rosen, lower=jnp.asarray(lower), upper=jnp.asarray(upper),
                       name="rosenbrock")
        opt = cmaes.make(lam, 10, restarts=False, diagonal=diagonal)
        params = cmaes.Params(sigma0=0.3)
        problem, params = core.prepare(opt, prob, params, "float64")
        key = jax.random.key(7)
        state = jax.jit(lambda k: opt.init(k, problem, params))(key)
        step = jax.jit(lambda k, s: opt.step(k, s, problem, params))
        for t in range(5):
            state, _ = step(jax.random.fold_in(key, t), state)
        k6 = jax.random.fold_in(key, 99)
        new, info = step(k6, state)
        z, _ = cmaes.draw(k6, lam, n, jnp.float64)
        s = jax.tree_util.tree_map(np.asarray, state)
        x, fx, m, sigma, C, ps, pc = cmaes_np.generation(
            _rosen_np, lower, upper, s.mean, float(s.sigma), s.cov, s.basis, s.scales,
            s.path_sigma, s.path_c, int(s.generation), np.asarray(z), diagonal)
    np.testing.assert_allclose(np.asarray(new.positions), x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(new.fitness), fx, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(new.mean), m, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(float(new.sigma), sigma, rtol=1e-11)
    np.testing.assert_allclose(np.asarray(new.path_sigma), ps, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(new.path_c), pc, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(new.cov), C, rtol=1e-10, atol=1e-14)
    if not diagonal:   # the state's eigenbasis and scales are C's
        B, D = np.asarray(new.basis), np.asarray(new.scales)
        np.testing.assert_allclose(B @ np.diag(D ** 2) @ B.T, C, rtol=1e-9, atol=1e-14)
    assert np.all((x >= lower) & (x <= upper))
    assert int(new.num_evals) == lam * 7 and not bool(info.restarted)


def _evals_to(curves, lam, target):
    hit = curves <= target
    return np.where(hit.any(axis=1), (np.argmax(hit, axis=1) + 1) * lam, np.inf)


def _package_evals(f, n, target, seeds, sigma=2.0, cap=60_000):
    """Evaluations of the `cmaes` package (its own defaults, lambda = 4 + floor(3 ln n)) to
    reach ``target`` from a uniform start in [-5, 5]^n."""
    import cmaes as package      # a test dependency (the `test` extra)
    out = []
    for s in seeds:
        rng = np.random.default_rng(s)
        es = package.CMA(mean=rng.uniform(-5, 5, n), sigma=sigma,
                         bounds=np.array([[-5.0, 5.0]] * n), seed=s)
        used, done = 0, False
        while not done and used < cap:
            told = []
            for _ in range(es.population_size):
                x = es.ask()
                v = f(x)
                used += 1
                done = done or v <= target
                told.append((x, v))
            es.tell(told)
        out.append(used if done else np.inf)
    return np.asarray(out, float)


@pytest.mark.parametrize("name", ["sphere", "ellipsoid"])
def test_evaluations_to_1e8_near_the_cmaes_package(name):
    """Median evaluations to 1e-8 on the shifted 10-D sphere and ellipsoid (condition 1e6),
    10 runs each, against the `cmaes` package (active CMA: negative weights, which jiwoa's
    positive-weight CMA does not have; it helps on the ellipsoid): within 1.6x."""
    n = 10
    scale = 10.0 ** (6 * np.arange(n) / (n - 1)) if name == "ellipsoid" else np.ones(n)

    def f_np(x):
        return float(np.sum(scale * (x - 1.0) ** 2))

    ref = np.median(_package_evals(f_np, n, 1e-8, range(10)))
    lam = cmaes.default_population(n)
    with jax.enable_x64(True):
        prob = Problem(fitness=lambda x: jnp.sum(jnp.asarray(scale) * (x - 1.0) ** 2),
                       lower=-5.0 * jnp.ones(n), upper=5.0 * jnp.ones(n), name=name)
        _, trace = core.run_trials(cmaes.make(lam, 800), 0, prob, num_trials=10,
                                   dtype="float64")
    ours = np.median(_evals_to(np.asarray(trace.curve), lam, 1e-8))
    assert np.isfinite(ours) and ours <= 1.6 * ref, (ours, ref)


def test_restarts_reset_the_distribution_and_keep_the_best():
    """On the sphere a run converges, TolFun/TolX fire, the distribution restarts (sigma back to
    sigma0 of the box, a new mean) while the best-so-far never worsens; without restarts the
    same run never restarts."""
    n = 4
    with jax.enable_x64(True):
        prob = Problem(fitness=lambda x: jnp.sum((x - 0.5) ** 2), lower=-jnp.ones(n),
                       upper=jnp.ones(n), name="sphere")
        for restarts in (True, False):
            state, trace = core.run_trials(cmaes.make(8, 600, restarts=restarts), 3, prob,
                                           num_trials=3, dtype="float64")
            curve = np.asarray(trace.curve)
            assert np.all(np.diff(curve, axis=1) <= 0)
            flags = np.asarray(trace.info.restarted)
            sig = np.asarray(trace.info.sigma)
            if restarts:
                assert np.all(np.asarray(state.restarts) >= 2)
                np.testing.assert_allclose(sig[flags], 0.2)        # reset to sigma0
                assert np.all(curve[:, -1] < 1e-12)
            else:
                assert not flags.any() and np.all(np.asarray(state.restarts) == 0)


@pytest.mark.parametrize("diagonal", [False, True])
def test_an_optimum_on_the_wall_is_reached_inside_the_box(diagonal):
    """The minimiser at the box's corner: every sample stays in the box and the run gets there
    (resampling, then the clipped repair with its limited step)."""
    n = 6
    with jax.enable_x64(True):
        prob = Problem(fitness=lambda x: jnp.sum((x - 3.0) ** 2), lower=-2.0 * jnp.ones(n),
                       upper=2.0 * jnp.ones(n), name="corner")
        state, trace = core.run_trials(cmaes.make(10, 300, diagonal=diagonal), 1, prob,
                                       num_trials=4, dtype="float64")
    pos = np.asarray(state.positions)
    assert np.all((pos >= -2.0) & (pos <= 2.0))
    np.testing.assert_allclose(np.asarray(trace.curve)[:, -1], n * 1.0, rtol=1e-6)


def test_bad_params_are_refused_before_compiling():
    opt = cmaes.make(8, 10)
    prob = Problem(fitness=lambda x: jnp.sum(x ** 2), lower=-jnp.ones(3), upper=jnp.ones(3),
                   name="s")
    for bad, field in ((cmaes.Params(sigma0=0.0), "sigma0"), (cmaes.Params(sigma0=1.5), "sigma0"),
                       (cmaes.Params(tol_x=-1.0), "tol_x"),
                       (cmaes.Params(tol_fun=float("nan")), "tol_fun")):
        with pytest.raises(ValueError, match=field):
            core.run_trials(opt, 0, prob, bad, num_trials=2)
