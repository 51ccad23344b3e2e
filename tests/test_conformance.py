"""Properties every registered algorithm must have (parametrised over the registry)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jiwoa
from jiwoa import compilation, core
import jiwoa.ops.population  # noqa: F401

POP, STEPS = 8, 12
LOWER = np.array([-5.0, -1.0, 0.0, 2.0])
UPPER = np.array([5.0, 3.0, 1.0, 4.0])
CENTRE = np.array([4.0, -0.5, 0.9, 3.9])  # off-centre optimum near the box's faces


def shifted_sphere(x):
    return jnp.sum((x - jnp.asarray(CENTRE, x.dtype)) ** 2)


def nan_half(x):
    """NaN on half of the box (x0 > 0), sphere elsewhere."""
    return jnp.where(x[0] > 0, jnp.nan, jnp.sum(x * x))


PROBLEM = jiwoa.Problem(shifted_sphere, LOWER, UPPER, name="shifted-sphere-4d")
ALGORITHMS = jiwoa.algorithms.names()


@functools.lru_cache(maxsize=None)
def optimizer(name):
    return jiwoa.algorithms.get(name).make(POP, STEPS)


@functools.partial(jax.jit, static_argnums=0)
def every_step(opt, key, problem, params):
    """Like core.run, but records each step's positions and best."""
    init_key, steps_key = jax.random.split(key)
    state = opt.init(init_key, problem, params)

    def body(s, t):
        s, _ = opt.step(jax.random.fold_in(steps_key, t), s, problem, params)
        return s, (s.positions, s.best_position, s.best_fitness)

    _, out = jax.lax.scan(body, state, jnp.arange(opt.num_steps))
    return state, out


def _prepared(name, problem=PROBLEM, dtype=None):
    return core.prepare(optimizer(name), problem, None, dtype)


@pytest.mark.parametrize("name", ALGORITHMS)
@given(seed=st.integers(0, 2**32 - 1))
def test_positions_always_inside_bounds(name, seed):
    problem, params = _prepared(name)
    state0, (positions, _, _) = every_step(optimizer(name), jax.random.key(seed), problem, params)
    for p in (np.asarray(state0.positions), np.asarray(positions)):
        assert np.all(p >= LOWER.astype(np.float32)) and np.all(p <= UPPER.astype(np.float32))


