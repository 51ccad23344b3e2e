"""`jiwoa reproduce`: every study that jiwoa implements, one report.

It runs the experiment files of ``configs/`` with ``jiwoa bench``'s runner, each into a folder
of its own (so a rerun resumes finished groups), then the P_alpha sweep behind IWOA's default,
and writes one ``REPORT.md`` that holds every section:

1. ``table42``: Table 4.2, seven algorithms on F1-F9 beside the paper's numbers;
2. ``table41``: Table 4.1, IWOA's fixed / linear / adaptive inertia weights;
3. ``shifted``: the seven algorithms on F1s-F6s (optimum moved off the centre) and F1r-F6r
   (the same, rotated), then the centre-bias table beside Table 4.2's F1-F6;
3b. ``coefficients``: WOA and IWOA under both readings of the coefficient vectors A and C on
   all of those functions, and which reading reproduces Table 4.2;
4. the P_alpha sweep (vmap over P_alpha, every function in one call);
4b. ``bbob``: every registered algorithm on COCO's BBOB suite (``configs/bbob.toml``: D = 2, 3,
   5, 10, 20, instances 1-15; ``--quick``: 5-D, instances 1-5), with its runtime ECDFs and the
   verdict on IWOA;
5. the four path-planning studies of ``configs/plan_*.toml`` (section 6), with ``jiwoa plan``'s
   runner, each into a folder of its own.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import time
from pathlib import Path
from typing import Callable

import jax
import numpy as np
from scipy import stats

from jiwoa import algorithms, pipeline, plotting, problems, report
from jiwoa.experiments.bbob_config import BbobConfig, load_bbob_config
from jiwoa.experiments.bbob_report import run_bbob
from jiwoa.experiments.bench import prefetch_experiment, run_experiment
from jiwoa.experiments.config import ExperimentConfig, load_config
from jiwoa.experiments.families import layout_for
from jiwoa.experiments.plan import count_steps as plan_steps
from jiwoa.experiments.plan import load_plan, prefetch_plan, run_plan
from jiwoa.experiments.study import Arm
from jiwoa.experiments.sweeps import sweep_params

__all__ = ["Settings", "reproduce", "CONFIG_DIR", "EXPERIMENTS"]

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"
EXPERIMENTS = ("table42", "table41", "shifted", "coefficients")
PLANS = ("plan_2d", "plan_3d", "plan_terrain", "plan_warehouse", "plan_dem")
SWEEP_VALUES = tuple(np.round(np.linspace(0.0, 1.0, 11), 2))


@dataclasses.dataclass(frozen=True)
class Settings:
    """What `jiwoa reproduce` overrides in the experiment files (None: keep the file's)."""

    num_trials: int | None = None
    num_steps: int | None = None
    sweep_trials: int = 30
    seed: int | None = None
    dtype: str | None = None
    functions: tuple[str, ...] | None = None  # subset of F1..F9 for table42 / table41
    shifted: tuple[str, ...] | None = None  # subset of F1s..F6s; () skips the experiment
    plans: tuple[str, ...] | None = None  # subset of PLANS; () skips path planning
    plan_trials: int | None = None  # override the plan files' num_trials
    plan_tasks: int | None = None  # override the warehouse's number of pick tasks
    compile: str = "auto"  # XLA optimisation level of every program (jiwoa.compilation)
    bbob: bool = True  # run the BBOB study (configs/bbob.toml)
    bbob_dims: tuple[int, ...] | None = None  # override its dimensions
    bbob_instances: tuple[int, ...] | None = None  # override its instances
    bbob_arms: tuple[str, ...] | None = None  # keep only these arms (labels) of the file

    @classmethod
    def quick(cls, **overrides) -> "Settings":
        return dataclasses.replace(cls(num_trials=20, sweep_trials=10, plan_trials=10,
                                       plan_tasks=20, bbob_dims=(5,),
                                       bbob_instances=tuple(range(1, 6))), **overrides)


def _configure(name: str, settings: Settings) -> ExperimentConfig | None:
    path = CONFIG_DIR / f"{name}.toml"
    if not path.exists():
        raise FileNotFoundError(
            f"{path} is missing: `jiwoa reproduce` reads the experiment files of the "
            "repository's configs/ folder (install with `pip install -e .` from a checkout)")
    config = load_config(path)
    changes = {k: getattr(settings, k) for k in ("num_trials", "num_steps", "seed", "dtype")
               if getattr(settings, k) is not None}
    changes["compile"] = settings.compile
    if name == "coefficients":
        def keep(f):
            if f in problems.PAPER_FUNCTIONS:
                return settings.functions is None or f in settings.functions
            return settings.shifted is None or f[:-1] + "s" in settings.shifted
        kept = tuple(f for f in config.functions if keep(f))
        if not kept:
            return None
        return dataclasses.replace(config, functions=kept, **changes)
    subset = settings.shifted if name == "shifted" else settings.functions
    if subset is not None:
        # a rotated variant comes with its shifted one (F1s selects F1s and F1r)
        kept = tuple(f for f in config.functions
                     if f in subset or (f.endswith("r") and f[:-1] + "s" in subset))
        if not kept:
            return None
        changes["functions"] = kept
    return dataclasses.replace(config, **changes)


def _demote(markdown: str, folder: str) -> str:
    """A sub-report inside the main one: headings one level down, figure paths prefixed."""
    text = re.sub(r"^(#+) ", lambda m: "#" + m.group(1) + " ", markdown, flags=re.M)
    return re.sub(r"\]\(([^)/]+\.png)\)", lambda m: f"]({folder}/{m.group(1)})", text)


def _bbob_study(settings: Settings) -> BbobConfig | None:
    """configs/bbob.toml with the settings' dimensions, instances, seed and compile mode (its
    dtype stays the file's float64: COCO's 1e-8 targets need it); None when skipped."""
    if not settings.bbob:
        return None
    config = load_bbob_config(CONFIG_DIR / "bbob.toml")
    changes = {"compile": settings.compile}
    if settings.seed is not None:
        changes["seed"] = settings.seed
    if settings.bbob_dims is not None:
        changes["dims"] = tuple(settings.bbob_dims)
    if settings.bbob_instances is not None:
        changes["instances"] = tuple(settings.bbob_instances)
    if settings.bbob_arms is not None:
        changes["arms"] = tuple(a for a in config.arms if a.label in settings.bbob_arms)
        if config.reference not in settings.bbob_arms:
            changes["reference"] = ""
    return dataclasses.replace(config, **changes)


def _plan_study(name: str, settings: Settings):
    study = load_plan(CONFIG_DIR / f"{name}.toml")
    changes = {"seed": settings.seed} if settings.seed is not None else {}
    changes["compile"] = settings.compile
    if settings.plan_trials is not None:
        changes["num_trials"] = settings.plan_trials
    if settings.plan_tasks is not None and study.tasks is not None:
        changes["tasks"] = dataclasses.replace(
            study.tasks, count=settings.plan_tasks,
            num_trials=min(study.tasks.num_trials, settings.plan_trials or 10))
    return dataclasses.replace(study, **changes)


def count_steps(settings: Settings) -> int:
    """How many times :func:`reproduce` calls its ``progress`` (resumed steps included): one
    per algorithm of each experiment, one per step of each plan study, one for the sweep."""
    n = 0
    for name in EXPERIMENTS:
        config = _configure(name, settings)
        n += 0 if config is None else len(config.arms)
    for name in PLANS if settings.plans is None else settings.plans:
        n += plan_steps(_plan_study(name, settings))
    bbob = _bbob_study(settings)
    if bbob is not None:
        n += len(bbob.arms) * len(bbob.dims)
    return n + 1   # the P_alpha sweep: one call


def centre_bias_section(out: Path, ran: dict) -> list[str]:
    """Median final error of every algorithm on F_k (Table 4.2), F_ks (shifted) and F_kr
    (shifted and rotated), k = 1..6, side by side: which results measure the algorithm and
    which the box centre (or the coordinate axes)."""
    if "shifted" not in ran:
        return []
    medians: dict[str, dict[str, float]] = {}
    arms: list[str] = []
    for name in ("table42", "shifted"):
        path = out / name / "results.json"
        if name not in ran or not path.exists():
            continue
        for cell in json.loads(path.read_text(encoding="utf-8"))["cells"]:
            medians.setdefault(cell["problem"], {})[cell["arm"]] = cell["error_summary"]["median"]
            if cell["arm"] not in arms:
                arms.append(cell["arm"])
    rows = []
    for k in range(1, 7):
        for variant in (f"F{k}", f"F{k}s", f"F{k}r"):
            if variant in medians:
                rows.append([variant] + [report.fmt(medians[variant].get(a), 2) for a in arms])
    if not rows:
        return []
    return ["## Centre bias: F1-F6 at the centre, shifted, shifted and rotated", "",
            "Median final error (f - f*) per algorithm. `F_k` is Table 4.2's function (five of "
            "the six optima at the centre of the box), `F_ks` moves the optimum off centre, "
            "`F_kr` also turns the function by a fixed random rotation about it (coupling the "
            "coordinates). An algorithm far better on F_k than on F_ks / F_kr is helped by the "
            "centre or by the axes, and its Table 4.2 lead does not measure its search.", "",
            report.markdown_table(["function"] + [algorithms.label(a) if algorithms.is_known(a)
                                                  else a for a in arms], rows), ""]


def _closeness(value: float, paper: float, optimum: float) -> float:
    """How far a median final value lies from the paper's mean, in decades of the error
    f - f* (both floored at 1e-30, so "solved" values compare as equal)."""
    a, b = max(abs(value - optimum), 1e-30), max(abs(paper - optimum), 1e-30)
    return abs(math.log10(a) - math.log10(b))


def coefficient_section(out: Path, ran: dict) -> list[str]:
    """The two coefficient readings side by side: medians on F1-F9 beside the paper's Table
    4.2 means, the medians off centre, and the verdict computed from them."""
    path = out / "coefficients" / "results.json"
    if "coefficients" not in ran or not path.exists():
        return []
    cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
    med = {(c["arm"], c["problem"]): c["summary"]["median"] for c in cells}
    problems_run = list(dict.fromkeys(c["problem"] for c in cells))
    paper = report.load_paper_tables()["table_4_2_algorithms"]
    lines = ["## Coefficient readings: scalar (per whale) or vector (per whale and dimension)", "",
             "Median final value of WOA and IWOA under both readings of the paper's "
             "'coefficient vectors' A and C (section 2.1; folder `coefficients/`), beside the "
             "paper's Table 4.2 mean. `closer` = the reading whose median lies fewer decades "
             "of error from the paper's (errors floored at 1e-30).", ""]
    rows, closer = [], {"WOA": {"scalar": 0, "vector": 0}, "IWOA": {"scalar": 0, "vector": 0}}
    off = {k: [] for k in ("woa-scalar", "woa-vector", "iwoa-scalar", "iwoa-vector")}
    for f in problems_run:
        row = [f]
        f_star = problems.get(f).optimum
        for algo in ("WOA", "IWOA"):
            sc, ve = med.get((f"{algo.lower()}-scalar", f)), med.get((f"{algo.lower()}-vector", f))
            pv = paper.get(f, {}).get(algo, {}).get("mean")
            verdict = "-"
            if pv is not None and sc is not None and ve is not None:
                ds, dv = _closeness(sc, pv, f_star), _closeness(ve, pv, f_star)
                verdict = "scalar" if ds < dv else "vector" if dv < ds else "tie"
                if verdict != "tie":
                    closer[algo][verdict] += 1
            row += [report.fmt(sc), report.fmt(ve), report.fmt(pv), verdict]
        if f not in problems.PAPER_FUNCTIONS:
            for k in off:
                if (k, f) in med:
                    off[k].append(max(med[(k, f)] - f_star, 1e-300))
        rows.append(row)
    lines += [report.markdown_table(
        ["function", "WOA scalar", "WOA vector", "paper WOA", "closer",
         "IWOA scalar", "IWOA vector", "paper IWOA", "closer"], rows), ""]
    verdict = []
    for algo in ("WOA", "IWOA"):
        c = closer[algo]
        if c["scalar"] or c["vector"]:
            verdict.append(f"{algo}: closer to the paper's Table 4.2 on {c['scalar']} functions "
                           f"with the scalar reading, {c['vector']} with the vector reading")
    geo = {k: float(np.exp(np.mean(np.log(v)))) for k, v in off.items() if v}
    if geo:
        verdict.append("off centre (F_ks and F_kr), the geometric mean of the median errors is "
                       + ", ".join(f"{k} {report.fmt(v)}" for k, v in geo.items()))
    if verdict:
        lines += ["Verdict, from the table: " + "; ".join(verdict) + ". The default stays "
                  "`coefficients=\"scalar\"` (Mirjalili's code) because it is the reading that "
                  "reproduces the paper's numbers; where the optimum is not at the centre of the "
                  "box the vector reading is the better optimiser "
                  "(`jiwoa.minimize(..., coefficients=\"vector\")`).", ""]
    return lines


def _flight_sentence(plan_sections: dict) -> str:
    """What this run did about the flight checks (section 5.3), from what it ran."""
    flown = [n for n, (study, _) in plan_sections.items() if study.flight is not None]
    if not plan_sections:
        return ("Path planning and its flight checks were not run in this invocation "
                "(`--no-plans`).")
    if not flown:
        return "The plan studies of this run have no `[flight]` table: no path was flown."
    return (f"Flight checks (section 5.3): every planned path of {', '.join(flown)} was flown "
            "by the cascaded-PID quadrotor model and checked (tracking error, tilt, saturation, "
            "clearance of the flown trajectory); see each plan section's flight table.")


def reproduce(out: str | Path, settings: Settings = Settings(),
              progress: Callable[[str], None] | None = None, *, force: bool = False) -> Path:
    """Run every experiment and the sweep; write ``out/REPORT.md`` and ``out/results.json``.

    A rerun into the same ``out`` resumes every finished group; ``force`` recomputes them."""
    try:
        return _reproduce(out, settings, progress, force=force)
    except BaseException:   # a failed or interrupted run leaves nothing compiling
        pipeline.cancel()
        raise


def _reproduce(out, settings, progress, *, force) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    sections, ran = [], {}
    configs = {name: _configure(name, settings) for name in EXPERIMENTS}
    # one family layout for every study and every whale arm in its shared form, so that
    # studies of the same algorithm and shapes run one program (Table 4.2's, Table 4.1's, the
    # shifted study's and the coefficient study's)
    ran_configs = [c for c in configs.values() if c is not None]
    layout = layout_for(*(c.functions for c in ran_configs)) if ran_configs else None
    for name, config in configs.items():   # every study's programs, queued in order: the
        if config is not None:             # background compiler keeps one program ahead
            prefetch_experiment(config, out / name, force=force, layout=layout,
                                shared=True)
    for name in PLANS if settings.plans is None else settings.plans:
        prefetch_plan(_plan_study(name, settings), out / name, force=force, shared=True)
    for name, config in configs.items():
        if config is None:
            continue
        run_experiment(config, out / name, force=force, layout=layout, shared=True,
                       progress=(lambda label, _done, n=name: progress(f"{n}: {label}"))
                       if progress else None)
        ran[name] = config
        sections.append(_demote((out / name / "REPORT.md").read_text(encoding="utf-8"), name))

    plan_sections = {}
    for name in PLANS if settings.plans is None else settings.plans:
        study = _plan_study(name, settings)
        run_plan(study, out / name, force=force, shared=True,
                 progress=(lambda label, n=name: progress(f"{n}: {label}")) if progress else None)
        plan_sections[name] = (study, _demote((out / name / "REPORT.md").read_text(
            encoding="utf-8"), name))

    dtype = settings.dtype or "float64"
    names = list(settings.functions or problems.PAPER_FUNCTIONS)
    num_steps = settings.num_steps or 500
    sweep = {}
    with jax.enable_x64(dtype == "float64"):
        if progress is not None:
            progress(f"P_alpha sweep on {', '.join(names)}")
        finals = sweep_params(Arm("IWOA", "iwoa", {"diagnostics": False}), names, "p_alpha",
                              SWEEP_VALUES, num_trials=settings.sweep_trials,
                              num_steps=num_steps, population_size=30,
                              seed=settings.seed or 0, dtype=dtype, compile=settings.compile)
        for name in names:   # every function in one compiled call
            sweep[name] = np.median(finals[name] - problems.get(name).optimum, axis=1)
    mean_rank = np.mean([stats.rankdata(v) for v in sweep.values()], axis=0)
    plotting.sweep_figure(out / "p_alpha_sweep.png", SWEEP_VALUES, mean_rank, "P_alpha")

    bbob, bbob_text = _bbob_study(settings), None
    if bbob is not None:
        run_bbob(bbob, out / "bbob", force=force,
                 progress=(lambda label, _done: progress(f"bbob: {label}")) if progress else None)
        bbob_text = _demote((out / "bbob" / "REPORT.md").read_text(encoding="utf-8"), "bbob")
    elapsed = time.perf_counter() - started

    env = report.environment()
    lines = ["# jiwoa reproduction report", "",
             f"Every study jiwoa implements, run with `jiwoa reproduce` in {elapsed:.1f} s "
             "(wall time of this invocation; finished groups of an earlier run are resumed). "
             "Each section is also a `jiwoa bench` run of its own, in the folder named in its "
             "title, with `results.json`, `table.csv` and figures.", "",
             "Environment: " + ", ".join(f"{k} {v}" for k, v in env.items()), "",
             _flight_sentence(plan_sections), ""]
    for name, text in zip(ran, sections):
        head, _, body = text.partition("\n")
        lines += [f"{head} (folder `{name}/`)", body, ""]
    lines += centre_bias_section(out, ran)
    lines += coefficient_section(out, ran)
    lines += ["## P_alpha sweep (IWOA's default)", "",
              f"Median final error over {settings.sweep_trials} trials per value of P_alpha (one "
              "compiled call: a vmap over P_alpha for every function), and the mean rank over "
              "functions (1 = best).", ""]
    header = ["function"] + [f"{v:.1f}" for v in SWEEP_VALUES]
    rows = [[n] + [report.fmt(e, 2) for e in sweep[n]] for n in names]
    rows.append(["mean rank"] + [f"{r:.2f}" for r in mean_rank])
    lines.append(report.markdown_table(header, rows))
    lines += ["", f"Best mean rank here: P_alpha = {SWEEP_VALUES[int(np.argmin(mean_rank))]:.1f}; "
              "jiwoa's default is 0.7 (chosen from the 30-trial float64 sweep of "
              "benchmarks/p_alpha_sweep.py).", "", "![sweep](p_alpha_sweep.png)", ""]
    if bbob_text is not None:
        head, _, body = bbob_text.partition("\n")
        lines += [f"{head} (folder `bbob/`)", body, ""]
    for name, (study, text) in plan_sections.items():
        head, _, body = text.partition("\n")
        lines += [f"{head} (folder `{name}/`)", body, ""]
    report.atomic_write_text(out / "REPORT.md", "\n".join(lines))
    report.atomic_write_json(out / "results.json", {
        "settings": dataclasses.asdict(settings),
        "environment": env,
        "wall_seconds": elapsed,
        "experiments": {n: {"folder": n, "config": c.resolved()} for n, c in ran.items()},
        "plans": {n: {"folder": n, "config": s.resolved()} for n, (s, _) in plan_sections.items()},
        "bbob": None if bbob is None else {"folder": "bbob", "config": bbob.resolved()},
        "p_alpha_sweep": {"values": list(SWEEP_VALUES), "trials": settings.sweep_trials,
                          "median_error": sweep, "mean_rank": mean_rank},
    })
    return out / "REPORT.md"
