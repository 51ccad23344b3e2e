"""`jiwoa bench --config FILE --out DIR`: a benchmark experiment, batched, resumable.

Each arm (algorithm with its options) runs ALL its functions and trials as ONE compiled call
(``study.run_arm``: same-dimension functions stacked); its results are written to
``DIR/cells/<arm>.npz`` the moment it finishes, so an interrupted run started again with the
same arguments loads the finished arms and runs only the rest (``--force`` reruns everything). Outputs: ``results.json``,
``table.csv``, ``REPORT.md`` and figures (convergence curves with interquartile bands, box plots
of final errors).
"""

from __future__ import annotations

import csv
import io
import time
from pathlib import Path
from typing import Callable

import jax
import numpy as np

from jiwoa import algorithms, analysis, compilation, pipeline, plotting, problems, report
from jiwoa.experiments import tables
from jiwoa.experiments.cells import cell_path, read_cell, write_cell
from jiwoa.experiments.config import ExperimentConfig
from jiwoa.experiments.families import Family
from jiwoa.experiments.study import Cell, arm_job, arm_level
from jiwoa.stopping import STOP_REASONS

__all__ = ["run_experiment", "prefetch_experiment", "shared_arms"]

# jiwoa algorithm name -> column of the paper's Table 4.2
# the column of an algorithm in the paper's tables is its spec's label (IWOA, A*, ...)


def _save_cells(path: Path, cells: list[Cell], fingerprint: str) -> None:
    """An arm's cells as one result cell (keys as ever: old output folders resume)."""
    arrays = {
        "problems": np.array([c.problem for c in cells]),
        "final": np.stack([c.final for c in cells]),
        "curves": np.stack([c.curves for c in cells]),
        "convergence": np.stack([c.convergence for c in cells]),
        "compile_s": np.array([c.compile_s for c in cells]),
        "run_s": np.array([c.run_s for c in cells]),
    }
    if cells[0].edbi is not None:
        arrays["edbi"] = np.stack([c.edbi for c in cells])
    if cells[0].stop_reason is not None:
        for key in ("stop_reason", "stop_step", "stop_evals"):
            arrays[key] = np.stack([getattr(c, key) for c in cells])
    write_cell(path, arrays, {"fingerprint": fingerprint, "opt_level": cells[0].opt_level,
                              "compile_source": cells[0].compile_source})


def _load_cells(path: Path, label: str, fingerprint: str, level: int) -> list[Cell] | None:
    """The arm's cells of an earlier run, or None: missing, damaged, another config, or
    compiled at another XLA optimisation level than this run would use (never mixed)."""
    z = read_cell(path, fingerprint, level)
    if z is None:
        return None
    try:
        source = str(z["compile_source"])
        edbi = z.get("edbi")
        stops = [z.get(k) for k in ("stop_reason", "stop_step", "stop_evals")]
        return [Cell(arm=label, problem=str(name), optimum=problems.get(str(name)).optimum,
                     final=z["final"][i], curves=z["curves"][i],
                     convergence=z["convergence"][i],
                     edbi=None if edbi is None else edbi[i],
                     compile_s=float(z["compile_s"][i]), run_s=float(z["run_s"][i]),
                     opt_level=level, compile_source=source,
                     **({} if stops[0] is None else {"stop_reason": stops[0][i],
                                                     "stop_step": stops[1][i],
                                                     "stop_evals": stops[2][i]}))
                for i, name in enumerate(z["problems"])]
    except (KeyError, ValueError, IndexError):  # a damaged file is recomputed, never trusted
        return None


def run_experiment(config: ExperimentConfig, out: str | Path, *, force: bool = False,
                   progress: Callable[[str, bool], None] | None = None,
                   layout: tuple[Family, ...] | None = None,
                   shared: bool | None = None) -> Path:
    """Run (or resume) ``config``; write every output into ``out``; return REPORT.md's path.

    A float64 experiment runs inside ``jax.enable_x64(True)``, whatever the process default.
    Every arm that has to run is queued on the background compiler first (:mod:`jiwoa.pipeline`),
    so the next arm's program compiles while the current one runs. ``layout``: the family
    layout of every arm's program (:func:`jiwoa.experiments.study.layout_for`; default that of
    the config's functions); ``shared``: compile every arm's shared form (True), none (False)
    or, by default, those of :func:`shared_arms`. Neither changes the numbers.
    """
    with jax.enable_x64(config.dtype == "float64" or bool(jax.config.jax_enable_x64)):
        try:
            return _run_experiment(config, out, force=force, progress=progress,
                                   layout=layout, shared=shared)
        except BaseException:   # a failed or interrupted study leaves nothing compiling
            pipeline.cancel()
            raise


