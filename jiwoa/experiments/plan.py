"""`jiwoa plan --config FILE --out DIR`: a path-planning study (section 6), batched, resumable.

The plan file is read by :mod:`jiwoa.experiments.plan_config` (its format is documented there),
the outputs are written by :mod:`jiwoa.experiments.plan_report`; this module runs the study.
Each algorithm's plans are written to ``DIR/cells/<algorithm>.npz`` the moment they finish
(atomically, with a fingerprint of the resolved config: :mod:`jiwoa.experiments.cells`), so a
run that is interrupted and started again resumes; ``force=True`` reruns everything. Outputs:
``plan.json``, ``REPORT.md``, ``paths.png`` (top view; 3-D kinds also ``paths3d.png``) and
``convergence.png``; with ``export=`` (``jiwoa plan --export plan,wpl,geojson,csv``) also
``DIR/export/``: each planner's chosen path as mission files (:mod:`jiwoa.uav.export`; the
geodetic formats need the scene's ``origin = [lat, lon, alt]``).

The names of the plan file's module and of the report's are re-exported here
(``from jiwoa.experiments.plan import load_plan, run_plan, summarise``).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Sequence

import jax
import numpy as np

from jiwoa import pipeline
from jiwoa.dynamics import feasibility
from jiwoa.experiments import cells
from jiwoa.experiments.plan_config import (GRID_ASTAR, PAPER_KEYS, FlightStudy, PlanConfigError,
                                           PlanStudy, TaskSettings, is_grid_astar, label,
                                           load_plan, parse_plan)
from jiwoa.experiments.plan_report import REPORT_FIELDS, best_trial, summarise, write_outputs
from jiwoa.uav import export as export_mod
from jiwoa.uav import optimum as optimum_mod
from jiwoa.uav import grid_plan, planning
from jiwoa.uav.path import PathTerms
from jiwoa.uav.scene import (Scene, SceneError, host_clearance, host_ground, parse_scene,
                              scene_datum, scene_origin)

__all__ = ["PlanStudy", "FlightStudy", "TaskSettings", "load_plan", "parse_plan", "run_plan",
           "PlanConfigError", "PAPER_KEYS", "GRID_ASTAR", "is_grid_astar", "label", "count_steps",
           "flight_steps", "summarise", "random_tasks", "check_plan_export", "prefetch_plan"]

_FIELDS = PathTerms._fields
TASK_ARRAYS = ("waypoints", "samples", "feasible", "cost", "length")  # DIR/tasks.npz


def _save(path: Path, res: planning.PlanResult, fingerprint: str) -> None:
    """One planner's plans as a result cell (keys as ever: old output folders resume)."""
    arrays = {"waypoints": res.waypoints, "samples": res.samples, "curves": res.curves,
              "found": res.found, "compile_s": np.array(res.compile_s),
              "run_s": np.array(res.run_s),
              "grid_length": np.array(np.nan if res.grid_length is None else res.grid_length),
              "pitch_safety": np.array(np.nan if res.pitch_safety is None
                                       else res.pitch_safety)}
    if res.refined is not None:
        arrays["refined"] = np.asarray(res.refined, dtype=bool)
    arrays.update({f"t_{k}": np.asarray(getattr(res.terms, k)) for k in _FIELDS})
    cells.write_cell(path, arrays, {"fingerprint": fingerprint, "opt_level": res.opt_level,
                                    "compile_source": res.compile_source})


def _load(path: Path, name: str, fingerprint: str, level: int) -> planning.PlanResult | None:
    """An earlier run's plans, or None: missing, damaged, another config, or compiled at
    another XLA optimisation level than this run would use (never mixed)."""
    z = cells.read_cell(path, fingerprint, level)
    if z is None:
        return None
    try:
        terms = PathTerms(*(z[f"t_{k}"] for k in _FIELDS))
        return planning.PlanResult(algorithm=name, waypoints=z["waypoints"],
                                   samples=z["samples"], terms=terms, curves=z["curves"],
                                   found=z["found"], compile_s=float(z["compile_s"]),
                                   run_s=float(z["run_s"]),
                                   grid_length=None if np.isnan(z["grid_length"])
                                   else float(z["grid_length"]),
                                   opt_level=level, compile_source=str(z["compile_source"]),
                                   pitch_safety=_optional(z, "pitch_safety"),
                                   refined=np.asarray(z["refined"], dtype=bool)
                                   if "refined" in z else None)
    except (KeyError, ValueError, TypeError):  # damaged: recompute, never trust
        return None


