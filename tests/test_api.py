"""minimize(), input validation (before any compilation) and invariance properties."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jiwoa
from jiwoa import compilation


def sphere(x):
    return jnp.sum(x * x)


BOUNDS = [(-5.0, 5.0)] * 3


def test_minimize_single_trial_shapes_and_quality():
    res = jiwoa.minimize(sphere, BOUNDS, num_steps=100, population_size=20)
    assert res.best_position.shape == (3,)
    assert res.best_fitness.shape == ()
    assert res.curve.shape == (101,)
    assert int(res.num_evals) == 20 * 101
    assert float(res.best_fitness) < 1e-8
    assert np.isclose(res.curve[-1], res.best_fitness)
    assert res.algorithm == "shade"     # algorithm="auto" in 3 dimensions


def test_auto_picks_by_dimension_and_population_rule():
    """algorithm="auto": SHADE up to 5 dimensions, CMA-ES above, each with its own population
    rule when population_size is not given; a named algorithm runs as named."""
    assert [jiwoa.api.default_algorithm(d) for d in (2, 5, 6, 40)] == [
        "shade", "shade", "cmaes", "cmaes"]
    res = jiwoa.minimize(sphere, [(-5.0, 5.0)] * 8, num_steps=5)
    assert res.algorithm == "cmaes" and int(res.num_evals) == (4 + int(3 * np.log(8))) * 6
    res = jiwoa.minimize(sphere, BOUNDS, num_steps=5)
    assert res.algorithm == "shade" and int(res.num_evals) == 30 * 6
    old = jiwoa.minimize(sphere, BOUNDS, algorithm="iwoa", num_steps=5)   # the earlier default
    opt = jiwoa.algorithms.get("iwoa").make(30, 5)
    state, _ = jiwoa.run_trials(opt, 0, jiwoa.Problem(sphere, *np.array(BOUNDS).T),
                                num_trials=1)
    assert float(old.best_fitness) == float(state.best_fitness[0])
    with pytest.raises(ValueError, match="accepted: auto"):
        jiwoa.minimize(sphere, BOUNDS, algorithm="nelder-mead")


def test_minimize_many_trials_and_options():
    res = jiwoa.minimize(sphere, BOUNDS, algorithm="WOA", population_size=10, num_steps=30,
                         num_trials=5, seed=3, b=0.5)
    assert res.best_position.shape == (5, 3)
    assert res.best_fitness.shape == (5,)
    assert res.curve.shape == (5, 31)
    res2 = jiwoa.minimize(sphere, BOUNDS, algorithm="iwoa", population_size=10, num_steps=30,
                          num_trials=2, weight="linear", p_alpha=0.2)
    assert res2.trace.info.gamma.shape == (2, 30)
    np.testing.assert_allclose(res2.trace.info.gamma[0, 0], np.cos(1.0) + 1.0, rtol=1e-6)


def test_minimize_float64():
    with jax.enable_x64(True):
        res = jiwoa.minimize(sphere, BOUNDS, num_steps=200, population_size=20, dtype="float64")
    assert res.best_fitness.dtype == np.float64
    assert float(res.best_fitness) < 1e-20  # far below what float32 could resolve near 25


def _no_compile(fn):
    """Run fn, which must raise, and check that nothing was compiled meanwhile."""
    before = compilation.compile_count()
    fn()
    assert compilation.compile_count() == before


@pytest.mark.parametrize("kwargs,match", [
    (dict(bounds=[(1.0, 1.0)]), r"lower < upper.*dimension 0"),
    (dict(bounds=[(0.0, 1.0), (2.0, -2.0)]), r"lower < upper.*dimension 1"),
    (dict(bounds=[(0.0, np.inf)]), r"finite"),
    (dict(bounds=[(np.nan, 1.0)]), r"finite"),
    (dict(bounds=[]), r"bounds"),
    (dict(bounds=[(0.0, 1.0, 2.0)]), r"bounds"),
    (dict(bounds="abc"), r"bounds"),
    (dict(population_size=1), r"population_size.*\[2, 65536\]"),
    (dict(population_size=2.5), r"population_size"),
    (dict(population_size=10**6), r"population_size"),
    (dict(num_steps=0), r"num_steps.*>= 1"),
    (dict(num_trials=0), r"num_trials.*>= 1"),
    (dict(algorithm="nope"), r"unknown algorithm 'nope'.*iwoa.*woa"),
    (dict(algorithm="iwoa", p_alpha=1.5), r"p_alpha.*\[0, 1\]"),
    (dict(algorithm="iwoa", b=float("nan")), r"b must be finite"),
    (dict(algorithm="iwoa", weight="cubic"), r"weight.*one of.*adaptive"),
    (dict(algorithm="shade", p_max=0.0), r"p_max"),
    (dict(colour="red"), r"unknown option 'colour'"),
    (dict(dtype="int8"), r"dtype"),
    (dict(dtype="float64"), r"JAX_ENABLE_X64"),
])
def test_bad_input_raises_before_compiling(kwargs, match):
    args = dict(fun=sphere, bounds=BOUNDS, num_steps=5, population_size=4)
    args.update(kwargs)
    _no_compile(lambda: pytest.raises(ValueError, jiwoa.minimize, **args).match(match))


def test_woa_rejects_iwoa_only_config():
    with pytest.raises(ValueError, match=r"unknown option 'weight'"):
        jiwoa.minimize(sphere, BOUNDS, algorithm="woa", weight="linear", num_steps=3)


@pytest.mark.parametrize("fun,match", [
    (lambda x: x * 2.0, r"must return a scalar.*shape \(3,\)"),
    (lambda x: jnp.stack([x, x]), r"must return a scalar"),
    (lambda x: (x[0], x[1]), r"must return a scalar"),
    (lambda x: jnp.sum(x).astype(jnp.complex64), r"real number"),
])
def test_fitness_with_wrong_output_raises_before_compiling(fun, match):
    _no_compile(lambda: pytest.raises(ValueError, jiwoa.minimize, fun, BOUNDS, num_steps=3)
                .match(match))


def test_fitness_that_cannot_be_traced_raises_type_error():
    def numpy_only(x):
        return float(np.sum(np.asarray(x) ** 2))

    _no_compile(lambda: pytest.raises(TypeError, jiwoa.minimize, numpy_only, BOUNDS, num_steps=3,
                                      objective="jax").match(r"could not be traced by JAX"))
    # objective="auto" (the default) takes it for what it is: a Python function of one point
    res = jiwoa.minimize(numpy_only, BOUNDS, num_steps=3, population_size=4)
    assert res.objective == "python" and np.isfinite(res.fun)
    with pytest.raises(TypeError, match="fun must be callable"):
        jiwoa.minimize("sphere", BOUNDS)


def test_run_trials_validates_problem_and_optimizer():
    opt = jiwoa.algorithms.get("woa").make(4, 3)
    with pytest.raises(ValueError, match="lower < upper"):
        jiwoa.run_trials(opt, 0, jiwoa.Problem(sphere, np.ones(2), np.ones(2)), num_trials=1)
    with pytest.raises(TypeError, match="Problem"):
        jiwoa.run_trials(opt, 0, sphere, num_trials=1)
    with pytest.raises(ValueError, match="unknown config field"):
        jiwoa.algorithms.get("iwoa").make(4, 3, speed=2)
    with pytest.raises(TypeError, match="key"):
        jiwoa.run_trials(opt, "seed", jiwoa.problems.get("F8"), num_trials=1)


def test_integer_and_bool_fitness_are_accepted():
    res = jiwoa.minimize(lambda x: jnp.sum(jnp.round(x)).astype(jnp.int32), BOUNDS, num_steps=10,
                         population_size=6)
    assert res.best_fitness.dtype == np.float32
    assert float(res.best_fitness) <= -12.0


@pytest.mark.parametrize("name", ["woa", "iwoa"])
@pytest.mark.parametrize("transform,rtol", [
    (lambda f: 8.0 * f, 0.0),  # exact in binary floating point: the same program, bit for bit
    # another program: XLA may fuse the update differently (FMA), hence rounding-level
    # differences; a different branch or comparison would show as O(1) differences
    (lambda f: jnp.exp(f / 50.0) - 1.0, 1e-8),
])
def test_whale_trajectories_invariant_to_increasing_transform(name, transform, rtol):
    """WOA/IWOA only compare fitness values, so a strictly increasing g(f) changes nothing."""
    base = jiwoa.problems.get("F9")
    with jax.enable_x64(True):
        opt = jiwoa.algorithms.get(name).make(12, 40)
        warped = jiwoa.Problem(lambda x: transform(base.fitness(x)), base.lower, base.upper)
        a, _ = jiwoa.run_trials(opt, 2, base, num_trials=3, dtype="float64")
        b, _ = jiwoa.run_trials(opt, 2, warped, num_trials=3, dtype="float64")
    np.testing.assert_allclose(np.asarray(a.positions), np.asarray(b.positions), rtol=rtol)
    np.testing.assert_allclose(np.asarray(a.best_position), np.asarray(b.best_position), rtol=rtol)


def test_problem_is_a_pytree_with_static_fitness():
    p = jiwoa.problems.get("F8")
    leaves, treedef = jax.tree_util.tree_flatten(p)
    assert len(leaves) == 2  # lower, upper (data None has no leaves)
    q = jax.tree_util.tree_unflatten(treedef, leaves)
    assert q.fitness is p.fitness and q.name == "F8" and q.optimum == p.optimum
    assert p.num_dims == p.dim == 3
