"""Experiment runners: a vmapped parameter sweep equals separate runs; study cells are paired."""

import numpy as np
import pytest

import jiwoa
from jiwoa.experiments import Arm, run_cell, sweep_param, sweep_params


def test_sweep_rows_equal_separate_runs():
    values = [0.0, 0.35, 1.0]
    swept = sweep_param(Arm("IWOA", "iwoa"), "F8", "p_alpha", values, num_trials=4,
                        num_steps=25, population_size=8, seed=9)
    assert swept.shape == (3, 4)
    opt = jiwoa.algorithms.get("iwoa").make(8, 25)
    for row, value in zip(swept, values):
        params = jiwoa.algorithms.get("iwoa").params(p_alpha=value)
        state, _ = jiwoa.run_trials(opt, 9, jiwoa.problems.get("F8"), params, num_trials=4)
        np.testing.assert_allclose(row, np.asarray(state.best_fitness), rtol=1e-5)
    assert not np.allclose(swept[0], swept[2])  # P_alpha changes the search


def test_sweep_of_several_functions_in_one_call_equals_one_per_function():
    values = [0.0, 1.0]
    names = ("F8", "F1", "F9", "F2")      # 2-D, two 30-D (stacked), 4-D
    many = sweep_params(Arm("IWOA", "iwoa", {"diagnostics": False}), names, "p_alpha", values,
                        num_trials=3, num_steps=12, population_size=6, seed=4)
    assert set(many) == set(names)
    for name in names:
        one = sweep_param(Arm("IWOA", "iwoa", {"diagnostics": False}), name, "p_alpha", values,
                          num_trials=3, num_steps=12, population_size=6, seed=4)
        assert many[name].shape == (2, 3)
        np.testing.assert_allclose(many[name], one, rtol=1e-5)
    with pytest.raises(ValueError, match=r"p_alpha must be in \[0, 1\]"):
        sweep_params(Arm("IWOA", "iwoa"), names, "p_alpha", [1.5], num_trials=2, num_steps=5,
                     population_size=4)


def test_sweep_validates_values_before_compiling():
    with pytest.raises(ValueError, match=r"p_alpha must be in \[0, 1\]"):
        sweep_param(Arm("IWOA", "iwoa"), "F8", "p_alpha", [0.5, 2.0], num_trials=2,
                    num_steps=5, population_size=4)
    with pytest.raises(ValueError, match="unknown parameter 'q'"):
        sweep_param(Arm("IWOA", "iwoa"), "F8", "q", [0.5], num_trials=2, num_steps=5,
                    population_size=4)


def test_run_cell_records_what_the_tables_need():
    cell = run_cell(Arm("WOA", "woa"), "F7", num_trials=5, num_steps=30, population_size=10,
                    seed=1)
    assert cell.final.shape == (5,) and cell.curves.shape == (5, 31)
    np.testing.assert_allclose(cell.curves[:, -1], cell.final)
    assert np.all(cell.error >= -1e-6)  # F7's f* is the true minimum
    assert cell.edbi.shape == (5,) and cell.convergence.shape == (5,)
    assert cell.compile_s > 0 and cell.run_s > 0
    js = cell.to_json()
    assert len(js["error_curve_quartiles"]["median"]) == 31
    assert js["summary"]["best"] == pytest.approx(cell.final.min())


def test_group_of_problems_equals_separate_cells():
    """problems.stack + vmap over problems gives each function's own results."""
    from jiwoa.experiments import run_group

    kw = dict(num_trials=3, num_steps=20, population_size=8, seed=5)
    cells = run_group(Arm("WOA", "woa"), ("F1", "F4", "F5s"), **kw)
    assert [c.problem for c in cells] == ["F1", "F4", "F5s"]
    for cell in cells:
        alone = run_cell(Arm("WOA", "woa"), cell.problem, **kw)
        np.testing.assert_allclose(cell.final, alone.final, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(cell.curves, alone.curves, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(cell.edbi, alone.edbi, rtol=1e-4)
    with pytest.raises(ValueError, match="one dimension"):
        run_group(Arm("WOA", "woa"), ("F1", "F7"), **kw)


def test_one_program_per_arm_equals_separate_cells():
    from jiwoa.experiments import run_arm

    kw = dict(num_trials=3, num_steps=20, population_size=8, seed=2)
    cells = run_arm(Arm("PSO", "pso"), ("F7", "F1", "F8", "F2"), **kw)
    assert [c.problem for c in cells] == ["F7", "F1", "F8", "F2"]
    for cell in cells:
        alone = run_cell(Arm("PSO", "pso"), cell.problem, **kw)
        np.testing.assert_allclose(cell.final, alone.final, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(cell.curves, alone.curves, rtol=1e-5, atol=1e-6)