@pytest.mark.parametrize("name", ALGORITHMS)
@given(seed=st.integers(0, 2**32 - 1))
def test_best_never_worsens_and_equals_fitness_of_best_position(name, seed):
    problem, params = _prepared(name)
    _, (_, best_pos, best_fit) = every_step(optimizer(name), jax.random.key(seed), problem, params)
    best_fit = np.asarray(best_fit)
    assert np.all(np.diff(best_fit) <= 0)
    recomputed = np.asarray(jax.vmap(shifted_sphere)(best_pos))
    np.testing.assert_allclose(best_fit, recomputed, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("name", ALGORITHMS)
def test_same_seed_same_result_different_seed_different_result(name):
    opt = optimizer(name)
    a, ta = jiwoa.run_trials(opt, 11, PROBLEM, num_trials=3)
    b, tb = jiwoa.run_trials(opt, 11, PROBLEM, num_trials=3)
    c, _ = jiwoa.run_trials(opt, 12, PROBLEM, num_trials=3)
    np.testing.assert_array_equal(np.asarray(a.best_position), np.asarray(b.best_position))
    np.testing.assert_array_equal(np.asarray(ta.curve), np.asarray(tb.curve))
    assert not np.array_equal(np.asarray(a.positions), np.asarray(c.positions))
    # the trials of one call differ from each other too
    assert not np.array_equal(np.asarray(a.positions[0]), np.asarray(a.positions[1]))


@pytest.mark.parametrize("name", ALGORITHMS)
def test_trial_result_independent_of_number_of_trials(name):
    opt = optimizer(name)
    problem, params = _prepared(name)
    single = jax.jit(core.run, static_argnums=0)
    keys = core.trial_keys(7, 9)
    batches = {n: jiwoa.run_trials(opt, 7, PROBLEM, num_trials=n) for n in (1, 9)}
    for i in (0, 3):
        alone, alone_trace = single(opt, keys[i], problem, params)
        for n, (state, trace) in batches.items():
            if i >= n:
                continue
            np.testing.assert_allclose(np.asarray(state.best_fitness[i]),
                                       np.asarray(alone.best_fitness), rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(np.asarray(state.positions[i]), np.asarray(alone.positions),
                                       rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(np.asarray(trace.curve[i]), np.asarray(alone_trace.curve),
                                       rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", ALGORITHMS)
def test_new_params_reuse_the_compiled_program(name):
    spec = jiwoa.algorithms.get(name)
    opt = optimizer(name)
    jiwoa.run_trials(opt, 0, PROBLEM, num_trials=2)
    before = compilation.compile_count()
    defaults = spec.params()
    changed = defaults._replace(**{f: getattr(defaults, f) * 0.5 for f in spec.params_fields
                                   if isinstance(getattr(defaults, f), float)})
    assert changed != defaults
    a, _ = jiwoa.run_trials(opt, 0, PROBLEM, changed, num_trials=2)
    # a new Optimizer object with an equal config reuses the program too
    b, _ = jiwoa.run_trials(spec.make(POP, STEPS), 0, PROBLEM, changed, num_trials=2)
    assert compilation.compile_count() == before
    np.testing.assert_array_equal(np.asarray(a.positions), np.asarray(b.positions))


@pytest.mark.parametrize("name", ALGORITHMS)
def test_nan_fitness_never_becomes_the_best(name):
    problem = jiwoa.Problem(nan_half, LOWER, UPPER, name="nan-half")
    state, trace = jiwoa.run_trials(optimizer(name), 3, problem, num_trials=4)
    assert np.all(np.isfinite(np.asarray(state.best_fitness)))
    assert np.all(np.asarray(state.best_position)[:, 0] <= 0)
    assert not np.any(np.isnan(np.asarray(trace.curve)))


@pytest.mark.parametrize("name", ALGORITHMS)
@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_state_dtypes_stable(name, dtype):
    with jax.enable_x64(dtype == "float64"):
        opt = optimizer(name)
        problem, params = _prepared(name, dtype=dtype)
        init = opt.init(jax.random.key(0), problem, params)
        state, trace = jiwoa.run_trials(opt, 0, PROBLEM, num_trials=2, dtype=dtype)
    for leaf0, leaf in zip(jax.tree_util.tree_leaves(init), jax.tree_util.tree_leaves(state)):
        assert leaf.dtype == leaf0.dtype
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert leaf.dtype == np.dtype(dtype)
    assert state.num_evals.dtype == np.int32 and init.num_evals.dtype == np.int32
    assert trace.curve.dtype == np.dtype(dtype)
    assert np.all(np.asarray(state.num_evals) == POP * (STEPS + 1))
    assert trace.curve.shape == (2, STEPS + 1)


@pytest.mark.parametrize("name", ALGORITHMS)
def test_all_algorithms_share_the_initial_population_key(name):
    """Paired statistics: uniform-init algorithms start from the same population in trial i."""
    opt = optimizer(name)
    problem, params = _prepared(name)
    key = core.trial_keys(4, 2)[1]
    init_key, _ = jax.random.split(key)
    if name == "iwoa":  # Tent init; with init="uniform" it starts where the others do
        opt = jiwoa.algorithms.get(name).make(POP, STEPS, init="uniform")
    state = opt.init(init_key, problem, params)
    expected = jiwoa.ops.population.uniform_population(init_key, POP, problem.lower, problem.upper)
    np.testing.assert_array_equal(np.asarray(state.positions), np.asarray(expected))
