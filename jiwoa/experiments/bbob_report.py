"""A BBOB study run and written (:func:`run_bbob`, what `jiwoa bench` does with a ``suite =
"bbob"`` file): REPORT.md, results.json, table.csv and one ECDF figure per dimension, from the
results of :mod:`jiwoa.experiments.bbob_study`."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Callable

import jax
import numpy as np

from jiwoa import algorithms, analysis, compilation, pipeline, plotting, report
from jiwoa.experiments.bbob_config import BbobConfig
from jiwoa.experiments.bbob_study import (ECDF_POINTS, TARGETS, ArmResult, ecdf, ert,
                                          run_jobs, sign_test)
from jiwoa.problems import bbob

__all__ = ["run_bbob", "write_outputs", "summary_rows", "verdict"]

TABLE_TARGETS = (1e1, 1e-1, 1e-2, 1e-3, 1e-5, 1e-8)   # table.csv's ERT targets


def run_bbob(config: BbobConfig, out: str | Path, *, force: bool = False,
             progress: Callable[[str, bool], None] | None = None) -> Path:
    """Run (or resume) a BBOB study and write its outputs into ``out``; return REPORT.md's
    path. A float64 study runs inside ``jax.enable_x64(True)``."""
    with jax.enable_x64(config.dtype == "float64" or bool(jax.config.jax_enable_x64)):
        try:
            results, elapsed, resumed = run_jobs(config, out, force=force, progress=progress)
        except BaseException:   # a failed or interrupted study leaves nothing compiling
            pipeline.cancel()
            raise
        return write_outputs(config, Path(out), results, elapsed, resumed)


def _target_index(target: float) -> int:
    return int(np.argmin(np.abs(np.log10(TARGETS) - np.log10(target))))


def _groups(config: BbobConfig) -> dict[str, list[int]]:
    """The BBOB groups present in the study: ``{group: [positions in config.functions]}``."""
    out: dict[str, list[int]] = {}
    for k, fid in enumerate(config.functions):
        out.setdefault(bbob.group_of(fid), []).append(k)
    return out


def reached(result: ArmResult, target: float) -> float:
    """Fraction of the runs whose final error is at most ``target``."""
    return float(np.mean(result.final_error <= target))


def summary_rows(config: BbobConfig, results: dict, dim: int) -> list[dict]:
    """Per arm in ``dim``: population, steps, fractions of runs at 1e-2 and 1e-8, the ECDF's
    end (fraction of (run, target) pairs within the budget) over all functions and per group."""
    groups = _groups(config)
    rows = []
    for arm in config.arms:
        r = results[(arm.label, dim)]
        end = ecdf(r.runtime, dim, np.array([float(config.budget)]))[0]
        rows.append({"label": arm.label, "population_size": r.population_size,
                     "num_steps": r.num_steps, "evals": r.spent,
                     "reached_1e-2": reached(r, 1e-2), "reached_1e-8": reached(r, 1e-8),
                     "ecdf_end": float(end),
                     "groups": {g: float(ecdf(r.runtime[idx], dim,
                                              np.array([float(config.budget)]))[0])
                                for g, idx in groups.items()},
                     "compile_s": r.compile_s, "run_s": r.run_s})
    return rows


def _ert_cell(value: float, runtime_column: np.ndarray, dim: int) -> str:
    ok = int(np.sum(np.isfinite(runtime_column)))
    n = runtime_column.size
    text = "inf" if not np.isfinite(value) else f"{value / dim:.3g}"
    return f"{text} ({ok}/{n})"


def _ert_table(config: BbobConfig, results: dict, dim: int, target: float) -> list[str]:
    t = _target_index(target)
    rows = []
    for k, fid in enumerate(config.functions):
        row = [f"f{fid} {bbob.FUNCTIONS[fid]}"]
        for arm in config.arms:
            r = results[(arm.label, dim)]
            rt = r.runtime[k].reshape(-1, len(TARGETS))          # [runs, T]
            row.append(_ert_cell(float(ert(rt, r.spent)[t]), rt[:, t], dim))
        rows.append(row)
    return [report.markdown_table(["function", *[a.label for a in config.arms]], rows), ""]


def _tests(config: BbobConfig, results: dict, dim: int) -> tuple[list, dict]:
    """Rank tests of the reference against every other arm in ``dim``."""
    ref = config.reference
    labels = [a.label for a in config.arms]
    medians = np.array([[np.median(results[(l, dim)].final_error[k]) for l in labels]
                        for k in range(len(config.functions))])
    fried = analysis.friedman(medians)
    rows, data = [], {"friedman": {"labels": labels, **fried}, "versus": {}}
    if not ref:
        return rows, data
    mine = results[(ref, dim)].final_error
    for label in labels:
        if label == ref:
            continue
        other = results[(label, dim)].final_error
        signs = [analysis.rank_sum(mine[k].ravel(), other[k].ravel())[1]
                 for k in range(len(config.functions))]
        wins, losses, p = sign_test(mine, other)
        data["versus"][label] = {"better": signs.count("+"), "same": signs.count("="),
                                 "worse": signs.count("-"), "sign_wins": wins,
                                 "sign_losses": losses, "sign_p": p,
                                 "per_function": dict(zip(map(str, config.functions), signs))}
        rows.append([label, signs.count("+"), signs.count("="), signs.count("-"),
                     f"{wins} / {losses}", f"{p:.2g}"])
    return rows, data


def verdict(config: BbobConfig, results: dict, summaries: dict | None = None,
            tests: dict | None = None) -> list[str]:
    """Sentences on the reference arm, from the numbers (no fixed text). ``summaries`` and
    ``tests``: :func:`summary_rows` and the rank tests per dimension, when already computed."""
    ref = config.reference
    if not ref:
        return []
    lines = []
    label = {a.label: _display(a) for a in config.arms}
    for dim in config.dims:
        rows = (summaries or {}).get(dim) or summary_rows(config, results, dim)
        order = sorted(rows, key=lambda r: -r["ecdf_end"])
        rank = [r["label"] for r in order].index(ref) + 1
        mine = next(r for r in rows if r["label"] == ref)
        best = order[0]
        text = (f"**{dim}-D.** {label[ref]} reaches {100 * mine['ecdf_end']:.0f}% of the "
                f"(run, target) pairs within {config.budget}·D evaluations and "
                f"{100 * mine['reached_1e-2']:.0f}% of its runs end within 1e-2 of f_opt: "
                f"rank {rank} of {len(rows)} arms.")
        if best["label"] != ref:
            text += (f" The best arm, {label[best['label']]}, reaches "
                     f"{100 * best['ecdf_end']:.0f}% and {100 * best['reached_1e-2']:.0f}%.")
        groups = mine["groups"]
        strong = [g for g in groups if all(groups[g] >= r["groups"][g] for r in rows)]
        if strong:
            text += f" {label[ref]} is the best arm on the {', '.join(strong)} group(s)."
        data = (tests or {}).get(dim) or _tests(config, results, dim)[1]
        beaten = [l for l, v in data["versus"].items()
                  if v["sign_p"] < 0.05 and v["sign_wins"] > v["sign_losses"]]
        beaten_by = [l for l, v in data["versus"].items()
                     if v["sign_p"] < 0.05 and v["sign_wins"] < v["sign_losses"]]
        if beaten:
            text += (f" It ends lower than {', '.join(label[l] for l in beaten)} in "
                     "significantly more runs than not (sign test, p < 0.05)")
            text += "; " if beaten_by else "."
        if beaten_by:
            text += ((" it" if beaten else " It") + " ends higher than "
                     f"{', '.join(label[l] for l in beaten_by)} in significantly more runs.")
        lines += [text, ""]
    return lines


def write_outputs(config: BbobConfig, out: Path, results: dict, elapsed: float,
                  resumed: int) -> Path:
    env = report.environment()
    labels = [a.label for a in config.arms]
    groups = _groups(config)
    lines = [f"# {config.name}", "", config.description or "", "",
             f"COCO's noiseless BBOB suite (jiwoa.problems.bbob, checked against cocoex): "
             f"functions {_span(config.functions)}, instances {_span(config.instances)} "
             f"({config.runs_per_instance} run{'s' if config.runs_per_instance > 1 else ''} "
             f"each), D = {', '.join(map(str, config.dims))}, box [-5, 5]^D, a budget of "
             f"{config.budget}·D evaluations per run, {config.dtype}, seed {config.seed}. "
             "Every arm runs each dimension as one compiled program; in run r of instance i of "
             "function f every arm gets the same key. This invocation took "
             f"{elapsed:.1f} s" + (f" ({resumed} (arm, dimension) cells loaded from an "
                                   "earlier run)" if resumed else "") + ".", "",
             "Targets are COCO's 51 values of f - f_opt from 1e2 to 1e-8. A run's runtime to a "
             "target is the evaluation count at the end of the first step whose best-so-far is "
             "within it (at most one step later than COCO's exact count). The ECDFs are the "
             "fraction of (run, target) pairs reached within x·D evaluations, every function "
             "weighing the same, without COCO's simulated restarts (so they end at the "
             "budget). ERT is COCO's expected running time: the evaluations of all runs until "
             "each reached the target or the budget, over the number that reached it.", "",
             "Environment: " + ", ".join(f"{k} {v}" for k, v in env.items()), ""]
    summaries = {dim: summary_rows(config, results, dim) for dim in config.dims}
    tested = {dim: _tests(config, results, dim) for dim in config.dims}
    if config.reference:
        lines += ["## Verdict on " + config.reference, ""]
        lines += verdict(config, results, summaries, {d: t[1] for d, t in tested.items()})
    json_dims = {}
    figures = []
    for dim in config.dims:
        rows = summaries[dim]
        lines += [f"## {dim}-D", ""]
        head = ["arm", "population", "steps", "runs <= 1e-2", "runs <= 1e-8",
                "ECDF at budget", *groups]
        table = [[r["label"], r["population_size"], r["num_steps"],
                  f"{100 * r['reached_1e-2']:.0f}%", f"{100 * r['reached_1e-8']:.0f}%",
                  f"{r['ecdf_end']:.3f}", *(f"{r['groups'][g]:.2f}" for g in groups)]
                 for r in sorted(rows, key=lambda r: -r["ecdf_end"])]
        lines += [f"Runs: {len(config.functions)} functions x {config.num_runs}. `runs <= "
                  "1e-2`: the fraction of runs whose final error is at most 1e-2; `ECDF at "
                  "budget`: the fraction of (run, target) pairs reached (all functions, then "
                  "per group). Sorted by the ECDF's end.", "",
                  report.markdown_table(head, table), ""]
        curves = {label: ecdf(results[(label, dim)].runtime, dim) for label in labels}
        panels = {"all functions": curves}
        for g, idx in groups.items():
            panels[f"{g} (f{', f'.join(str(config.functions[k]) for k in idx)})"] = {
                label: ecdf(results[(label, dim)].runtime[idx], dim) for label in labels}
        name = f"ecdf_d{dim:02d}.png"
        plotting.ecdf_figure(out / name, ECDF_POINTS, panels, float(config.budget),
                             f"{config.name}: runtime ECDFs in {dim}-D, 51 targets 1e2..1e-8")
        figures.append(name)
        lines += [f"![ECDFs {dim}-D]({name})", ""]
        for target in (1e-2, 1e-8):
            lines += [f"ERT / D to f - f_opt <= {target:g} (runs that reached it / runs):", ""]
            lines += _ert_table(config, results, dim, target)
        test_rows, tests = tested[dim]
        if test_rows:
            lines += [f"Rank tests of {config.reference} against each arm in {dim}-D: per "
                      "function, the Wilcoxon rank-sum test of the final errors over the runs "
                      f"(+: {config.reference} lower, -: higher, =: p >= 0.05); over all runs, "
                      "the sign test of which ended lower (ties left out).", "",
                      report.markdown_table(["arm", "functions +", "=", "-",
                                             "runs lower / higher", "sign test p"], test_rows),
                      ""]
        fr = tests["friedman"]
        order = np.argsort(fr["mean_ranks"])
        lines += [f"Friedman test over the functions of the median final errors: chi-square "
                  f"{fr['statistic']:.3g}, p = {fr['p_value']:.3g}; mean ranks "
                  + ", ".join(f"{labels[i]} {fr['mean_ranks'][i]:.2f}" for i in order) + ".",
                  ""]
        json_dims[str(dim)] = {"summary": rows, "tests": tests,
                               "ecdf": {"x": ECDF_POINTS, **curves}}
    lines += ["## Timing", "", "Compile and run seconds of each arm's program per dimension "
              f"(compile = \"{config.compile}\").", ""]
    trows = []
    for dim in config.dims:
        for label in labels:
            r = results[(label, dim)]
            trows.append([f"{dim}-D", label, f"{r.compile_s:.2f}", f"{r.run_s:.2f}",
                          f"{1e3 * r.run_s / r.final_error.size:.2f}",
                          f"{compilation.level_name(r.opt_level)} ({r.opt_level})",
                          r.compile_source])
    lines += [report.markdown_table(["D", "arm", "compile s", "run s", "ms per run", "level",
                                     "program"], trows), ""]
    report.atomic_write_text(out / "REPORT.md", "\n".join(lines))

    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["dim", "function", "arm", "target", "ert", "reached", "runs",
                     "median_final_error"])
    for dim in config.dims:
        for label in labels:
            r = results[(label, dim)]
            for k, fid in enumerate(config.functions):
                rt = r.runtime[k].reshape(-1, len(TARGETS))
                e = ert(rt, r.spent)
                for target in TABLE_TARGETS:
                    t = _target_index(target)
                    writer.writerow([dim, fid, label, f"{target:g}", e[t],
                                     int(np.sum(np.isfinite(rt[:, t]))), rt.shape[0],
                                     float(np.median(r.final_error[k]))])
    report.atomic_write_text(out / "table.csv", buf.getvalue())
    report.atomic_write_json(out / "results.json", {
        "config": config.resolved(), "config_file": config.source,
        "fingerprint": config.fingerprint(), "environment": env, "wall_seconds": elapsed,
        "cells_resumed": resumed, "targets": TARGETS, "dims": json_dims, "figures": figures})
    return out / "REPORT.md"


def _display(arm) -> str:
    """An arm's name in sentences: its algorithm's label when the arm is the algorithm at its
    defaults under its name or an alias (``astar`` -> A*), else the arm's own label."""
    named = (not arm.options and algorithms.is_known(arm.label)
             and algorithms.canonical(arm.label) == arm.algorithm)
    return algorithms.label(arm.algorithm) if named else arm.label


def _span(ids) -> str:
    """``1-24`` for a contiguous run, else the list."""
    ids = list(ids)
    if ids == list(range(ids[0], ids[-1] + 1)) and len(ids) > 2:
        return f"{ids[0]}-{ids[-1]}"
    return ", ".join(map(str, ids))
