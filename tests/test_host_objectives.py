"""Host objectives (NumPy batch and plain Python functions) and ask/tell against the scan.

Small fixed shapes (population 8, 3-D, 12 steps) so that every program compiles fast.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jiwoa
from jiwoa import compilation, host
from jiwoa.ask_tell import site_sizes

BOUNDS = [(-5.0, 5.0)] * 3
SMALL = dict(population_size=8, num_steps=12, num_trials=3, seed=4, compile="fast")
ALGORITHMS = jiwoa.algorithms.names()


def sphere_jax(x):
    return jnp.sum(x * x)


def sphere_np(X):
    return np.sum(X * X, axis=1)


def sphere_py(x):
    return float(np.sum(x * x))


def chebyshev_jax(x):
    return jnp.max(jnp.abs(x - 0.5))


def chebyshev_np(X):
    return np.max(np.abs(X - np.float32(0.5)), axis=1)


def rastrigin_jax(x):
    return 10.0 * x.shape[0] + jnp.sum(x * x - 10.0 * jnp.cos(2 * jnp.pi * x))


def rastrigin_np(X):
    return 10.0 * X.shape[1] + np.sum(X * X - 10.0 * np.cos(2 * np.pi * X), axis=1)


def holes_jax(x):
    """NaN where x0 > 2, +inf where x1 < -2: both count as +inf."""
    base = jnp.sum(x * x)
    return jnp.where(x[0] > 2.0, jnp.nan, jnp.where(x[1] < -2.0, jnp.inf, base))


def holes_np(X):
    base = np.sum(X * X, axis=1)
    return np.where(X[:, 0] > 2.0, np.nan, np.where(X[:, 1] < -2.0, np.inf, base))


@pytest.mark.parametrize("name", ALGORITHMS)
def test_numpy_objective_equals_its_jax_twin_for_every_algorithm(name):
    # max |x - 0.5| is exact in both (no rounding but the subtraction's, the same in both):
    # the host path must then give the JAX path's run bit for bit
    a = jiwoa.minimize(chebyshev_jax, BOUNDS, algorithm=name, **SMALL)
    b = jiwoa.minimize(chebyshev_np, BOUNDS, algorithm=name, objective="numpy", **SMALL)
    assert a.objective == "jax" and b.objective == "numpy"
    np.testing.assert_array_equal(a.best_fitness, b.best_fitness)
    np.testing.assert_array_equal(a.best_position, b.best_position)
    np.testing.assert_array_equal(a.curve, b.curve)
    np.testing.assert_array_equal(a.num_evals, b.num_evals)


@pytest.mark.parametrize("name", ["iwoa", "abc"])
def test_python_objective_equals_numpy_and_jax(name):
    a = jiwoa.minimize(chebyshev_jax, BOUNDS, algorithm=name, **SMALL)
    c = jiwoa.minimize(lambda x: float(np.max(np.abs(x - np.float32(0.5)))), BOUNDS,
                       algorithm=name, objective="python", **SMALL)
    assert c.objective == "python"
    np.testing.assert_array_equal(a.curve, c.curve)
    np.testing.assert_array_equal(a.best_position, c.best_position)


def test_sphere_rastrigin_and_nan_inf_objectives_match_the_jax_path():
    # NumPy and XLA may round a sum or a cosine differently by an ulp: the same run to
    # rounding (float64), not bit for bit
    with jax.enable_x64(True):
        a = jiwoa.minimize(sphere_jax, BOUNDS, dtype="float64", **SMALL)
        b = jiwoa.minimize(sphere_np, BOUNDS, dtype="float64", **SMALL)
        np.testing.assert_allclose(a.curve, b.curve, rtol=1e-12)
        a = jiwoa.minimize(rastrigin_jax, BOUNDS, dtype="float64", **SMALL)
        b = jiwoa.minimize(rastrigin_np, BOUNDS, dtype="float64", **SMALL)
    assert b.objective == "numpy"
    np.testing.assert_allclose(a.curve, b.curve, rtol=1e-12, atol=1e-12)
    c = jiwoa.minimize(holes_jax, BOUNDS, algorithm="pso", **SMALL)
    d = jiwoa.minimize(holes_np, BOUNDS, algorithm="pso", **SMALL)
    np.testing.assert_allclose(c.curve, d.curve, rtol=1e-6)
    assert np.all(np.isfinite(d.best_fitness)) and not np.any(np.isnan(d.curve))


@pytest.mark.parametrize("name", ["iwoa", "abc"])
def test_one_host_call_per_evaluation_site_for_all_trials(name):
    calls = []

    def counted(X):
        calls.append(X.shape)
        return np.sum(X * X, axis=1)

    res = jiwoa.minimize(counted, BOUNDS, algorithm=name, objective="numpy", **SMALL)
    opt = jiwoa.algorithms.get(name).make(population_size=8, num_steps=12)
    prob = jiwoa.Problem(sphere_jax, np.full(3, -5.0), np.full(3, 5.0))
    per_step = site_sizes(opt, prob, opt.default_params)
    assert calls[0] == (1, 3)                              # the validation call
    run_calls = calls[1:]
    assert len(run_calls) == 1 + 12 * len(per_step)       # init + every site of every step
    assert run_calls[0] == (3 * 8, 3)                      # all 3 trials in one call
    assert [s[0] for s in run_calls[1:1 + len(per_step)]] == [3 * k for k in per_step]
    assert int(np.sum(res.num_evals)) == sum(s[0] for s in run_calls)


def test_auto_detection():
    lo, hi = np.full(3, -1.0), np.full(3, 1.0)
    dt = np.float32
    assert host.detect_objective(sphere_jax, lo, hi, dt) == "jax"
    assert host.detect_objective(sphere_np, lo, hi, dt) == "numpy"
    assert host.detect_objective(sphere_py, lo, hi, dt) == "python"
    # written for one point, but a [3, 3] batch also returns 3 numbers (of rows, not points):
    # the point calls disagree, so it is a Python function
    assert host.detect_objective(lambda x: float(x[0]) ** 2 + x[1] ** 2 + x[2], lo, hi,
                                 dt) == "python"
    # np.sum(..., axis=-1) works both ways and agrees: a NumPy batch function
    assert host.detect_objective(lambda x: np.sum(np.asarray(x) ** 2, axis=-1), lo, hi,
                                 dt) == "numpy"
    with pytest.raises(ValueError, match="neither a JAX function.*objective="):
        host.detect_objective(lambda x: {}["missing"], lo, hi, dt)


def test_host_objective_errors_are_clear_and_raised_before_compiling():
    before = compilation.compile_count()
    with pytest.raises(ValueError, match=r"objective='numpy'.*return shape \(1,\)"):
        jiwoa.minimize(lambda X: np.sum(X), BOUNDS, objective="numpy", **SMALL)
    with pytest.raises(ValueError, match=r"objective='python'.*one number"):
        jiwoa.minimize(lambda x: x * 2, BOUNDS, objective="python", **SMALL)
    with pytest.raises(ValueError, match="objective must be one of"):
        jiwoa.minimize(sphere_np, BOUNDS, objective="torch", **SMALL)
    with pytest.raises(TypeError, match="could not be traced by JAX"):
        jiwoa.minimize(sphere_py, BOUNDS, objective="jax", **SMALL)
    assert compilation.compile_count() == before


def test_an_exception_inside_the_objective_reaches_the_caller():
    def flaky(X):
        if flaky.calls >= 3:
            raise KeyError("simulator went away")
        flaky.calls += 1
        return np.sum(X * X, axis=1)

    flaky.calls = 0
    with pytest.raises(RuntimeError, match="simulator went away") as info:
        jiwoa.minimize(flaky, BOUNDS, objective="numpy", **SMALL)
    assert isinstance(info.value.__cause__, KeyError)


# ---------------------------------------------------------------------------------------------
# ask/tell


def _drive(opt, state, fitness):
    while not state.done(opt):
        x, state = opt.ask(state)
        state = opt.tell(state, fitness(x))
    return state


@pytest.mark.parametrize("name", ALGORITHMS)
def test_ask_tell_equals_the_scan_for_every_algorithm(name):
    # an objective without rounding (max |x - 0.5|): a transcendental one may round by an ulp
    # differently inside the scan's fused program and in a program of its own
    problem = jiwoa.Problem(chebyshev_jax, np.full(3, -5.0), np.full(3, 5.0))
    opt = jiwoa.algorithms.get(name).make(population_size=8, num_steps=6)
    state, trace = jiwoa.run_trials(opt, 11, problem, num_trials=2, compile="fast")
    evaluate = jax.jit(problem.evaluate)
    one = _drive(opt, opt.start(11, problem, trial=1), evaluate)
    ours = jax.tree_util.tree_leaves(one.state)
    scans = jax.tree_util.tree_leaves(jax.tree_util.tree_map(lambda a: a[1], state))
    assert len(ours) == len(scans)
    for a, b in zip(ours, scans):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name", ["iwoa", "abc", "pso"])
def test_ask_tell_of_a_batch_of_trials(name):
    problem = jiwoa.Problem(chebyshev_jax, np.full(3, -5.0), np.full(3, 5.0))
    opt = jiwoa.algorithms.get(name).make(population_size=8, num_steps=6)
    state, _ = jiwoa.run_trials(opt, 11, problem, num_trials=2, compile="fast")
    batch = _drive(opt, opt.start(11, problem, num_trials=2), jax.vmap(problem.evaluate))
    # a batch is its own program: equal to the scan up to float rounding (PSO's velocity
    # update rounds differently in it by an ulp)
    np.testing.assert_allclose(batch.state.best_fitness, state.best_fitness, rtol=1e-5)
    np.testing.assert_array_equal(batch.num_evals, state.num_evals)


def test_ask_tell_asks_the_same_points_twice_and_validates_values():
    opt = jiwoa.algorithms.get("abc").make(population_size=8, num_steps=3)
    state = opt.start(0, BOUNDS)
    assert float(state.best_fitness) == np.inf and state.best_position is None
    x1, state = opt.ask(state)
    x2, _ = opt.ask(state)
    np.testing.assert_array_equal(x1, x2)
    assert x1.shape == (8, 3)
    with pytest.raises(ValueError, match=r"values must have shape \(8,\)"):
        opt.tell(state, np.zeros(7))
    with pytest.raises(ValueError, match="real numbers"):
        opt.tell(state, ["a"] * 8)
    with pytest.raises(TypeError, match="Optimizer.start"):
        opt.ask({"not": "a state"})
    state = opt.tell(state, sphere_np(np.asarray(x1)))
    x3, state = opt.ask(state)             # ABC: the employed phase (4 sources)
    assert x3.shape == (4, 3)
    state = opt.tell(state, [np.nan] * 4)  # NaN counts as +inf
    x4, state = opt.ask(state)             # then the onlookers (4)
    assert x4.shape == (4, 3) and state.site == 1


def test_a_full_ask_tell_step_is_jittable_inside_a_scan():
    problem = jiwoa.problems.get("F1")
    opt = jiwoa.algorithms.get("iwoa").make(population_size=8, num_steps=5)
    state, _ = jiwoa.run_trials(opt, 2, problem.with_dtype(np.float32), num_trials=1,
                                compile="fast")
    s = opt.start(2, problem)
    x, s = opt.ask(s)
    s = opt.tell(s, problem.evaluate(x))

    def one_step(s, _):
        x, s = opt.ask(s)
        return opt.tell(s, problem.evaluate(x)), None

    s, _ = jax.jit(lambda s: jax.lax.scan(one_step, s, None, length=5))(s)
    np.testing.assert_array_equal(s.state.best_position, state.best_position[0])
    assert int(s.t) == 5 and s.done(opt)
