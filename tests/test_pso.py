"""PSO: the update rules against a NumPy transcription, a whole step, and search quality."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jiwoa
from jiwoa import algorithms
from jiwoa.algorithms import pso as mod
from tests.reference import functions_np, pso_np

if mod.SPEC.name not in algorithms.names():
    algorithms.register(mod.SPEC)

N, D = 6, 4
_velocity_jit = jax.jit(mod.velocity_update)
_position_jit = jax.jit(mod.position_update)


def _swarm(seed):
    rng = np.random.default_rng(seed)
    lower = rng.uniform(-5, 0, D)
    upper = lower + rng.uniform(0.5, 5, D)
    x = rng.uniform(lower, upper, (N, D))
    pbest = rng.uniform(lower, upper, (N, D))
    gbest = rng.uniform(lower, upper)
    v = rng.uniform(-1, 1, (N, D)) * (upper - lower)
    r1, r2 = rng.uniform(0, 1, (2, N, D))
    w, c1, c2 = rng.uniform(0.3, 1.0), rng.uniform(0, 2.5), rng.uniform(0, 2.5)
    vmax = rng.uniform(0.05, 0.5) * (upper - lower)
    return x, v, pbest, gbest, r1, r2, w, c1, c2, vmax, lower, upper


@given(seed=st.integers(0, 2**31 - 1))
def test_velocity_update_matches_numpy(seed):
    x, v, pbest, gbest, r1, r2, w, c1, c2, vmax, _, _ = _swarm(seed)
    with jax.enable_x64(True):
        got = np.asarray(_velocity_jit(*map(jnp.asarray, (x, v, pbest, gbest, r1, r2, w, c1, c2,
                                                          vmax))))
    want = pso_np.velocity_update(x, v, pbest, gbest, r1, r2, w, c1, c2, vmax)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)
    assert np.all(np.abs(got) <= vmax[None, :])


@given(seed=st.integers(0, 2**31 - 1))
def test_position_update_matches_numpy(seed):
    x, v, _, _, _, _, _, _, _, _, lower, upper = _swarm(seed)  # |v| up to the box width
    with jax.enable_x64(True):
        got_x, got_v = _position_jit(*map(jnp.asarray, (x, v, lower, upper)))
    want_x, want_v = pso_np.position_update(x, v, lower, upper)
    np.testing.assert_allclose(np.asarray(got_x), want_x, rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(np.asarray(got_v), want_v)


def test_inertia_weight_goes_from_w_start_to_w_end():
    T = 50
    w = np.array([float(mod.inertia_weight(t, T, 0.9, 0.4)) for t in (0, 25, 50)])
    np.testing.assert_allclose(w, [0.9, 0.65, 0.4], rtol=1e-6)
    ts = jnp.arange(T)
    ws = np.asarray(jax.vmap(lambda t: mod.inertia_weight(t, T, 0.9, 0.4))(ts))
    assert np.all(np.diff(ws) < 0)


def test_draw_distribution():
    r1, r2 = jax.jit(lambda k: mod.draw(k, 40, 50, jnp.float32))(jax.random.key(5))
    r1, r2 = np.asarray(r1).ravel(), np.asarray(r2).ravel()
    for r in (r1, r2):
        assert r.min() >= 0 and r.max() < 1 and abs(r.mean() - 0.5) < 0.02
    assert abs(np.corrcoef(r1, r2)[0, 1]) < 0.05


_step = jax.jit(
    lambda opt, key, state, problem, params: opt.step(key, state, problem, params),
    static_argnums=0)  # one compiled step per (optimizer, dtype)


def _problem():
    base = jiwoa.problems.get("F4")
    return jiwoa.Problem(base.fitness, np.asarray(base.lower)[:D], np.asarray(base.upper)[:D],
                         "F4-4d")


@pytest.mark.parametrize("t", [0, 7, 19])
@pytest.mark.parametrize("coefficients", ["vector", "scalar"])
def test_step_matches_numpy(t, coefficients):
    """A whole step: draws, inertia weight, velocity clamp, clipping, personal and global best.
    ``coefficients="scalar"``: one r1, r2 per particle (N hashes), the same for every dimension."""
    T = 20
    params = mod.Params()
    with jax.enable_x64(True):
        opt = mod.make(N, T, coefficients=coefficients)
        problem, p = jiwoa.core.prepare(opt, _problem(), params, "float64")
        state = opt.init(jax.random.key(1), problem, p)
        state, _ = _step(opt, jax.random.key(50), state, problem, p)  # nonzero velocities
        state = state._replace(iteration=jnp.asarray(t, jnp.int32))
        key = jax.random.key(100 + t)
        new_state, info = _step(opt, key, state, problem, p)
        r1, r2 = mod.draw(key, N, D if coefficients == "vector" else 1, jnp.float64)
    r1, r2 = (np.broadcast_to(np.asarray(r), (N, D)) for r in (r1, r2))
    s = {k: np.asarray(v) for k, v in state._asdict().items()}
    w = pso_np.inertia_weight(t, T, 0.9, 0.4)
    want = pso_np.step(s["positions"], s["velocities"], s["fitness"], s["personal_best_positions"],
                       s["personal_best_fitness"], s["best_position"], float(s["best_fitness"]),
                       np.asarray(r1), np.asarray(r2), w, 2.0, 2.0, 0.2,
                       np.asarray(problem.lower), np.asarray(problem.upper), functions_np.rastrigin)
    for name, value in want.items():
        np.testing.assert_allclose(np.asarray(getattr(new_state, name)), value, rtol=1e-12,
                                   atol=1e-12, err_msg=name)
    np.testing.assert_allclose(float(info.inertia), w, rtol=1e-12)
    assert int(new_state.num_evals) == int(state.num_evals) + N
    assert int(new_state.iteration) == t + 1


def test_first_step_from_zero_velocity_keeps_the_leader():
    """v = 0 initially: the particle holding the global best has no pull, so it stays put."""
    opt = mod.make(N, 10)
    problem, params = jiwoa.core.prepare(opt, _problem(), None)
    state = opt.init(jax.random.key(3), problem, params)
    assert np.all(np.asarray(state.velocities) == 0)
    new_state, _ = _step(opt, jax.random.key(4), state, problem, params)
    leader = int(np.argmin(np.asarray(state.fitness)))
    np.testing.assert_array_equal(np.asarray(new_state.positions[leader]),
                                  np.asarray(state.positions[leader]))


@pytest.mark.parametrize("name", ["F1", "F4", "F7"])
def test_beats_random_search(name):
    pop, steps, trials = 30, 200, 10
    state, _ = jiwoa.run_trials(mod.make(pop, steps), 0, jiwoa.problems.get(name),
                                num_trials=trials)
    ours = float(np.median(np.asarray(state.best_fitness)))
    random = functions_np.random_search_median(name, pop * (steps + 1), trials)
    assert ours < random, (ours, random)


@pytest.mark.parametrize("field,value", [("w_start", -0.1), ("w_end", float("nan")),
                                         ("c1", -1.0), ("c2", float("inf")),
                                         ("vmax_fraction", 0.0)])
def test_check_params_rejects(field, value):
    with pytest.raises(ValueError, match=field):
        mod.SPEC.params(**{field: value})


def test_state_layout():
    state = mod.make(N, 3).init(jax.random.key(0), _problem().with_dtype("float32"),
                                mod.Params())
    for field in ("positions", "best_position", "best_fitness", "num_evals", "iteration"):
        assert hasattr(state, field)
    assert state.num_evals.dtype == np.int32 and int(state.num_evals) == N
