"""Stopping rules, callbacks, progress and the scipy-style result view.

One problem and one optimizer shape throughout (F1 3-D, population 8, 24 steps, 4 trials,
compile "fast"), so the chunk programs compile once and every rule value reuses them.
"""

import matplotlib

matplotlib.use("Agg")

import json  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings, strategies as st  # noqa: E402

import jiwoa  # noqa: E402
from jiwoa import compilation  # noqa: E402
from jiwoa.stopping import STOP_REASONS, StopRules, run_until  # noqa: E402

STEPS, TRIALS, POP = 24, 4, 8
PROBLEM = jiwoa.Problem(lambda x: jnp.sum(x * x), np.full(3, -5.0), np.full(3, 5.0), name="sph")


def _opt(name="iwoa"):
    return jiwoa.algorithms.get(name).make(population_size=POP, num_steps=STEPS)


_FULL = {}


def full(name="iwoa"):
    """The same trials with no rule (chunks of 5 steps), computed once."""
    if name not in _FULL:
        state, trace, _ = until(name=name)
        _FULL[name] = (state, trace.curve)
    return _FULL[name]


def until(rules=StopRules(), name="iwoa", **kw):
    return run_until(_opt(name), 5, PROBLEM, num_trials=TRIALS, rules=rules, compile="fast",
                     chunk_steps=kw.pop("chunk_steps", 5), **kw)


def _check_frozen(state, trace, stop, name="iwoa"):
    """Every trial equals the unstopped run up to its stop step, and never changes after."""
    ref_state, ref_curve = full(name)
    for i in range(TRIALS):
        s = int(stop.step[i])
        np.testing.assert_array_equal(trace.curve[i, :s + 1], ref_curve[i, :s + 1])
        assert np.all(trace.curve[i, s:] == state.best_fitness[i])
        assert state.best_fitness[i] == ref_curve[i, s]
        if stop.reason[i] == 0:
            assert s == STEPS
            np.testing.assert_array_equal(state.best_position[i], ref_state.best_position[i])


@pytest.mark.parametrize("name", ["iwoa", "abc"])
def test_without_a_rule_the_chunked_run_is_run_trials(name):
    state, trace, stop = until(name=name, chunk_steps=7, callback=lambda step, best: False)
    ref_state, ref_curve = full(name)
    np.testing.assert_array_equal(trace.curve, ref_curve)     # the chunk length is free
    for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(ref_state)):
        np.testing.assert_array_equal(a, b)
    assert np.all(stop.reason == 0) and np.all(stop.step == STEPS)
    # run_trials is one scan, another program: the same trials to float rounding
    scan_state, scan_trace = jiwoa.run_trials(_opt(name), 5, PROBLEM, num_trials=TRIALS,
                                              compile="fast")
    np.testing.assert_allclose(trace.curve, scan_trace.curve, rtol=1e-6)
    np.testing.assert_array_equal(state.num_evals, scan_state.num_evals)
    if name == "iwoa":
        assert trace.info.gamma.shape == (TRIALS, STEPS)


@settings(max_examples=10)
@given(st.floats(0.05, 0.95))
def test_a_trial_stops_at_the_first_step_its_best_reaches_the_target(q):
    _, ref_curve = full()
    target = float(np.quantile(ref_curve, q))
    state, trace, stop = until(StopRules(target=target))
    _check_frozen(state, trace, stop)
    for i in range(TRIALS):
        hits = np.flatnonzero(ref_curve[i] <= target)
        if hits.size:
            assert STOP_REASONS[stop.reason[i]] == "target" and stop.step[i] == hits[0]
            assert stop.evals[i] == POP * (1 + hits[0])
        else:
            assert stop.reason[i] == 0 and stop.step[i] == STEPS