def prefetch_experiment(config: ExperimentConfig, out: str | Path, *,
                        force: bool = False, layout: tuple[Family, ...] | None = None,
                        shared: bool | None = None) -> None:
    """Queue the programs of every arm of ``config`` that a run into ``out`` would compute (not
    the resumed ones) on the background compiler; validates the arms on the way."""
    with jax.enable_x64(config.dtype == "float64" or bool(jax.config.jax_enable_x64)):
        for _, _, found, job in _arm_plan(config, Path(out), force, layout, shared):
            if found is None:
                job.prefetch()


def shared_arms(config: ExperimentConfig) -> frozenset[str]:
    """Labels of the arms of ``config`` whose algorithm's shared form (variants as data) is
    that of another arm: they compile one program between them."""
    forms: dict = {}
    for arm in config.arms:
        optimizer, params = arm.build(config.population_size, config.num_steps)
        form = algorithms.get(arm.algorithm).shared_form(optimizer, params)[0]
        forms.setdefault(form, []).append(arm.label)
    return frozenset(label for labels in forms.values() if len(labels) > 1 for label in labels)


def _arm_plan(config, out: Path, force: bool, layout=None, shared=None):
    """``[(arm, cell path, resumed cells or None, job)]`` in the config's order: an arm whose
    cells an earlier run left (same fingerprint and level) is resumed, the others get an
    :class:`jiwoa.experiments.study.ArmJob` (validated, nothing compiled)."""
    fingerprint = config.fingerprint()
    together = shared_arms(config) if shared is None else None
    rows = []
    for arm in config.arms:
        path = cell_path(out, arm.label)
        level = arm_level(arm, config.functions, num_trials=config.num_trials,
                          num_steps=config.num_steps, population_size=config.population_size,
                          compile=config.compile, dtype=config.dtype)
        found = None if force else _load_cells(path, arm.label, fingerprint, level)
        job = None if found is not None else arm_job(
            arm, config.functions, num_trials=config.num_trials, num_steps=config.num_steps,
            population_size=config.population_size, seed=config.seed, dtype=config.dtype,
            compile=config.compile, stop=config.stop_rules(), layout=layout,
            shared=bool(shared) if together is None else arm.label in together)
        rows.append((arm, path, found, job))
    return rows


def _run_experiment(config, out, *, force, progress, layout, shared):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fingerprint = config.fingerprint()
    started = time.perf_counter()
    cells: dict[tuple[str, str], Cell] = {}
    resumed = 0
    plan = _arm_plan(config, out, force, layout, shared)
    for _, _, found, job in plan:   # compile ahead: arm k + 1's program while arm k runs
        if found is None:
            job.prefetch()
    for arm, path, found, job in plan:
        if progress is not None:
            progress(arm.label + (" (resumed)" if found is not None else ""), found is not None)
        if found is None:
            found = job.run()
            _save_cells(path, found, fingerprint)
        else:
            resumed += 1
        for cell in found:
            cells[(arm.label, cell.problem)] = cell
    elapsed = time.perf_counter() - started
    _write_outputs(config, out, cells, elapsed, resumed)
    return out / "REPORT.md"


def tuning_section(names) -> list[str]:
    """The report's "How each algorithm was tuned": where each algorithm's defaults come from,
    and every param chosen by measurements on jiwoa's own test functions (from the specs)."""
    specs = {algorithms.canonical(n): algorithms.get(n) for n in names}
    rows = []
    for spec in specs.values():
        tuned = "; ".join(f"`{k}`: {v}" for k, v in spec.tuned.items()) or "none"
        rows.append([spec.label, spec.defaults or "-", tuned])
    lines = ["## How each algorithm was tuned", "",
             "The defaults of every algorithm, and the params chosen on this study's own test "
             "functions. An algorithm with tuned params had an advantage the others did not: "
             "read its lead on those functions with that in mind.", ""]
    return lines + [report.markdown_table(["algorithm", "defaults from", "tuned on F1-F9"],
                                          rows), ""]


def _initial_sentence(config: ExperimentConfig) -> str:
    """What the initial populations of the arms have in common, said truthfully: every
    algorithm draws N uniform points from the trial's key, except the arms whose whale config
    asks for Tent chaotic initialisation (IWOA's default, section 3.1)."""
    tent = []
    for arm in config.arms:
        optimizer, _ = arm.build(config.population_size, config.num_steps)
        if getattr(optimizer.config, "init", "uniform") == "tent":
            tent.append(arm.label)
    if not tent:
        return "so every algorithm starts trial i from the same uniform initial population."
    return ("every algorithm starts trial i from the same uniform initial population, except "
            f"{', '.join(tent)}, which start{'s' if len(tent) == 1 else ''} from a Tent chaotic "
            "population drawn from the same key (section 3.1).")


