"""Host-side statistics: exact moment merging, EDBI, convergence iteration, rank-sum signs."""

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jiwoa
from jiwoa import analysis, report
from jiwoa.ops.population import MoveStats, move_stats


@given(seed=st.integers(0, 2**31 - 1), groups=st.sampled_from([3, 7]))
def test_merge_moments_equals_direct_variance(seed, groups):
    rng = np.random.default_rng(seed)
    chunks = [rng.normal(size=rng.integers(0, 6)) for _ in range(groups)]
    chunks[0] = rng.normal(size=3)
    count = np.array([c.size for c in chunks])
    mean = np.array([c.mean() if c.size else 0.0 for c in chunks])
    m2 = np.array([((c - c.mean()) ** 2).sum() if c.size else 0.0 for c in chunks])
    n, mu, M2 = analysis.merge_moments(count, mean, m2)
    allv = np.concatenate(chunks)
    assert n == allv.size
    np.testing.assert_allclose(mu, allv.mean(), rtol=1e-12)
    np.testing.assert_allclose(M2, ((allv - allv.mean()) ** 2).sum(), rtol=1e-10, atol=1e-12)


def test_edbi_from_recorded_move_stats_equals_direct_computation():
    """EDBI = var(exploration step sizes over the run) / mean(exploitation step sizes)."""
    rng = np.random.default_rng(0)
    lower, upper = np.full(3, -2.0), np.full(3, 2.0)
    steps = []
    sizes_e, sizes_x = [], []
    for _ in range(6):
        old, new = rng.uniform(-2, 2, (10, 3)), rng.uniform(-2, 2, (10, 3))
        explore = rng.uniform(size=10) < 0.4
        steps.append(move_stats(old, new, explore, lower, upper))
        s = np.linalg.norm(new - old, axis=1) / np.linalg.norm(upper - lower)
        sizes_e += list(s[explore])
        sizes_x += list(s[~explore])
    stacked = MoveStats(*(np.asarray([getattr(s, f) for s in steps])[None] for f in MoveStats._fields))
    got = analysis.edbi(stacked)[0]
    want = np.var(sizes_e, ddof=1) / np.mean(sizes_x)
    np.testing.assert_allclose(got, want, rtol=1e-5)


def test_edbi_is_nan_without_exploration():
    z = np.zeros((1, 4))
    stats = MoveStats(z, z, z, np.full((1, 4), 5.0), np.full((1, 4), 0.1), z)
    assert np.isnan(analysis.edbi(stats)[0])


def test_convergence_iteration():
    curve = np.array([100.0, 50.0, 10.0, 1.0, 0.1, 0.05, 0.05])
    # threshold: 1e-3 * (100 - 0.05) ~ 0.1; first t with curve - 0.05 <= 0.0999 is t = 4
    assert analysis.convergence_iteration(curve) == 4
    flat = np.full(5, 3.0)
    assert analysis.convergence_iteration(flat) == 0
    late = np.array([9.0, 9.0, 9.0, 9.0, 9.0, 9.0, 1.0])  # improves only in the last step
    assert list(analysis.convergence_iteration(np.stack([curve, late]))) == [4, 6]


def test_convergence_iteration_of_real_runs_is_within_range():
    opt = jiwoa.algorithms.get("iwoa").make(10, 30)
    _, trace = jiwoa.run_trials(opt, 0, jiwoa.problems.get("F8"), num_trials=4)
    it = analysis.convergence_iteration(np.asarray(trace.curve))
    assert it.shape == (4,) and np.all((it >= 0) & (it <= 30))


def test_rank_sum_signs():
    rng = np.random.default_rng(1)
    good, bad = rng.normal(0, 1, 30), rng.normal(5, 1, 30)
    assert analysis.rank_sum(good, bad)[1] == "+"
    assert analysis.rank_sum(bad, good)[1] == "-"
    p, sign = analysis.rank_sum(good, good + 1e-9 * rng.normal(size=30))
    assert sign == "=" and p > 0.05
    assert analysis.rank_sum(np.zeros(5), np.zeros(5)) == (1.0, "=")


def test_summary():
    s = analysis.summary([3.0, 1.0, 2.0])
    assert s == {"best": 1.0, "mean": 2.0, "std": 1.0, "median": 2.0, "worst": 3.0}
    with pytest.raises(ValueError):
        analysis.summary([])


def test_atomic_json_writes_null_for_nan_and_leaves_no_temp_files(tmp_path):
    path = report.atomic_write_json(tmp_path / "a.json", {"x": np.float32(1.5), "y": np.nan,
                                                          "z": np.arange(3)})
    assert json.loads(path.read_text()) == {"x": 1.5, "y": None, "z": [0, 1, 2]}
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_paper_flags_catch_impossible_values():
    from jiwoa.experiments.tables import paper_flags

    tables = report.load_paper_tables()["table_4_2_algorithms"]
    assert any("below the optimum" in f for f in paper_flags("F1", tables["F1"]["PSO"]))
    assert any("below the best" in f for f in paper_flags("F3", tables["F3"]["IWOA"]))
    assert paper_flags("F8", tables["F8"]["IWOA"]) == []  # -3.863 is f* rounded
    assert paper_flags("F1", tables["F1"]["IWOA"]) == []


def test_weight_table_reports_ties_as_ties():
    from jiwoa.experiments.study import Cell
    from jiwoa.experiments.tables import weight_table

    def cell(label, err):
        final = np.array(err, dtype=float)
        return Cell(label, "F4", 0.0, final, np.stack([final + 1, final]).T, np.array([1, 1]),
                    np.array([0.5, 0.5]), 0.0, 0.0)

    cells = {(l, "F4"): cell(l, [0.0, 0.0]) for l in ("fixed", "linear", "adaptive")}
    text = "\n".join(weight_table(cells, ("F4",), ["fixed", "linear", "adaptive"],
                                  {"multimodal": {}}))
    assert "fixed = linear = adaptive | tied" in text
    cells[("fixed", "F4")] = cell("fixed", [1.0, 2.0])
    text = "\n".join(weight_table(cells, ("F4",), ["fixed", "linear", "adaptive"], {}))
    assert "| multimodal | best | linear = adaptive < fixed | tied |" in text


def test_paper_flags_use_the_std_bound_on_mean_minus_best():
    """max(mean - x_i) <= std (n - 1) / sqrt(n) (ddof = 1): the F9 IWOA cell of Table 4.2
    (best -10.15, mean -9.099, std 5.06e-3 over 50 trials) cannot be true."""
    from jiwoa.experiments.tables import paper_flags

    tables = report.load_paper_tables()["table_4_2_algorithms"]
    assert any("exceeds std (n - 1) / sqrt(n)" in f for f in paper_flags("F9", tables["F9"]["IWOA"]))
    # the bound is attained by one low value and n - 1 equal ones: not flagged there
    x = np.full(50, 3.0)
    x[0] = 1.0
    cell = {"best": float(x.min()), "mean": float(x.mean()), "std": float(x.std(ddof=1))}
    assert paper_flags("F1", cell) == []
    assert paper_flags("F1", dict(cell, mean=cell["mean"] * 1.05))   # a little beyond: flagged