@settings(max_examples=6)
@given(st.integers(POP, POP * (STEPS + 3)))
def test_max_evals_is_a_hard_budget(budget):
    state, trace, stop = until(StopRules(max_evals=budget))
    _check_frozen(state, trace, stop)
    assert np.all(state.num_evals <= budget)
    steps = min(STEPS, (budget - POP) // POP)
    assert np.all(stop.step == steps)
    assert all(STOP_REASONS[r] == ("num_steps" if steps == STEPS else "max_evals")
               for r in stop.reason)


@settings(max_examples=6)
@given(st.integers(1, 6), st.sampled_from([0.0, 1e-3, 0.1]))
def test_stall_stops_after_k_steps_without_an_improvement_above_tol(k, tol):
    _, ref_curve = full()
    state, trace, stop = until(StopRules(stall=(k, tol)))
    _check_frozen(state, trace, stop)
    for i in range(TRIALS):
        ref, since, expect = ref_curve[i, 0], 0, STEPS
        for t in range(1, STEPS + 1):
            if ref - ref_curve[i, t] > tol:
                ref, since = ref_curve[i, t], t
            elif t - since >= k:
                expect = t
                break
        assert stop.step[i] == expect
        assert STOP_REASONS[stop.reason[i]] == ("stall" if expect < STEPS or
                                                STEPS - since >= k else "num_steps")


def test_max_time_and_callback_stop_the_whole_batch_between_chunks():
    state, trace, stop = until(StopRules(max_time=1e-9))
    assert all(STOP_REASONS[r] == "max_time" for r in stop.reason)
    assert np.all(stop.step == 5)                     # after the first chunk
    _check_frozen(state, trace, stop)
    seen = []

    def callback(step, best):
        seen.append((step, best.shape))
        return step >= 10

    state, trace, stop = until(callback=callback)
    assert seen == [(5, (TRIALS,)), (10, (TRIALS,))]
    assert all(STOP_REASONS[r] == "callback" for r in stop.reason) and np.all(stop.step == 10)
    assert np.isnan(trace.info.gamma[:, 10:]).all() and np.isfinite(trace.info.gamma[:, :10]).all()


def test_progress_bar(capsys):
    until(progress=True)
    err = capsys.readouterr().err
    assert "iwoa [" in err and f"{STEPS}/{STEPS} steps" in err and "best" in err


@pytest.mark.parametrize("kwargs,match", [
    (dict(target=float("nan")), "target must be a number"),
    (dict(target="low"), "target must be a number"),
    (dict(max_evals=0), r"max_evals must be an integer >= 1"),
    (dict(max_evals=3), r"max_evals must be >= the 8 evaluations"),
    (dict(max_time=-1.0), r"max_time must be.*\(0, inf\)"),
    (dict(stall=(0, 0.1)), r"stall must be \(steps, tol\)"),
    (dict(stall=(5, -1.0)), r"stall must be"),
    (dict(stall=5), r"stall must be"),
    (dict(progress="yes"), "progress must be True or False"),
])
def test_bad_rules_raise_before_compiling(kwargs, match):
    before = compilation.compile_count()
    with pytest.raises(ValueError, match=match):
        jiwoa.minimize(PROBLEM.fitness, [(-5.0, 5.0)] * 3, population_size=POP,
                       num_steps=STEPS, **kwargs)
    with pytest.raises(TypeError, match="callback must be callable"):
        jiwoa.minimize(PROBLEM.fitness, [(-5.0, 5.0)] * 3, callback=3)
    assert compilation.compile_count() == before


def test_minimize_result_view_and_plot():
    _, ref_curve = full()
    target = float(np.median(ref_curve[:, -1]))
    res = jiwoa.minimize(PROBLEM.fitness, [(-5.0, 5.0)] * 3, population_size=POP,
                         num_steps=STEPS, num_trials=TRIALS, seed=5, compile="fast",
                         target=target)
    best = int(np.argmin(res.best_fitness))
    assert res.fun == float(res.best_fitness[best]) and res.x.shape == (3,)
    np.testing.assert_array_equal(res.x, res.best_position[best])
    assert res.nfev == int(res.num_evals[best]) and res.nit == int(res.stop_step[best])
    assert res.success and "target" in res.message and f"after {res.nit} steps" in res.message
    assert res.curve.shape == (TRIALS, STEPS + 1) and len(res.messages) == TRIALS
    unreachable = jiwoa.minimize(PROBLEM.fitness, [(-5.0, 5.0)] * 3, population_size=POP,
                                 num_steps=STEPS, seed=5, compile="fast", target=-1.0,
                                 stall=(3, 0.0))
    assert not unreachable.success and unreachable.stop_reason in ("stall", "num_steps")
    ax = res.plot()
    assert len(ax.lines) == 1 and ax.get_yscale() == "log" and ax.collections  # band drawn
    plain = jiwoa.minimize(PROBLEM.fitness, [(-5.0, 5.0)] * 3, population_size=POP,
                           num_steps=STEPS, seed=5, compile="fast")
    assert plain.nit == STEPS and plain.success and plain.message.startswith("num_steps")
    assert plain.plot(ax=ax) is ax


def test_host_objective_with_a_target_stops_calling_the_host():
    calls = []

    def sphere(X):
        calls.append(X.shape[0])
        return np.sum(X * X, axis=1)

    res = jiwoa.minimize(sphere, [(-5.0, 5.0)] * 3, population_size=POP, num_steps=400,
                         num_trials=2, seed=1, compile="fast", target=1e-3)
    assert res.objective == "numpy" and set(res.stop_reason) == {"target"}
    assert len(calls) - 4 < 400           # probes aside, far fewer calls than steps
    assert np.all(res.best_fitness <= 1e-3)


# ---------------------------------------------------------------------------------------------
# the same rules in experiment files


def test_experiment_files_take_a_stop_table(tmp_path):
    from jiwoa.experiments.bench import run_experiment
    from jiwoa.experiments.config import ConfigError, load_config, parse_config

    shipped = load_config("configs/evals_to_target.toml")
    assert shipped.stop_rules() == StopRules(target=1e-8, stall=(200, 0.0))
    base = {"functions": ["F1", "F7"], "algorithms": ["woa", "pso"], "num_trials": 3,
            "num_steps": 30, "population_size": 8, "dtype": "float32", "compile": "fast"}
    plain = parse_config(dict(base))
    assert "stop" not in plain.resolved()          # older result folders keep their key
    for bad, match in [({"max_time": 5.0}, "max_time.*machine's speed"),
                       ({"target": 1.0}, "unknown key 'target'"),
                       ({"stall": [0, 1.0]}, r"stall.*\[steps, tol\]"),
                       ({"max_evals": 4}, "max_evals.*initial population"),
                       ({"target_error": -1.0}, "target_error.*>= 0")]:
        with pytest.raises(ConfigError, match=match):
            parse_config(dict(base, stop=bad))
    config = parse_config(dict(base, stop={"target_error": 1e-2, "max_evals": 200}))
    assert config.fingerprint() != plain.fingerprint()
    report = run_experiment(config, tmp_path / "out")
    text = report.read_text()
    assert "## Stopping rules" in text and "at most 0.01" in text
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    cells = [c for c in results["cells"] if "stop" in c]
    assert len(cells) == 4
    for cell in cells:
        stop = cell["stop"]
        assert max(stop["evals"]) <= 200
        for reason, value in zip(stop["reason"], cell["final"]):
            assert (reason == "target") == (value - (cell["optimum"] or 0.0) <= 1e-2)
    # resumed: the cells come back with their stops
    again = run_experiment(config, tmp_path / "out")
    assert again.read_text().count("## Stopping rules") == 1