def _stop_section(config: ExperimentConfig, cells, labels) -> list[str]:
    """The [stop] rules and, per function and arm, how the trials stopped."""
    rules = config.stop_rules()
    if rules is None:
        return []
    said = []
    if rules.target is not None:
        said.append(f"a trial stops once its error f - f* is at most {rules.target:g}")
    if rules.max_evals is not None:
        said.append(f"before a step that would take it past {rules.max_evals} evaluations")
    if rules.stall is not None:
        said.append(f"after {rules.stall[0]} steps without an improvement above "
                    f"{rules.stall[1]:g}")
    lines = ["## Stopping rules", "",
             "The [stop] table of this file: " + "; ".join(said) + ". A stopped trial is frozen "
             "(its final value is its value at the stop). Each cell: the share of trials "
             "stopped by the target and their mean evaluations to it (exact counts, not "
             "inferred from the curve), then the trials stopped by the budget (B) and by "
             "stalling (S).", ""]
    rows = []
    for f in config.functions:
        row = [f]
        for label in labels:
            c = cells[(label, f)]
            to = c.evals_to_target()
            reasons = c.stop_reason if c.stop_reason is not None else np.zeros(0, np.int32)
            budget = int(np.sum(reasons == STOP_REASONS.index("max_evals")))
            stalled = int(np.sum(reasons == STOP_REASONS.index("stall")))
            text = f"{100 * to['rate']:.0f}%" + (f" ({to['mean_evals']:.0f})"
                                                  if np.isfinite(to["mean_evals"]) else "")
            row.append(text + (f", B {budget}" if budget else "") +
                       (f", S {stalled}" if stalled else ""))
        rows.append(row)
    return lines + [report.markdown_table(["function", *labels], rows), ""]


def _summaries(config: ExperimentConfig, cells) -> dict:
    ref = config.reference
    stats = {}
    for (label, name), cell in cells.items():
        s = {"summary": analysis.summary(cell.final),
             "error_summary": analysis.summary(cell.error),
             "success": analysis.success(cell.curves, cell.optimum or 0.0,
                                         config.success_threshold, config.population_size)}
        if ref and label != ref:
            s["rank_sum_p"], s["rank_sum_sign"] = analysis.rank_sum(cells[(ref, name)].final,
                                                                    cell.final)
        stats[(label, name)] = s
    return stats