def _optional(z, key):
    """A float saved as NaN-for-None (absent in cells written before the key existed)."""
    try:
        value = float(z[key])
    except KeyError:
        return None
    return None if np.isnan(value) else value


def random_tasks(scene: Scene, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` valid (start, goal) pairs, uniform in the box (3-D: in the band; above ground
    level: the band's height over the ground under the drawn x, y, inside the box), seeded."""
    rng = np.random.default_rng(seed)
    nd = scene.ndim
    lo = np.asarray(scene.lower, dtype=np.float64)[:nd].copy()
    hi = np.asarray(scene.upper, dtype=np.float64)[:nd].copy()
    if nd == 3:
        lo[2], hi[2] = np.asarray(scene.altitude, dtype=np.float64)
    safety = float(scene.safety_radius)
    out = []
    for _ in range(1000 * count):
        p = rng.uniform(lo, hi)
        full = np.append(p, 0.0) if nd == 2 else p
        if nd == 3 and scene.altitude_reference == "agl":
            p[2] += float(host_ground(scene, p[0], p[1]))
            if p[2] > float(np.asarray(scene.upper)[2]):
                continue
        if host_clearance(scene, full)[0] >= 2.0 * safety:
            out.append(p)
            if len(out) == 2 * count:
                break
    if len(out) < 2 * count:
        raise SceneError(f"could not draw {count} valid tasks in scene {scene.name!r}")
    pts = np.asarray(out)
    return pts[0::2], pts[1::2]


def check_plan_export(study: PlanStudy, export: str | Sequence[str],
                      tolerance: float = export_mod.DEFAULT_TOLERANCE):
    """Validate an export request against the study before anything runs: a
    :class:`PlanConfigError` naming the file for a bad format, tolerance or a missing
    ``origin`` (geodetic formats). Returns ``(formats, origin)``."""
    try:
        return export_mod.check_export(export, scene_origin(study.scene_raw), tolerance,
                                       _altitude_2d(study), scene_datum(study.scene_raw))
    except ValueError as err:
        raise PlanConfigError(f"{study.source}: {err}") from None


def _altitude_2d(study: PlanStudy) -> float:
    """2-D plans are exported at the ``[flight]`` altitude (default 1 m, FlightSettings')."""
    return float(study.flight.altitude if study.flight is not None else FlightStudy().altitude)


def run_plan(study: PlanStudy, out: str | Path, *, force: bool = False,
             progress: Callable[[str], None] | None = None,
             export: str | Sequence[str] | None = None,
             export_tolerance: float = export_mod.DEFAULT_TOLERANCE,
             shared: bool = False) -> Path:
    """Run every algorithm of the study (resuming finished ones), write the outputs.

    ``export``: formats of :mod:`jiwoa.uav.export` (``"plan,wpl,geojson,csv"`` or a list),
    written to ``out/export/`` for each planner's chosen (best feasible) path, thinned within
    ``export_tolerance`` metres; checked before anything is planned. ``shared``: the
    population planners compile the programs that serve every scene of the same sizes
    (:func:`jiwoa.uav.path.path_problem`; `jiwoa reproduce` plans three 3-D scenes with them);
    the same numbers.
    """
    try:
        return _run_plan(study, out, force=force, progress=progress, export=export,
                         export_tolerance=export_tolerance, shared=shared)
    except BaseException:   # a failed or interrupted study leaves nothing compiling
        pipeline.cancel()
        raise


def _run_plan(study, out, *, force, progress, export, export_tolerance, shared) -> Path:
    formats, origin = (None, None) if export is None else check_plan_export(
        study, export, export_tolerance)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with jax.enable_x64(study.dtype == "float64"):
        scene = parse_scene(study.scene_raw, f"{study.source}: [scene]",
                            dtype=np.float64 if study.dtype == "float64" else np.float32)
        fp = study.fingerprint(planning_only=True)
        results: dict[str, planning.PlanResult] = {}
        todo = _planner_jobs(study, scene, out, force, shared)
        for job in todo.values():   # compile ahead: planner k + 1 while planner k plans
            if job is not None:
                job.prefetch()
        for name in study.algorithms:
            path = cells.cell_path(out, name)
            res = None if name in todo else _load(path, name, fp, _level(study, name))
            if progress:
                progress(name + (" (resumed)" if res is not None else ""))
            if res is None:
                if is_grid_astar(name):
                    res = planning.plan_astar(scene, config=study.path_config,
                                              cost=study.cost_params, cell=study.astar_cell,
                                              margin=study.astar_margin, dtype=study.dtype,
                                              compile=study.compile)
                else:
                    res = todo[name].run()
                _save(path, res, fp)
            results[name] = res
        opt = None
        if study.optimum and scene.ndim == 2:
            cyl = np.asarray(scene.cylinders, dtype=np.float64)[np.asarray(scene.cylinder_mask)]
            t0 = time.perf_counter()
            sp = optimum_mod.shortest_path_circles(
                cyl[:, :2], cyl[:, 4] + float(scene.safety_radius),
                np.asarray(scene.start, dtype=np.float64)[:2],
                np.asarray(scene.goal, dtype=np.float64)[:2],
                np.asarray(scene.lower, dtype=np.float64)[:2],
                np.asarray(scene.upper, dtype=np.float64)[:2])
            opt = {"found": sp.found, "length": sp.length, "points": sp.points,
                   "num_nodes": sp.num_nodes, "seconds": time.perf_counter() - t0}
        tasks = None
        if study.tasks is not None:
            tasks = _run_tasks(study, scene, out, fp, force, progress)
        flights = None
        if study.flight is not None:
            flights = _run_flights(study, scene, results, out, study.fingerprint(), force,
                                   progress)
        if formats is not None:   # in the planning dtype: the clearance the planner judged
            export_mod.export_results(
                results, scene, out / "export", formats, origin=origin,
                tolerance=export_tolerance, altitude_2d=_altitude_2d(study),
                trials={n: best_trial(r) for n, r in results.items()},
                hover_speed=study.flight.speed if study.flight is not None else 5.0,
                limits=study.cost_params, datum=scene_datum(study.scene_raw))
    elapsed = time.perf_counter() - started
    return write_outputs(study, scene, results, opt, tasks, out, elapsed, flights)


def _level(study: PlanStudy, name: str) -> int:
    return (grid_plan.astar_level(study.compile) if is_grid_astar(name) else
            planning.plan_level(study.compile, study.num_trials, study.num_steps,
                                study.population_size, study.path_config))


def _planner_jobs(study: PlanStudy, scene: Scene, out: Path, force: bool,
                  shared: bool = False) -> dict:
    """``{name: PlanJob, or None for grid A*}`` of every planner a run into ``out`` computes
    (the ones without a finished cell of this config and level)."""
    fp = study.fingerprint(planning_only=True)
    jobs = {}
    for name in study.algorithms:
        if not force and _load(cells.cell_path(out, name), name, fp,
                               _level(study, name)) is not None:
            continue
        jobs[name] = None if is_grid_astar(name) else planning.plan_job(
            name, scene, config=study.path_config, cost=study.cost_params,
            population_size=study.population_size, num_steps=study.num_steps,
            num_trials=study.num_trials, seed=study.seed, dtype=study.dtype,
            compile=study.compile, refine=study.refine, shared=shared)
    return jobs


def prefetch_plan(study: PlanStudy, out: str | Path, *, force: bool = False,
                  shared: bool = False) -> None:
    """Queue the programs of every population planner of ``study`` that a run into ``out``
    would compute on the background compiler (:mod:`jiwoa.pipeline`; `jiwoa reproduce` queues
    every study's at its start); ``shared`` as :func:`run_plan`'s."""
    with jax.enable_x64(study.dtype == "float64"):
        scene = parse_scene(study.scene_raw, f"{study.source}: [scene]",
                            dtype=np.float64 if study.dtype == "float64" else np.float32)
        for job in _planner_jobs(study, scene, Path(out), force, shared).values():
            if job is not None:
                job.prefetch()


def flight_steps(study: PlanStudy, names) -> list[str]:
    """Progress labels of the flight checks: every planner's paths (one batch), then the
    reference planner's best path under each payload."""
    steps = [f"flying the paths of {len(list(names))} planners",
             f"flying {study.reference}'s best path with each payload"]
    if study.flight is not None and study.flight.monte_carlo:
        steps.append(f"flying each planner's chosen path under {study.flight.monte_carlo} "
                     "draws of wind and sensor noise")
    return steps


def count_steps(study: PlanStudy) -> int:
    """How many times :func:`run_plan` calls its ``progress`` (resumed steps included)."""
    n = len(study.algorithms) + (1 if study.tasks is not None else 0)
    if study.flight is not None:
        n += len(flight_steps(study, study.algorithms))
    return n


def _run_flights(study, scene, results, out, fp, force, progress):
    """Fly every trial's path of every planner (one compiled call per planner), and IWOA's
    best path under each payload; cached in ``DIR/cells/_flights.npz``."""
    path = cells.cell_path(out, "_flights")
    data = None if force else cells.read_cell(path, fp)
    if data is not None:
        if progress:
            for step in flight_steps(study, results):
                progress(f"{step} (resumed)")
        return data
    settings = study.flight.settings()
    all_samples = np.concatenate([r.samples for r in results.values()])
    steps = feasibility.horizon(all_samples, settings)
    data = {"num_steps": np.array(steps)}
    labels = flight_steps(study, results)
    if progress:
        progress(labels[0])
    # every planner's paths in ONE batch (one program, however many planners and trials)
    t0 = time.perf_counter()
    rep = jax.block_until_ready(feasibility.fly_batch(all_samples, scene, settings=settings,
                                                      num_steps=steps, compile=study.compile))
    seconds = time.perf_counter() - t0
    start = 0
    for name, res in results.items():
        part = slice(start, start + res.num_trials)
        start += res.num_trials
        # the planner's share of the batch's wall time (by number of paths)
        data[f"{name}/seconds"] = np.array(seconds * res.num_trials / len(all_samples))
        for k in REPORT_FIELDS:
            data[f"{name}/{k}"] = np.asarray(getattr(rep, k))[part]
    ref = study.reference if study.reference in results else next(iter(results))
    best = best_trial(results[ref])
    if best is not None:
        if progress:
            progress(labels[1])
        masses = [float(m) for m in study.flight.payloads]
        flown = masses if 0.0 in masses else [0.0] + masses   # payload 0: the drawn flight
        flights_p, reference, sweep_all = feasibility.payload_flights(
            results[ref].samples[best], scene, flown, settings=settings, num_steps=steps,
            compile=study.compile)
        # on the host: an index into each leaf on the device is a compiled program of its own
        flight = jax.tree_util.tree_map(lambda a: np.asarray(a)[flown.index(0.0)], flights_p)
        data["best/time"] = np.asarray(flight.time)
        data["best/flown"] = np.asarray(flight.position)
        data["best/planned"] = np.asarray(reference.position)
        data["best/euler"] = np.asarray(flight.euler)
        data["best/rotor_command"] = np.asarray(flight.rotor_command)
        keep = np.asarray([flown.index(m) for m in masses])
        sweep = jax.tree_util.tree_map(lambda a: np.asarray(a)[keep], sweep_all)
        data["payload/mass"] = np.asarray(study.flight.payloads)
        for k in REPORT_FIELDS:
            data[f"payload/{k}"] = np.asarray(getattr(sweep, k))
    if study.flight.monte_carlo:
        if progress:
            progress(labels[2])
        data.update(_monte_carlo(study, scene, results, settings, steps))
    cells.write_cell(path, data, {"fingerprint": fp})
    return data


def _monte_carlo(study, scene, results, settings, steps):
    """The robust check: each planner's chosen (best feasible) path flown under
    ``monte_carlo`` draws of the ``[flight]`` disturbance, every planner in ONE compiled call
    (chosen paths only: all of a planner's trials would multiply the cost by num_trials).
    Per planner, per seed: ``mc_keeps`` (clearance >= safety radius), ``mc_reached``,
    ``mc_flyable``, ``mc_clearance``."""
    fs = study.flight
    chosen = {n: best_trial(r) for n, r in results.items()}
    names = [n for n, i in chosen.items() if i is not None]
    if not names:
        return {}
    samples = np.stack([results[n].samples[chosen[n]] for n in names])
    t0 = time.perf_counter()
    mc = feasibility.fly_monte_carlo(samples, scene, fs.disturbance(), num_seeds=fs.monte_carlo,
                                     seed=fs.monte_carlo_seed, settings=settings,
                                     num_steps=steps, compile=study.compile)
    data = {"mc/seconds": np.array(time.perf_counter() - t0),
            "mc/num_seeds": np.array(fs.monte_carlo)}
    rep = mc.reports
    for i, n in enumerate(names):
        data[f"{n}/mc_keeps"] = ~rep.collision[i]
        data[f"{n}/mc_reached"] = rep.reached[i]
        data[f"{n}/mc_flyable"] = np.asarray(rep.feasible)[i]
        data[f"{n}/mc_clearance"] = rep.min_clearance[i]
    return data


def _run_tasks(study, scene, out, fp, force, progress):
    """``[tasks]``: many random pick tasks x trials in one compiled call; cached in
    ``DIR/cells/_tasks.json`` (the summary) and ``DIR/cells/_tasks.npz`` (every plan's
    waypoints, dense samples and verdict: ``write_outputs`` writes them to ``DIR/tasks.npz``,
    so that every path can be re-checked from the output files alone)."""
    ts = study.tasks
    path = cells.cell_path(out, "_tasks", ".json")
    paths_cell = cells.cell_path(out, "_tasks")
    data = None if force else cells.read_json_cell(path, fp)
    paths = None if force else cells.read_cell(paths_cell, fp)
    if data is not None and paths is not None:
        if progress:
            progress(f"{ts.count} tasks x {ts.num_trials} trials (resumed)")
        return data | {"paths": {k: paths[k] for k in TASK_ARRAYS}}
    if progress:
        progress(f"{ts.count} tasks x {ts.num_trials} trials")
    starts, goals = random_tasks(scene, ts.count, ts.seed)
    res = planning.plan_tasks(ts.algorithm, scene, starts, goals, config=study.path_config,
                              cost=study.cost_params, population_size=study.population_size,
                              num_steps=study.num_steps, num_trials=ts.num_trials,
                              seed=study.seed, dtype=study.dtype, compile=study.compile)
    feas = np.asarray(res.terms.feasible)
    data = {"fingerprint": fp, "algorithm": ts.algorithm, "count": ts.count,
            "num_trials": ts.num_trials, "compile_s": res.compile_s, "run_s": res.run_s,
            "opt_level": res.opt_level, "compile_source": res.compile_source,
            "plans_per_second": res.plans_per_second,
            "success_rate": float(feas.mean()),
            "tasks_solved": float(np.mean(feas.any(axis=1))),
            "median_length": float(np.median(np.asarray(res.terms.length))),
            "starts": starts.tolist(), "goals": goals.tolist()}
    arrays = {"waypoints": res.waypoints, "samples": res.samples, "feasible": feas,
              "cost": np.asarray(res.terms.cost), "length": np.asarray(res.terms.length)}
    cells.write_cell(paths_cell, arrays, {"fingerprint": fp})
    cells.write_json_cell(path, data)
    return data | {"paths": arrays}
