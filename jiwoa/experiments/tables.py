"""Markdown sections shared by `jiwoa bench` and `jiwoa reproduce`: measured cells beside the
paper's, the paper's claims checked, and paper values that cannot be true."""

from __future__ import annotations

import numpy as np

from jiwoa import algorithms, problems, report

__all__ = ["paper_flags", "function_tables", "weight_table", "PAPER_ROUNDING"]

# the paper prints 4 significant digits: allow that much rounding
PAPER_ROUNDING = 5e-4


def paper_flags(problem_name: str, cell: dict, num_trials: int = 50) -> list[str]:
    """Reasons why a paper cell (best/mean/std over ``num_trials`` trials; the paper ran 50)
    cannot be true for this function.

    Besides the optimum and order checks: the best of n values is at most
    ``std (n - 1) / sqrt(n)`` below their mean (std with ddof = 1; the bound is reached when
    one value is low and the other n - 1 are equal), so ``mean - best`` beyond that (with the
    printed rounding allowed) is impossible."""
    f_star = problems.get(problem_name).optimum
    tol = PAPER_ROUNDING * max(1.0, abs(f_star))
    flags = []
    best, mean, std = cell.get("best"), cell.get("mean"), cell.get("std")
    if mean is not None and mean < f_star - tol:
        flags.append(f"mean {report.fmt(mean)} below the optimum {f_star:.6g}")
    if best is not None and best < f_star - tol:
        flags.append(f"best {report.fmt(best)} below the optimum {f_star:.6g}")
    if best is not None and mean is not None and mean < best - PAPER_ROUNDING * abs(best):
        flags.append(f"mean {report.fmt(mean)} below the best {report.fmt(best)}")
    if std is not None and std < 0:
        flags.append("negative standard deviation")
    if std is not None and best is not None and mean is not None and std == 0 and mean != best:
        flags.append("zero std with mean != best")
    elif std is not None and best is not None and mean is not None and std > 0:
        n = int(num_trials)
        bound = (std * (n - 1) / np.sqrt(n) * (1 + PAPER_ROUNDING)
                 + PAPER_ROUNDING * (abs(mean) + abs(best)))
        if mean - best > bound:
            flags.append(f"mean - best = {report.fmt(mean - best)} exceeds std (n - 1) / sqrt(n)"
                         f" = {report.fmt(std * (n - 1) / np.sqrt(n))} for n = {n} trials")
    return flags


def function_tables(config, cells, stats, paper42, algo_of) -> list[str]:
    """One table per function: every arm's measured statistics beside the paper's."""
    labels = [a.label for a in config.arms]
    ref = config.reference
    lines = ["## Results per function", "",
             "Final best-so-far values over trials (std with ddof = 1). "
             + (f"Wilcoxon rank-sum test of {ref} against each algorithm (two-sided, alpha = "
                "0.05): + = " + ref + " significantly better, - = worse, = = no significant "
                "difference. " if ref else "")
             + ("The paper (section 4.2) claims IWOA beats every algorithm on every function: "
                "'claim reproduced' says whether the test agrees. Paper values that cannot be "
                "true are flagged." if paper42 else ""), ""]
    claims = []
    for f in config.functions:
        header = ["algorithm", "best", "mean", "std", "median", "worst"]
        if paper42:
            header += ["paper best", "paper mean", "paper std"]
        if ref:
            header += [f"vs {ref}: p", "sign"]
        if paper42 and ref:
            header += ["claim reproduced"]
        if paper42:
            header += ["paper flags"]
        rows = []
        for label in labels:
            s = stats[(label, f)]["summary"]
            row = [label] + [report.fmt(s[k]) for k in ("best", "mean", "std", "median", "worst")]
            pv = {}
            if paper42:
                pv = paper42.get(f, {}).get(algorithms.label(algo_of[label]), {})
                row += [report.fmt(pv.get(k)) for k in ("best", "mean", "std")]
            if ref:
                if label == ref:
                    row += ["", ""]
                else:
                    row += [f"{stats[(label, f)]['rank_sum_p']:.3g}",
                            stats[(label, f)]["rank_sum_sign"]]
            if paper42 and ref:
                if label == ref:
                    row.append("")
                else:
                    ok = stats[(label, f)]["rank_sum_sign"] == "+"
                    claims.append(ok)
                    row.append("yes" if ok else "no")
            if paper42:
                row.append("; ".join(paper_flags(f, pv)) if pv else "")
            rows.append(row)
        lines += [f"### {f}", "", report.markdown_table(header, rows), ""]
    if claims:
        lines += [f"The paper's claim (IWOA better) is reproduced in {sum(claims)} of "
                  f"{len(claims)} (function, algorithm) comparisons.", ""]
    return lines


def _plain(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def weight_table(cells, functions, labels, paper41) -> list[str]:
    """Table 4.1: per function group, best error / std / convergence iterations / EDBI."""
    lines = ["## Table 4.1: inertia-weight strategies", "",
             "Per function: best = lowest final error f - f* over trials, std = its standard "
             "deviation, convergence iterations and EDBI = medians over trials. Per group: the "
             "mean of its functions' values (the paper does not say how it aggregates).", ""]
    header = ["group", "strategy", "best", "best (paper)", "std", "std (paper)", "conv. iter.",
              "conv. iter. (paper)", "EDBI", "EDBI (paper)"]
    rows, ordering = [], []
    for group, members in problems.GROUPS.items():
        members = [m for m in members if m in functions]
        if not members:
            continue
        values = {}
        for label in labels:
            cs = [cells[(label, m)] for m in members]
            edbis = [np.nanmedian(c.edbi) if c.edbi is not None and np.any(np.isfinite(c.edbi))
                     else np.nan for c in cs]
            values[label] = {
                "best": float(np.mean([np.min(c.error) for c in cs])),
                "std": float(np.mean([np.std(c.error, ddof=1) for c in cs])),
                "convergence": float(np.mean([np.median(c.convergence) for c in cs])),
                "edbi": float(np.nanmean(edbis)) if np.any(np.isfinite(edbis)) else float("nan"),
            }
            pv = paper41.get(group, {}).get(label, {})
            v = values[label]
            rows.append([group if label == labels[0] else "", label, report.fmt(v["best"]),
                         report.fmt(pv.get("best")), report.fmt(v["std"]),
                         report.fmt(pv.get("std")), f"{v['convergence']:.0f}",
                         _plain(pv.get("convergence_iterations"), ".0f"),
                         f"{v['edbi']:.3g}", _plain(pv.get("edbi"), ".2f")])
        if "adaptive" in values:
            for metric, key in (("best", "best"), ("EDBI", "edbi")):
                order = sorted(values, key=lambda k: values[k][key])
                text = order[0]
                for prev, cur in zip(order, order[1:]):
                    text += (" = " if values[cur][key] == values[prev][key] else " < ") + cur
                lowest = values[order[0]][key]
                tied = [k for k in order if values[k][key] == lowest]
                verdict = ("no" if "adaptive" not in tied else
                           "yes" if len(tied) == 1 else "tied")
                ordering.append([group, metric, text, verdict])
    lines.append(report.markdown_table(header, rows))
    if ordering:
        lines += ["", "The paper claims that the adaptive weight gives the lowest best error and "
                  "the lowest EDBI in every group:", ""]
        lines.append(report.markdown_table(["group", "metric", "measured order (low to high)",
                                            "adaptive lowest"], ordering))
    lines.append("")
    return lines