def _write_outputs(config, out: Path, cells, elapsed: float, resumed: int) -> None:
    labels = [a.label for a in config.arms]
    algo_of = {a.label: a.algorithm for a in config.arms}
    stats = _summaries(config, cells)
    paper = report.load_paper_tables()
    paper42 = paper["table_4_2_algorithms"] if config.paper == "table_4_2" else None

    means = np.array([[stats[(l, f)]["summary"]["mean"] for l in labels]
                      for f in config.functions])
    fried = analysis.friedman(means)
    env = report.environment()

    # ---- figures
    panels = {f: {l: cells[(l, f)].to_json()["error_curve_quartiles"] for l in labels}
              for f in config.functions}
    plotting.convergence_figure(out / "convergence.png", panels,
                                f"{config.name}: median error, IQR band (errors <= 0 at the floor)")
    plotting.box_figure(out / "boxplots.png",
                        {f: {l: cells[(l, f)].error for l in labels} for f in config.functions},
                        f"{config.name}: final errors")
    figures = ["convergence.png", "boxplots.png"]

    # ---- table.csv
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["function", "algorithm", "best", "mean", "std", "median", "worst",
                     "paper_best", "paper_mean", "paper_std", "rank_sum_p_vs_reference",
                     "rank_sum_sign", "success_rate", "mean_evals_to_success",
                     "compile_seconds", "run_seconds"])
    for f in config.functions:
        for l in labels:
            s, c = stats[(l, f)], cells[(l, f)]
            pv = (paper42 or {}).get(f, {}).get(algorithms.label(algo_of[l]), {})
            writer.writerow([f, l, *(s["summary"][k] for k in ("best", "mean", "std", "median",
                                                                 "worst")),
                             pv.get("best", ""), pv.get("mean", ""), pv.get("std", ""),
                             s.get("rank_sum_p", ""), s.get("rank_sum_sign", ""),
                             s["success"]["rate"], s["success"]["mean_evals"],
                             c.compile_s, c.run_s])
    report.atomic_write_text(out / "table.csv", buf.getvalue())

    # ---- REPORT.md
    lines = [f"# {config.name}", "", config.description or "", "",
             f"Settings: {config.num_trials} trials x {config.num_steps} steps, population "
             f"{config.population_size}, {config.dtype}, seed {config.seed}; every algorithm "
             "gets the same evaluation budget (population x (steps + 1)) and, in trial i, the "
             "same key (fold_in(key(seed), i)); " + _initial_sentence(config) + " Each "
             "algorithm runs all its "
             "functions and trials as one compiled program. Compile + run seconds of all groups: "
             f"{sum(c.compile_s + c.run_s for c in cells.values()):.1f} s; this invocation "
             f"took {elapsed:.1f} s"
             + (f" ({resumed} algorithms loaded from an earlier run)" if resumed else "") + ".",
             "", "Environment: " + ", ".join(f"{k} {v}" for k, v in env.items()), ""]
    if any(algorithms.canonical(a) == "lattice" for a in algo_of.values()):
        lines += ["A* has no standard meaning on benchmark functions; jiwoa's `lattice` search "
                  "(alias `astar`, labelled A*) is a best-first search on a lattice over the "
                  "box (open list of fixed capacity, priority f(x), neighbours +-h along each "
                  "axis, h halved when no neighbour improves) with the same evaluation "
                  "budget.", ""]
    lines += tables.function_tables(config, cells, stats, paper42, algo_of)
    lines += tuning_section(algo_of.values())
    lines += ["## Friedman test", "",
              "Mean rank of each algorithm over the functions (rank 1 = lowest mean final value "
              "on a function, ties averaged).", ""]
    order = np.argsort(fried["mean_ranks"])
    lines.append(report.markdown_table(["algorithm", "mean rank"],
                                       [[labels[i], f"{fried['mean_ranks'][i]:.2f}"]
                                        for i in order]))
    lines += ["", f"Friedman chi-square {fried['statistic']:.3g}, p = {fried['p_value']:.3g}.", ""]
    lines += ["## Success rate", "",
              f"Trials whose final error f - f* is at most {config.success_threshold:g}, and the "
              "mean number of evaluations they needed to get there.", ""]
    rows = []
    for f in config.functions:
        row = [f]
        for l in labels:
            su = stats[(l, f)]["success"]
            row.append(f"{100 * su['rate']:.0f}%" + (
                f" ({su['mean_evals']:.0f})" if np.isfinite(su["mean_evals"]) else ""))
        rows.append(row)
    lines.append(report.markdown_table(["function", *labels], rows))
    lines.append("")
    lines += _stop_section(config, cells, labels)
    if config.paper == "table_4_1":
        lines += tables.weight_table(cells, config.functions, labels,
                                     paper["table_4_1_weight_strategies"])
    lines += ["## Timing", "", "Compile and run seconds of each algorithm's program (all its "
              f"functions and trials), compiled with `compile = \"{config.compile}\"`: the XLA "
              "optimisation level (fast = 2, full = 3) and whether the program was compiled or "
              "loaded from the persistent compilation cache.", ""]
    rows = []
    for l in labels:
        cs = [cells[(l, f)] for f in config.functions]
        rows.append([l, f"{sum(c.compile_s for c in cs):.2f}", f"{sum(c.run_s for c in cs):.3f}",
                     f"{1e3 * sum(c.run_s for c in cs) / (config.num_trials * len(cs)):.3f}",
                     f"{compilation.level_name(cs[0].opt_level)} ({cs[0].opt_level})",
                     cs[0].compile_source])
    lines.append(report.markdown_table(["algorithm", "compile s", "run s",
                                        "ms per trial and function", "level", "program"], rows))
    lines += ["", "![convergence](convergence.png)", "", "![box plots](boxplots.png)", ""]
    report.atomic_write_text(out / "REPORT.md", "\n".join(lines))

    results = {
        "config": config.resolved(),
        "config_file": config.source,
        "fingerprint": config.fingerprint(),
        "environment": env,
        "wall_seconds": elapsed,
        "groups_resumed": resumed,
        "compile": {"mode": config.compile,
                    "opt_levels": {l: cells[(l, config.functions[0])].opt_level for l in labels},
                    "persistent_cache": str(compilation.cache_dir()) if compilation.cache_dir()
                    else None},
        "cells": [{**cells[k].to_json(), **{kk: vv for kk, vv in stats[k].items()
                                             if kk not in ("summary", "error_summary")}}
                  for k in cells],
        "friedman": {"labels": labels, **fried},
        "figures": figures,
    }
    report.atomic_write_json(out / "results.json", results)
