"""`jiwoa plan --config FILE --out DIR`: a path-planning study (section 6), batched, resumable.

A plan file (TOML) holds the study's settings at the top level, the cost under ``[cost]``, an
optional many-task section under ``[tasks]`` and the scene under ``[scene]`` (see
:func:`jiwoa.uav.scene.parse_scene`)::

    name = "plan_2d"
    paper = "2d"                 # key of the paper's section 6 reductions, or ""
    algorithms = ["iwoa", "woa", "iabc", "iga", "pso", "astar"]
    reference = "iwoa"
    num_trials = 50
    population_size = 50
    num_steps = 200
    seed = 0
    dtype = "float32"
    compile = "auto"             # XLA optimisation level: "auto", "fast" or "full"
    num_waypoints = 8
    num_samples = 128
    frame = "perpendicular"      # or "line", "absolute" (jiwoa.uav.path.decode)
    spline = "interpolate"       # or "control"
    astar_cell = 1.0             # grid spacing of A* (world units)
    astar_margin = 2.0           # extra inflation of A*'s grid (default: cost d_min)
    optimum = true               # 2-D: the exact shortest path (visibility graph)

    [cost]                       # CostParams; angles in degrees
    d_min = 2.0
    max_turn_deg = 60.0
    max_pitch_deg = 45.0

    [tasks]                      # optional: N random pick tasks x trials in one call
    count = 100
    num_trials = 10
    algorithm = "iwoa"
    seed = 1

    [scene]
    kind = "2d"
    ...

Each algorithm's plans are written to ``DIR/cells/<algorithm>.npz`` the moment they finish
(atomically, with a fingerprint of the resolved config), so a run that is interrupted and
started again resumes; ``force=True`` reruns everything. Outputs: ``plan.json``, ``REPORT.md``, ``paths.png`` (top view; 3-D kinds also ``paths3d.png``) and
``convergence.png``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import numbers
import os
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np

from jiwoa import algorithms, analysis, compilation, report
from jiwoa.uav import optimum as optimum_mod
from jiwoa.uav import planning
from jiwoa.uav.path import FRAMES, CostParams, PathConfig, PathTerms, check_cost_params
from jiwoa.uav.scene import Scene, SceneError, host_clearance, parse_scene, scene_to_dict

__all__ = ["PlanStudy", "load_plan", "parse_plan", "run_plan", "PlanConfigError",
           "PAPER_NAMES"]

PAPER_NAMES = {"iwoa": "IWOA", "woa": "WOA", "iabc": "IABC", "iga": "IGA", "astar": "A*",
               "pso": "PSO", "ga": "GA", "abc": "ABC", "aco": "ACO"}
PAPER_KEYS = ("", "2d", "3d", "warehouse")


class PlanConfigError(ValueError):
    """A bad plan file: names the file, the key and what is accepted."""


@dataclasses.dataclass(frozen=True)
class TaskSettings:
    count: int = 100
    num_trials: int = 10
    algorithm: str = "iwoa"
    seed: int = 1


@dataclasses.dataclass(frozen=True)
class FlightStudy:
    """``[flight]``: fly every planned path with the cascaded-PID quadrotor (section 5.3)."""

    vehicle: str = "outdoor"
    speed: float = 5.0
    accel: float = 3.0
    rate_hz: float = 500.0
    goal_tolerance: float = 0.5
    altitude: float = 1.0
    payloads: tuple = (0.0, 0.25, 0.5, 0.75, 1.0)   # kg, swept on the reference's best path

    def settings(self):
        from jiwoa.dynamics.feasibility import FlightSettings
        return FlightSettings(vehicle=self.vehicle, speed=self.speed, accel=self.accel,
                              dt=1.0 / self.rate_hz, goal_tolerance=self.goal_tolerance,
                              altitude=self.altitude)


@dataclasses.dataclass(frozen=True)
class PlanStudy:
    name: str
    scene_raw: dict
    algorithms: tuple[str, ...] = ("iwoa", "woa", "iabc", "iga", "pso", "astar")
    description: str = ""
    paper: str = ""
    reference: str = "iwoa"
    num_trials: int = 50
    population_size: int = 50
    num_steps: int = 200
    seed: int = 0
    dtype: str = "float32"
    compile: str = "auto"
    num_waypoints: int = 8
    num_samples: int = 128
    frame: str = "perpendicular"
    spline: str = "interpolate"
    astar_cell: float | None = None
    astar_margin: float | None = None
    optimum: bool = True
    cost: tuple = ()
    tasks: TaskSettings | None = None
    flight: FlightStudy | None = None
    source: str = ""

    @property
    def path_config(self) -> PathConfig:
        return PathConfig(self.num_waypoints, self.num_samples, self.frame, self.spline)

    @property
    def cost_params(self) -> CostParams:
        return CostParams(**dict(self.cost))

    def resolved(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("source")
        d["cost"] = self.cost_params._asdict()
        return d

    def fingerprint(self, planning_only: bool = False) -> str:
        """Hash of the resolved study; ``planning_only``: without the flight settings (the
        planners' cached cells stay valid when only ``[flight]`` changes)."""
        d = self.resolved()
        if planning_only:
            d.pop("flight", None)
        blob = json.dumps(d, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


_TYPES = {"name": str, "description": str, "paper": str, "reference": str, "num_trials": int,
          "population_size": int, "num_steps": int, "seed": int, "dtype": str,
          "num_waypoints": int, "num_samples": int, "frame": str, "astar_cell": float,
          "astar_margin": float, "optimum": bool, "spline": str, "compile": str}
_KEYS = tuple(_TYPES) + ("algorithms", "cost", "tasks", "flight", "scene")
_FLIGHT_KEYS = ("vehicle", "speed", "accel", "rate_hz", "goal_tolerance", "altitude", "payloads")
_COST_KEYS = ("w_threat", "w_length", "w_altitude", "d_min", "max_turn_deg", "max_pitch_deg",
              "penalty", "infeasible", "margin")
_TASK_KEYS = ("count", "num_trials", "algorithm", "seed")


def _ok(value, kind) -> bool:
    if kind is int:
        return isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if kind is float:
        return (isinstance(value, numbers.Real) and not isinstance(value, bool)
                and math.isfinite(value))
    return isinstance(value, kind)


def load_plan(path: str | Path) -> PlanStudy:
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PlanConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as err:
        raise PlanConfigError(f"{path}: not valid TOML: {err}") from None
    return parse_plan(raw, str(path))


def parse_plan(raw: dict, where: str = "<plan>") -> PlanStudy:
    """Validate a parsed plan file (the scene too) before anything is compiled."""
    if not isinstance(raw, dict):
        raise PlanConfigError(f"{where}: must be a table")
    for key in raw:
        if key not in _KEYS:
            raise PlanConfigError(f"{where}: unknown key {key!r}; accepted: {', '.join(_KEYS)}")
    values: dict[str, Any] = {}
    for key, kind in _TYPES.items():
        if key in raw:
            if not _ok(raw[key], kind):
                raise PlanConfigError(f"{where}: key {key!r} must be a {kind.__name__}; got "
                                      f"{raw[key]!r}")
            values[key] = kind(raw[key])
    values.setdefault("name", Path(where).stem)
    if "scene" not in raw:
        raise PlanConfigError(f"{where}: missing table [scene]")
    for key, low, high in (("num_trials", 1, 100_000), ("population_size", 2, 65536),
                           ("num_steps", 1, 1_000_000), ("seed", 0, 2**31 - 1),
                           ("num_waypoints", 2, 256), ("num_samples", 4, 100_000)):
        if key in values and not low <= values[key] <= high:
            raise PlanConfigError(f"{where}: key {key!r} must be in [{low}, {high}]; got "
                                  f"{values[key]}")
    if values.get("dtype", "float32") not in ("float32", "float64"):
        raise PlanConfigError(f"{where}: key 'dtype' must be 'float32' or 'float64'; got "
                              f"{values['dtype']!r}")
    if values.get("compile", "auto") not in compilation.MODES:
        raise PlanConfigError(f"{where}: key 'compile' must be one of "
                              f"{', '.join(compilation.MODES)}; got {values['compile']!r}")
    if values.get("frame", "line") not in FRAMES:
        raise PlanConfigError(f"{where}: key 'frame' must be one of {', '.join(FRAMES)}; got "
                              f"{values['frame']!r}")
    if values.get("paper", "") not in PAPER_KEYS:
        raise PlanConfigError(f"{where}: key 'paper' must be one of {PAPER_KEYS}; got "
                              f"{values['paper']!r}")
    if "astar_margin" in values and values["astar_margin"] < 0:
        raise PlanConfigError(f"{where}: key 'astar_margin' must be >= 0; got "
                              f"{values['astar_margin']}")
    if "astar_cell" in values and values["astar_cell"] <= 0:
        raise PlanConfigError(f"{where}: key 'astar_cell' must be > 0; got {values['astar_cell']}")
    known = set(algorithms.names()) | {"astar"}   # "astar": grid A* on the scene
    if "algorithms" in raw:
        algs = raw["algorithms"]
        if (not isinstance(algs, list) or not algs
                or not all(isinstance(a, str) for a in algs)):
            raise PlanConfigError(f"{where}: key 'algorithms' must be a non-empty list of names")
        for a in algs:
            if a not in known:
                raise PlanConfigError(f"{where}: unknown algorithm {a!r} in 'algorithms'; "
                                      f"accepted: {', '.join(sorted(known))}")
        if len(set(algs)) != len(algs):
            raise PlanConfigError(f"{where}: key 'algorithms' lists a name twice: {algs}")
        values["algorithms"] = tuple(algs)
    ref = values.get("reference", "iwoa")
    if ref and ref not in values.get("algorithms", PlanStudy.algorithms):
        raise PlanConfigError(f"{where}: key 'reference' = {ref!r} is not among 'algorithms'")
    cost_raw = raw.get("cost", {})
    if not isinstance(cost_raw, dict):
        raise PlanConfigError(f"{where}: key 'cost' must be a table")
    cost = {}
    for key, value in cost_raw.items():
        if key not in _COST_KEYS:
            raise PlanConfigError(f"{where}: unknown key {key!r} in [cost]; accepted: "
                                  f"{', '.join(_COST_KEYS)}")
        if not _ok(value, float):
            raise PlanConfigError(f"{where}: key 'cost.{key}' must be a finite number; got "
                                  f"{value!r}")
        if key.endswith("_deg"):
            cost[key[:-4]] = math.radians(float(value))
        else:
            cost[key] = float(value)
    try:
        check_cost_params(CostParams(**cost))
    except ValueError as err:
        raise PlanConfigError(f"{where}: [cost]: {err}") from None
    values["cost"] = tuple(sorted(cost.items()))
    if "tasks" in raw:
        t = raw["tasks"]
        if not isinstance(t, dict):
            raise PlanConfigError(f"{where}: key 'tasks' must be a table")
        for key in t:
            if key not in _TASK_KEYS:
                raise PlanConfigError(f"{where}: unknown key {key!r} in [tasks]; accepted: "
                                      f"{', '.join(_TASK_KEYS)}")
        ts = TaskSettings(**t)
        if not (_ok(ts.count, int) and 1 <= ts.count <= 100_000):
            raise PlanConfigError(f"{where}: key 'tasks.count' must be an integer in [1, 100000]")
        if not (_ok(ts.num_trials, int) and 1 <= ts.num_trials <= 10_000):
            raise PlanConfigError(f"{where}: key 'tasks.num_trials' must be an integer in "
                                  "[1, 10000]")
        if ts.algorithm not in known or ts.algorithm == "astar":
            raise PlanConfigError(f"{where}: key 'tasks.algorithm' must be a population "
                                  f"algorithm; got {ts.algorithm!r}")
        values["tasks"] = ts
    if "flight" in raw:
        fl = raw["flight"]
        if not isinstance(fl, dict):
            raise PlanConfigError(f"{where}: key 'flight' must be a table")
        for key, value in fl.items():
            if key not in _FLIGHT_KEYS:
                raise PlanConfigError(f"{where}: unknown key {key!r} in [flight]; accepted: "
                                      f"{', '.join(_FLIGHT_KEYS)}")
            if key == "payloads":
                if (not isinstance(value, list) or not value
                        or not all(_ok(v, float) and v >= 0 for v in value)):
                    raise PlanConfigError(f"{where}: key 'flight.payloads' must be a non-empty "
                                          "list of masses >= 0 (kg)")
            elif key != "vehicle" and not _ok(value, float):
                raise PlanConfigError(f"{where}: key 'flight.{key}' must be a finite number")
        fs = FlightStudy(**{k: (tuple(float(x) for x in v) if k == "payloads" else
                                (v if k == "vehicle" else float(v))) for k, v in fl.items()})
        try:
            fs.settings()
        except ValueError as err:
            raise PlanConfigError(f"{where}: [flight]: {err}") from None
        values["flight"] = fs
    study = PlanStudy(scene_raw=raw["scene"], source=where, **values)
    try:
        parse_scene(study.scene_raw, f"{where}: [scene]")
        study.path_config  # noqa: B018  (validates the waypoint / sample counts)
    except (SceneError, ValueError) as err:
        raise PlanConfigError(str(err)) from None
    return study


# ----------------------------------------------------------------------------------------------
# Running and resuming


_FIELDS = PathTerms._fields


def _cell_file(out: Path, name: str) -> Path:
    return out / "cells" / f"{name}.npz"


def _save(path: Path, res: planning.PlanResult, fingerprint: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"fingerprint": np.array(fingerprint), "waypoints": res.waypoints,
               "samples": res.samples, "curves": res.curves, "found": res.found,
               "compile_s": np.array(res.compile_s), "run_s": np.array(res.run_s),
               "grid_length": np.array(np.nan if res.grid_length is None else res.grid_length),
               "opt_level": np.array(res.opt_level),
               "compile_source": np.array(res.compile_source)}
    payload.update({f"t_{k}": np.asarray(getattr(res.terms, k)) for k in _FIELDS})
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".npz")
    os.close(fd)
    try:
        np.savez(tmp, **payload)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _load(path: Path, name: str, fingerprint: str, level: int) -> planning.PlanResult | None:
    """An earlier run's plans, or None: missing, damaged, another config, or compiled at
    another XLA optimisation level than this run would use (never mixed)."""
    if not path.exists():
        return None
    try:
        with np.load(path) as z:
            if str(z["fingerprint"]) != fingerprint or int(z["opt_level"]) != level:
                return None
            terms = PathTerms(*(z[f"t_{k}"] for k in _FIELDS))
            return planning.PlanResult(algorithm=name, waypoints=z["waypoints"],
                                       samples=z["samples"], terms=terms, curves=z["curves"],
                                       found=z["found"], compile_s=float(z["compile_s"]),
                                       run_s=float(z["run_s"]),
                                       grid_length=None if np.isnan(z["grid_length"])
                                       else float(z["grid_length"]),
                                       opt_level=level,
                                       compile_source=str(z["compile_source"]))
    except (OSError, ValueError, KeyError):  # damaged: recompute, never trust
        return None


def _random_tasks(scene: Scene, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` valid (start, goal) pairs, uniform in the box (3-D: in the band), seeded."""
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
        if host_clearance(scene, full)[0] >= 2.0 * safety:
            out.append(p)
            if len(out) == 2 * count:
                break
    if len(out) < 2 * count:
        raise SceneError(f"could not draw {count} valid tasks in scene {scene.name!r}")
    pts = np.asarray(out)
    return pts[0::2], pts[1::2]


def run_plan(study: PlanStudy, out: str | Path, *, force: bool = False,
             progress: Callable[[str], None] | None = None) -> Path:
    """Run every algorithm of the study (resuming finished ones), write the outputs."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with jax.enable_x64(study.dtype == "float64"):
        scene = parse_scene(study.scene_raw, f"{study.source}: [scene]",
                            dtype=np.float64 if study.dtype == "float64" else np.float32)
        fp = study.fingerprint(planning_only=True)
        results: dict[str, planning.PlanResult] = {}
        for name in study.algorithms:
            path = _cell_file(out, name)
            level = (planning.astar_level(study.compile) if name == "astar" else
                     planning.plan_level(study.compile, study.num_trials, study.num_steps,
                                         study.population_size, study.path_config))
            res = None if force else _load(path, name, fp, level)
            if progress:
                progress(name + (" (resumed)" if res is not None else ""))
            if res is None:
                if name == "astar":
                    res = planning.plan_astar(scene, config=study.path_config,
                                              cost=study.cost_params, cell=study.astar_cell,
                                              margin=study.astar_margin, dtype=study.dtype,
                                              compile=study.compile)
                else:
                    res = planning.plan(name, scene, config=study.path_config,
                                        cost=study.cost_params,
                                        population_size=study.population_size,
                                        num_steps=study.num_steps, num_trials=study.num_trials,
                                        seed=study.seed, dtype=study.dtype,
                                        compile=study.compile)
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
    elapsed = time.perf_counter() - started
    return _write_outputs(study, scene, results, opt, tasks, out, elapsed, flights)


def flight_steps(study: PlanStudy, names) -> list[str]:
    """Progress labels of the flight checks: every planner's paths (one batch), then the
    reference planner's best path under each payload."""
    return [f"flying the paths of {len(list(names))} planners",
            f"flying {study.reference}'s best path with each payload"]


def count_steps(study: PlanStudy) -> int:
    """How many times :func:`run_plan` calls its ``progress`` (resumed steps included)."""
    n = len(study.algorithms) + (1 if study.tasks is not None else 0)
    if study.flight is not None:
        n += len(flight_steps(study, study.algorithms))
    return n


_REPORT_FIELDS = ("max_error", "rms_error", "max_tilt", "saturated_fraction", "min_clearance",
                  "collision", "crashed", "reached", "flight_time", "energy", "planned_time")


def _run_flights(study, scene, results, out, fp, force, progress):
    """Fly every trial's path of every planner (one compiled call per planner), and IWOA's
    best path under each payload; cached in ``DIR/cells/_flights.npz``."""
    from jiwoa.dynamics import feasibility
    path = out / "cells" / "_flights.npz"
    if not force and path.exists():
        try:
            with np.load(path) as z:
                if str(z["fingerprint"]) == fp:
                    if progress:
                        for label in flight_steps(study, results):
                            progress(f"{label} (resumed)")
                    return {k: z[k] for k in z.files if k != "fingerprint"}
        except (OSError, ValueError, KeyError):
            pass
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
        for k in _REPORT_FIELDS:
            data[f"{name}/{k}"] = np.asarray(getattr(rep, k))[part]
    ref = study.reference if study.reference in results else next(iter(results))
    best = _best_trial(results[ref])
    if best is not None:
        if progress:
            progress(labels[1])
        masses = [float(m) for m in study.flight.payloads]
        flown = masses if 0.0 in masses else [0.0] + masses   # payload 0: the drawn flight
        flights_p, reference, sweep_all = feasibility.payload_flights(
            results[ref].samples[best], scene, flown, settings=settings, num_steps=steps,
            compile=study.compile)
        flight = jax.tree_util.tree_map(lambda a: a[flown.index(0.0)], flights_p)
        data["best/time"] = np.asarray(flight.time)
        data["best/flown"] = np.asarray(flight.position)
        data["best/planned"] = np.asarray(reference.position)
        data["best/euler"] = np.asarray(flight.euler)
        data["best/rotor_command"] = np.asarray(flight.rotor_command)
        keep = np.asarray([flown.index(m) for m in masses])
        sweep = jax.tree_util.tree_map(lambda a: np.asarray(a)[keep], sweep_all)
        data["payload/mass"] = np.asarray(study.flight.payloads)
        for k in _REPORT_FIELDS:
            data[f"payload/{k}"] = np.asarray(getattr(sweep, k))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".npz")
    os.close(fd)
    try:
        np.savez(tmp, fingerprint=np.array(fp), **data)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return data


def _flight_summary(flights, name, success):
    g = {k: np.asarray(flights[f"{name}/{k}"]) for k in _REPORT_FIELDS}
    ok = g["reached"] & ~g["crashed"] & ~g["collision"]
    both = ok & success
    def mean(v, mask):
        return float(np.mean(v[mask])) if mask.any() else None
    return {"flyable_rate": float(ok.mean()),
            "flyable_of_feasible": float(both.sum() / max(success.sum(), 1)),
            "crash_rate": float(g["crashed"].mean()),
            "collision_rate": float(g["collision"].mean()),
            "flight_time_mean": mean(g["flight_time"], ok),
            "planned_time_mean": mean(g["planned_time"], ok),
            "max_error_median": float(np.median(g["max_error"])),
            "rms_error_median": float(np.median(g["rms_error"])),
            "max_tilt_deg": float(np.degrees(np.max(g["max_tilt"]))),
            "saturated_fraction_mean": float(np.mean(g["saturated_fraction"])),
            "min_clearance": float(np.min(g["min_clearance"])),
            "energy_mean": mean(g["energy"], ok),
            "seconds": float(flights[f"{name}/seconds"])}


def _run_tasks(study, scene, out, fp, force, progress):
    ts = study.tasks
    path = out / "cells" / "_tasks.json"
    if not force and path.exists():
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            if data.get("fingerprint") == fp:
                if progress:
                    progress(f"{ts.count} tasks x {ts.num_trials} trials (resumed)")
                return data
        except (OSError, ValueError):
            pass
    if progress:
        progress(f"{ts.count} tasks x {ts.num_trials} trials")
    starts, goals = _random_tasks(scene, ts.count, ts.seed)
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
    report.atomic_write_json(path, data)
    return data


# ----------------------------------------------------------------------------------------------
# Summaries and outputs


def summarise(res: planning.PlanResult, num_steps: int) -> dict:
    """Per-algorithm figures: success, length, cost, smoothness, time (see REPORT.md)."""
    t = res.terms
    ok = res.success
    length = np.asarray(t.length, dtype=np.float64)
    good = length[ok]
    conv = analysis.convergence_iteration(res.curves) if res.curves.shape[1] > 1 else \
        np.zeros(res.num_trials, dtype=np.int64)
    steps = res.curves.shape[1]
    t_conv = res.seconds_per_plan * (np.asarray(conv, dtype=np.float64) + 1) / steps
    turn = np.degrees(np.asarray(t.max_turn, dtype=np.float64))
    mean_turn = np.degrees(np.asarray(t.mean_turn, dtype=np.float64))
    out = {
        "trials": res.num_trials,
        "success_rate": float(ok.mean()),
        "found_rate": float(res.found.mean()),
        "violated": {k: float(np.mean(np.asarray(getattr(t, k)) > 0))
                     for k in ("collision", "band", "bounds", "turn", "pitch")},
        "length_all": analysis.summary(length),
        "length_feasible": analysis.summary(good) if good.size else None,
        "cost": analysis.summary(np.asarray(t.cost, dtype=np.float64)),
        "threat": float(np.mean(t.threat)), "altitude": float(np.mean(t.altitude)),
        "mean_turn_deg": float(np.mean(mean_turn[ok])) if ok.any() else None,
        "max_turn_deg": float(np.max(turn[ok])) if ok.any() else None,
        "max_pitch_deg": float(np.max(np.degrees(np.asarray(t.max_pitch))[ok]))
        if ok.any() else None,
        "min_clearance": float(np.min(t.min_clearance)),
        "seconds_per_plan": res.seconds_per_plan, "compile_s": res.compile_s,
        "run_s": res.run_s, "opt_level": res.opt_level, "compile_source": res.compile_source,
        "convergence_step_median": float(np.median(conv)),
        "grid_path_length": res.grid_length,
        "seconds_to_converge_mean": float(np.mean(t_conv)),
    }
    return out


def _reduction(ref: dict, other: dict) -> dict:
    """IWOA's distance and time reductions against another planner (percent of the other)."""
    def pct(a, b):
        return None if a is None or b is None or b == 0 else 100.0 * (b - a) / b
    lr = (ref["length_feasible"] or {}).get("mean")
    lo = (other["length_feasible"] or {}).get("mean")
    return {"distance_pct": pct(lr, lo),
            "time_pct": pct(ref["seconds_to_converge_mean"], other["seconds_to_converge_mean"]),
            "plan_time_pct": pct(ref["seconds_per_plan"], other["seconds_per_plan"])}


def _best_trial(res: planning.PlanResult) -> int | None:
    ok = res.success
    if not ok.any():
        return None
    cost = np.where(ok, np.asarray(res.terms.cost, dtype=np.float64), np.inf)
    return int(np.argmin(cost))


def _write_outputs(study, scene, results, opt, tasks, out: Path, elapsed: float,
                   flights=None) -> Path:
    from jiwoa import plotting

    summaries = {n: summarise(r, study.num_steps) for n, r in results.items()}
    if flights is not None:
        for n, r in results.items():
            summaries[n]["flight"] = _flight_summary(flights, n, r.success)
    ref = study.reference
    reductions = {n: _reduction(summaries[ref], s) for n, s in summaries.items()
                  if ref in summaries and n != ref}
    paper = report.load_paper_tables().get("section_6_path_planning_reductions", {}).get(
        study.paper, {}) if study.paper else {}
    if opt is not None and opt["found"]:
        for n, s in summaries.items():
            lf = s["length_feasible"]
            s["optimum_ratio"] = None if lf is None else lf["mean"] / opt["length"]
            s["optimum_ratio_best"] = None if lf is None else lf["best"] / opt["length"]
    env = report.environment()
    data = {
        "config": study.resolved(),
        "environment": env,
        "dtype": study.dtype,
        "seed": study.seed,
        "wall_seconds": elapsed,
        "compile": {"mode": study.compile,
                    "opt_levels": {n: r.opt_level for n, r in results.items()},
                    "persistent_cache": str(compilation.cache_dir()) if compilation.cache_dir()
                    else None},
        "scene": scene_to_dict(scene),
        "summary": summaries,
        "reductions_vs": reductions,
        "paper": paper,
        "optimum": None if opt is None else {k: v for k, v in opt.items() if k != "points"}
        | {"points": np.asarray(opt["points"]).tolist()},
        "tasks": None if tasks is None else {k: v for k, v in tasks.items()
                                             if k not in ("starts", "goals", "fingerprint")},
        "algorithms": {n: _trials_json(r) for n, r in results.items()},
    }
    if flights is not None:
        data["flight"] = {
            "settings": dataclasses.asdict(study.flight),
            "num_steps": int(flights["num_steps"]),
            "trials": {n: {k: np.asarray(flights[f"{n}/{k}"]).tolist() for k in _REPORT_FIELDS}
                       for n in results},
            "payload": None if "payload/mass" not in flights else
            {k: np.asarray(flights[f"payload/{k}"]).tolist() for k in ("mass",) + _REPORT_FIELDS},
        }
        for n in results:
            data["algorithms"][n]["flight"] = data["flight"]["trials"][n]
    report.atomic_write_json(out / "plan.json", data)
    best = {n: (r.samples[i] if (i := _best_trial(r)) is not None else None)
            for n, r in results.items()}
    plotting.paths_figure(out / "paths.png", scene, best,
                          None if opt is None else opt["points"], title=study.name)
    if scene.ndim == 3:
        plotting.paths3d_figure(out / "paths3d.png", scene, best, title=study.name)
    curves = {n: r.curves for n, r in results.items() if r.curves.shape[1] > 1}
    plotting.cost_curves_figure(out / "convergence.png", curves, title=study.name)
    if flights is not None and "best/flown" in flights:
        from jiwoa.dynamics.reference import ned_to_scene
        plotting.flight_figure(out / "flight.png", scene,
                               ned_to_scene(flights["best/planned"]),
                               ned_to_scene(flights["best/flown"]), flights["best/time"],
                               flights["best/euler"], flights["best/rotor_command"],
                               title=f"{study.name}: {study.reference}'s best path, flown")
    report.atomic_write_text(out / "REPORT.md", _markdown(study, scene, summaries, reductions,
                                                           paper, opt, tasks, env, elapsed,
                                                           flights))
    return out / "REPORT.md"


def _trials_json(res: planning.PlanResult) -> dict:
    t = res.terms
    return {
        "compile_s": res.compile_s, "run_s": res.run_s,
        "opt_level": res.opt_level, "compile_source": res.compile_source,
        "seconds_per_plan": res.seconds_per_plan,
        "found": res.found.tolist(),
        "feasible": np.asarray(t.feasible).tolist(),
        "terms": {k: np.asarray(getattr(t, k), dtype=np.float64).tolist()
                  for k in _FIELDS if k != "feasible"},
        "waypoints": np.round(res.waypoints.astype(np.float64), 6).tolist(),
        "samples": np.round(res.samples.astype(np.float64), 5).tolist(),
        "curve_median": np.median(res.curves, axis=0).tolist(),
    }


def _f(v, digits=3):
    """Plain decimals for ordinary magnitudes (``digits`` after the point), E-notation else."""
    if v is None:
        return "-"
    v = float(v)
    if v == 0 or (1e-3 <= abs(v) < 1e6):
        return f"{v:.{digits}f}"
    return report.fmt(v, digits)


def _markdown(study, scene, summaries, reductions, paper, opt, tasks, env, elapsed,
              flights=None) -> str:
    nd = scene.ndim
    ncyl = int(np.sum(scene.cylinder_mask))
    nsph = int(np.sum(scene.sphere_mask))
    lines = [f"# Path planning: {study.name}", ""]
    if study.description:
        lines += [study.description, ""]
    lines += [
        f"Scene `{scene.name}` ({scene.kind}, {nd}-D): box "
        f"{np.asarray(scene.lower)[:nd].tolist()}..{np.asarray(scene.upper)[:nd].tolist()}, "
        f"start {np.asarray(scene.start)[:nd].tolist()}, goal "
        f"{np.asarray(scene.goal)[:nd].tolist()}, safety radius {float(scene.safety_radius)}, "
        f"{ncyl} {'circles' if nd == 2 else 'cylinders'}, {nsph} spheres"
        + (", terrain with %d peaks" % int(np.sum(scene.terrain.peak_mask))
           if scene.has_terrain else "") + ".",
        "",
        f"{study.num_trials} trials per population algorithm (population {study.population_size}, "
        f"{study.num_steps} steps, {study.num_waypoints} waypoints, {study.num_samples} spline "
        f"samples, frame `{study.frame}`, {study.dtype}, seed {study.seed}); A* is "
        "deterministic (one plan). Wall time of this run "
        f"{elapsed:.1f} s. Environment: " + ", ".join(f"{k} {v}" for k, v in env.items()), "",
        "## Per algorithm", "",
        "Success = collision-free (certified segment clearance >= safety radius) and within every "
        "constraint (altitude band, turning and pitch limits, box). Lengths over the successful "
        "trials; smoothness = turning angle at the waypoints (mean over waypoints and successful "
        "trials; maximum over them). Seconds per plan = batch wall time / trials, compilation "
        "apart; time to converge = seconds per plan x (first step within 1e-3 of the final "
        "cost) / steps. Compile s: seconds to compile (or load from the persistent cache) "
        f"the planner's program, at the XLA level chosen by `compile = \"{study.compile}\"` "
        "(fast = 2, full = 3).", ""]
    header = ["algorithm", "success", "length mean", "std", "best", "median cost",
              "mean turn (deg)", "max turn (deg)", "s / plan", "s to converge", "compile s"]
    if opt is not None and opt["found"]:
        header.insert(5, "length / optimum")
    rows = []
    for n, s in summaries.items():
        lf = s["length_feasible"] or {}
        row = [PAPER_NAMES.get(n, n), f"{100 * s['success_rate']:.0f}%", _f(lf.get("mean"), 2),
               _f(lf.get("std"), 2), _f(lf.get("best"), 2), _f(s["cost"]["median"], 2),
               _f(s["mean_turn_deg"], 1), _f(s["max_turn_deg"], 1),
               _f(s["seconds_per_plan"], 4), _f(s["seconds_to_converge_mean"], 4),
               f"{_f(s['compile_s'], 2)} ({compilation.level_name(s['opt_level'])}"
               + (", cache)" if s["compile_source"] == "cache" else ")")]
        if opt is not None and opt["found"]:
            row.insert(5, _f(s.get("optimum_ratio"), 3))
        rows.append(row)
    lines += [report.markdown_table(header, rows), ""]
    if "astar" in summaries:
        s = summaries["astar"]
        gl = s.get("grid_path_length")
        lines += [("A*'s grid path itself (polyline of cell centres) has length "
                   f"{gl:.2f}; the row above scores the spline through its {study.num_waypoints} "
                   "resampled waypoints." if gl is not None and math.isfinite(gl)
                   else "A* found no grid path (the inflated obstacles close the way)."), ""]
    lines += ["Failed constraints (fraction of trials):", ""]
    vk = ("collision", "band", "bounds", "turn", "pitch")
    lines += [report.markdown_table(["algorithm"] + list(vk) + ["min clearance"],
                                    [[PAPER_NAMES.get(n, n)]
                                     + [f"{100 * s['violated'][k]:.0f}%" for k in vk]
                                     + [_f(s["min_clearance"], 3)]
                                     for n, s in summaries.items()]), ""]
    if opt is not None:
        if opt["found"]:
            lines += [f"Reference optimum: the exact shortest collision-free path around the "
                      f"circles inflated by the safety radius (tangent visibility graph, "
                      f"{opt['num_nodes']} nodes, {opt['seconds']:.3f} s) has length "
                      f"{opt['length']:.4f}; `length / optimum` is each algorithm's mean "
                      "feasible length over it. (The optimum ignores the turning limit and "
                      "threat cost, so no planner can go below 1.)", ""]
        else:
            lines += ["Reference optimum: no collision-free path exists around the inflated "
                      "circles.", ""]
    if reductions:
        ref = PAPER_NAMES.get(study.reference, study.reference)
        lines += [f"## {ref}'s reductions against each planner", "",
                  "distance = 100 (L_other - L_ref) / L_other with L the mean feasible length; "
                  "time = the same with the mean time to converge (the paper's 'computation "
                  "time'; every population algorithm spends the same evaluations, so the time "
                  "per plan differs only by overheads: also shown). The paper's Section 6 "
                  "figures beside.", ""]
        vs = paper.get("vs", {})
        rows = []
        for n, r in reductions.items():
            p = vs.get(PAPER_NAMES.get(n, n), {})
            rows.append([PAPER_NAMES.get(n, n), _f(r["distance_pct"], 2),
                         _f(p.get("distance_pct"), 2), _f(r["time_pct"], 2),
                         _f(p.get("time_pct"), 2), _f(r["plan_time_pct"], 2)])
        shown = {PAPER_NAMES.get(n, n) for n in reductions}
        for label, p in list(vs.items()) + ([("average", paper["average"])]
                                            if "average" in paper else []):
            if label not in shown:  # the paper's figure, for a planner this study did not run
                rows.append([f"{label} (not run)" if label != "average" else "paper's average",
                             "-", _f(p.get("distance_pct"), 2), "-", _f(p.get("time_pct"), 2),
                             "-"])
        lines += [report.markdown_table(
            ["vs", "distance % (jiwoa)", "distance % (paper)", "time % (jiwoa)",
             "time % (paper)", "time per plan %"], rows), ""]
        if "notes" in paper:
            lines += [f"Paper's notes: {paper['notes']}", ""]
    if tasks is not None:
        lines += ["## Many tasks at once", "",
                  f"{tasks['count']} random pick tasks (start, goal) x {tasks['num_trials']} "
                  f"trials of {PAPER_NAMES.get(tasks['algorithm'], tasks['algorithm'])} in ONE "
                  f"compiled call (the (task, trial) pairs vmapped in chunks of {planning.TASK_CHUNK}): "
                  f"**{tasks['plans_per_second']:.1f} plans per second** "
                  f"({tasks['run_s']:.2f} s after {tasks['compile_s']:.2f} s of compilation); "
                  f"{100 * tasks['success_rate']:.0f}% of the plans feasible, "
                  f"{100 * tasks['tasks_solved']:.0f}% of the tasks with at least one feasible "
                  "plan.", ""]
    if flights is not None:
        fs = study.flight
        lines += ["## Flight check (section 5.3)", "",
                  f"Every planned path of every planner flown by the `{fs.vehicle}` quadrotor "
                  f"with the cascaded PID at {fs.rate_hz:.0f} Hz ({int(flights['num_steps'])} "
                  f"steps), along a reference at {fs.speed} m/s and {fs.accel} m/s^2 "
                  "(trapezoidal speed profile by arc length). Flyable = reached the goal within "
                  f"{fs.goal_tolerance} m, no crash, flown clearance >= safety radius. "
                  "Flight time to the goal over flyable flights (the paper's minimal-flight-"
                  "time objective); clearance of the FLOWN path.", ""]
        header = ["algorithm", "flyable", "flyable (of feasible plans)", "crash",
                  "flight time (s)",
                  "planned (s)", "max error (m, median)", "max tilt (deg)", "saturated",
                  "min clearance (m)", "energy (J)", "s (all flights)"]
        rows = []
        for n, s in summaries.items():
            f = s["flight"]
            rows.append([PAPER_NAMES.get(n, n), f"{100 * f['flyable_rate']:.0f}%",
                         f"{100 * f['flyable_of_feasible']:.0f}%",
                         f"{100 * f['crash_rate']:.0f}%", _f(f["flight_time_mean"], 2),
                         _f(f["planned_time_mean"], 2), _f(f["max_error_median"], 3),
                         _f(f["max_tilt_deg"], 1), f"{100 * f['saturated_fraction_mean']:.1f}%",
                         _f(f["min_clearance"], 3), _f(f["energy_mean"], 1),
                         _f(f["seconds"], 2)])
        lines += [report.markdown_table(header, rows), ""]
        if "payload/mass" in flights:
            ref = PAPER_NAMES.get(study.reference, study.reference)
            lines += [f"Payload sweep on {ref}'s best path (one vmap over the masses; the "
                      "controller knows the loaded mass):", ""]
            rows = []
            for i, m in enumerate(np.asarray(flights["payload/mass"])):
                ok = (flights["payload/reached"][i] and not flights["payload/crashed"][i]
                      and not flights["payload/collision"][i])
                rows.append([f"{m:g}", "yes" if ok else "no",
                             _f(float(flights["payload/flight_time"][i]), 2),
                             _f(float(flights["payload/max_error"][i]), 3),
                             _f(float(np.degrees(flights["payload/max_tilt"][i])), 1),
                             f"{100 * float(flights['payload/saturated_fraction'][i]):.1f}%",
                             _f(float(flights["payload/energy"][i]), 1)])
            lines += [report.markdown_table(["payload (kg)", "flyable", "flight time (s)",
                                             "max error (m)", "max tilt (deg)", "saturated",
                                             "energy (J)"], rows), "",
                      "![flight](flight.png)", ""]
    lines += ["## Figures", "", "![paths](paths.png)", ""]
    if nd == 3:
        lines += ["![paths 3-D](paths3d.png)", ""]
    lines += ["![convergence](convergence.png)", "",
              "## Notes", "",
              f"- Decision vector (frame `{study.frame}`, spline `{study.spline}`): "
              "`perpendicular` = each waypoint on the normal plane of the straight start-goal "
              "line at i/(n+1) of the way, the optimiser choosing its offsets (so the origin of "
              "the search box is the straight line). Every algorithm sees the same problem and "
              "starts from the same uniform population of trial i (IWOA: Tent).",
              "- Cost: section 5.5's threat, length and altitude terms with the AHP weights; "
              "constraint violations as penalties (jiwoa.uav.path); jiwoa documents "
              "its readings of the garbled formulas (turning and pitch angles, 1 - cos in the "
              "altitude cost).",
              "- A*: grid / voxel A* on the occupancy grid with obstacles inflated by the safety "
              "radius, a margin (`astar_margin`, default the cost's d_min) and half a cell "
              "diagonal; its path is resampled evenly by arc length to the same number of "
              "waypoints and scored with the same spline and cost (the spline cuts the grid "
              "path's corners, hence the margin).", ""]
    return "\n".join(lines)
