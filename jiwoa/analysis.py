"""Host-side statistics of finished runs (NumPy / scipy.stats; never jitted).

Definitions (section 4, and jiwoa's readings where the paper is silent):

* **summary**: best (minimum), mean, standard deviation (sample, ddof = 1), median and worst
  (maximum) of the final best-so-far values over trials.
* **convergence iteration** (4.1): the first step t (0 = the initial population) with
  best(t) - best(T) <= 1e-3 (best(0) - best(T)).
* **EDBI** (4.1): variance of the normalised step sizes of exploration moves over a run divided
  by the mean step size of exploitation moves; per-step statistics are merged exactly with
  Chan et al.'s parallel formula. NaN when a run had fewer than two exploration moves or no
  exploitation move.
* **rank-sum test**: two-sided Wilcoxon rank-sum (Mann-Whitney U) of final values; "+" when
  the first sample is significantly better (lower), "-" when significantly worse, "=" otherwise
  (alpha = 0.05 by default).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import stats

__all__ = ["summary", "convergence_iteration", "edbi", "rank_sum", "curve_quantiles",
           "merge_moments", "friedman", "success"]


def summary(values: Any) -> dict[str, float]:
    """best / mean / std (ddof = 1) / median / worst of a 1-D sample (NaN-free by design)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        raise ValueError("summary of an empty sample")
    return {
        "best": float(np.min(v)),
        "mean": float(np.mean(v)),
        "std": float(np.std(v, ddof=1)) if v.size > 1 else 0.0,
        "median": float(np.median(v)),
        "worst": float(np.max(v)),
    }


def convergence_iteration(curves: Any, rel: float = 1e-3) -> np.ndarray:
    """First t with best(t) - best(T) <= rel (best(0) - best(T)), per trial.

    Args:
      curves: ``[num_trials, num_steps + 1]`` (or one curve) of best-so-far values.
    Returns:
      int array ``[num_trials]`` (or a scalar for one curve).
    """
    c = np.asarray(curves, dtype=np.float64)
    single = c.ndim == 1
    c = np.atleast_2d(c)
    final = c[:, -1:]
    threshold = rel * (c[:, :1] - final)
    reached = (c - final) <= threshold
    out = np.argmax(reached, axis=1)  # reached is True at t = T at the latest
    return out[0] if single else out


def merge_moments(count: np.ndarray, mean: np.ndarray, m2: np.ndarray, axis: int = -1):
    """Merge per-group (count, mean, M2) along ``axis`` exactly (Chan, Golub & LeVeque 1979)."""
    count = np.asarray(count, dtype=np.float64)
    mean = np.asarray(mean, dtype=np.float64)
    m2 = np.asarray(m2, dtype=np.float64)
    total = np.sum(count, axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        grand = np.sum(count * mean, axis=axis) / total
        dev = mean - np.expand_dims(grand, axis)
        m2_total = np.sum(m2 + count * dev**2, axis=axis)
    return total, grand, m2_total


def edbi(moves: Any) -> np.ndarray:
    """EDBI per trial from a trace's ``MoveStats`` (leaves ``[num_trials, num_steps]``)."""
    n_e, mean_e, m2_e = merge_moments(moves.explore_count, moves.explore_mean, moves.explore_m2)
    n_x, mean_x, _ = merge_moments(moves.exploit_count, moves.exploit_mean, moves.exploit_m2)
    with np.errstate(invalid="ignore", divide="ignore"):
        var_e = np.where(n_e > 1, m2_e / np.maximum(n_e - 1, 1), np.nan)
        out = np.where((n_x > 0) & (mean_x > 0), var_e / mean_x, np.nan)
    return out


def rank_sum(a: Any, b: Any, alpha: float = 0.05) -> tuple[float, str]:
    """Two-sided Wilcoxon rank-sum test of ``a`` against ``b``: ``(p_value, "+"|"="|"-")``."""
    a = np.asarray(a, dtype=np.float64).ravel()
    b = np.asarray(b, dtype=np.float64).ravel()
    if np.all(a == a[0]) and np.all(b == a[0]):
        return 1.0, "="
    p = float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)
    if p >= alpha:
        return p, "="
    return p, "+" if np.median(a) < np.median(b) or (
        np.median(a) == np.median(b) and np.mean(a) < np.mean(b)) else "-"


def curve_quantiles(curves: Any, qs=(0.25, 0.5, 0.75)) -> np.ndarray:
    """Quantiles over trials of ``[num_trials, num_steps + 1]`` curves: ``[len(qs), num_steps + 1]``."""
    return np.quantile(np.asarray(curves, dtype=np.float64), qs, axis=0)


def friedman(table: Any) -> dict:
    """Friedman test over functions (rows, blocks) and algorithms (columns, treatments).

    Args:
      table: ``[num_functions, num_algorithms]`` of a per-cell statistic (lower is better),
        e.g. the mean final value.
    Returns:
      ``{"mean_ranks": [num_algorithms], "statistic": float, "p_value": float}``; ranks are
      1 = best within each function, ties averaged. The test needs >= 3 algorithms and >= 2
      functions; otherwise statistic and p_value are NaN.
    """
    t = np.asarray(table, dtype=np.float64)
    ranks = np.vstack([stats.rankdata(row) for row in t])
    out = {"mean_ranks": ranks.mean(axis=0), "statistic": float("nan"), "p_value": float("nan")}
    if t.shape[1] >= 3 and t.shape[0] >= 2:
        if np.all(ranks == ranks[:, :1]):  # every function ties every algorithm
            out["statistic"], out["p_value"] = 0.0, 1.0
        else:
            res = stats.friedmanchisquare(*t.T)
            out["statistic"], out["p_value"] = float(res.statistic), float(res.pvalue)
    return out


def success(curves: Any, optimum: float, threshold: float, evals_per_step: int) -> dict:
    """Success rate (final error <= threshold) and mean evaluations to first reach it.

    ``curves[:, t]`` is the best-so-far after ``evals_per_step * (t + 1)`` evaluations (t = 0
    is the initial population). The mean is over successful trials (NaN when none).
    """
    err = np.asarray(curves, dtype=np.float64) - optimum
    hit = err <= threshold
    ok = hit[:, -1]
    first = np.argmax(hit, axis=1)
    evals = evals_per_step * (first + 1)
    return {"rate": float(ok.mean()),
            "mean_evals": float(evals[ok].mean()) if ok.any() else float("nan")}
