"""Plan files (TOML) of `jiwoa plan`: reading and validating them before anything is compiled.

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
    frame = "perpendicular"      # or "line", "absolute", "spherical" (jiwoa.uav.path.decode)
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

    [refine]                     # optional: gradient refinement of every trial's best path
    top_k = 1                    # (jiwoa.uav.refine.RefineConfig; the population planners)
    steps = 20
    method = "ladder"            # L-BFGS, fixed line search; or "lbfgs" (zoom search), "adam"
    restarts = 16                # descents around each trial still infeasible (0: none)

    [flight]                     # optional: fly the paths (jiwoa.dynamics.feasibility)
    speed = 5.0
    payloads = [0.0, 0.5]
    drag = 0.4                   # 1/s, the airframe's drag on the airspeed, every flight
    drag_model = "airspeed"      # or "wind_push" (the earlier model: earlier numbers)
    monte_carlo = 20             # robust check: seeds per chosen path (0 = off); then
    wind = [3.0, 0.0]            # m/s, scene axes x, y(, z up)
    gust_sigma = 1.0             # m/s, OU gusts (jiwoa.dynamics.disturbance)
    gust_tau = 2.0               # s (> 0)
    position_noise = 0.05        # m; also velocity_noise (m/s), attitude_noise_deg,
    attitude_noise_deg = 0.5     # rate_noise_deg (deg/s), monte_carlo_seed

    [scene]
    kind = "2d"
    ...

A ``[scene.dem] path`` (an elevation model) is relative to the plan file's folder; the study
keeps it absolute, and its fingerprint holds the file's SHA-256 (a changed raster is a new
study). Errors name the file, the key and what is accepted. A number must be finite: TOML's ``inf`` and
``nan`` are rejected (:mod:`jiwoa.experiments.toml_values`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path
from typing import Any

from jiwoa import algorithms, compilation
from jiwoa.dynamics.disturbance import DEFAULT_DRAG, Disturbance
from jiwoa.dynamics.rollout import DRAG_MODELS
from jiwoa.dynamics.feasibility import FlightSettings
from jiwoa.dynamics.reference import scene_to_ned
from jiwoa.experiments import cells
from jiwoa.experiments.toml_values import check_value, read_toml, value_ok
from jiwoa.uav.path import FRAMES, CostParams, PathConfig, check_cost_params
from jiwoa.uav.refine import RefineConfig, check_refine
from jiwoa.uav.scene import SceneError, parse_scene

__all__ = ["PlanStudy", "FlightStudy", "TaskSettings", "load_plan", "parse_plan",
           "PlanConfigError", "PAPER_KEYS", "GRID_ASTAR", "is_grid_astar", "label"]

# Grid/voxel A* on the scene (jiwoa.uav.grid), the paper's A* planner. Its old name in plan
# files, "astar", is kept as an alias; the registry's "astar" (the lattice search on benchmark
# functions) is a different algorithm and is called "lattice" here.
GRID_ASTAR = "grid_astar"
GRID_ASTAR_NAMES = (GRID_ASTAR, "astar")


def is_grid_astar(name: str) -> bool:
    """True for the grid A* planner's names in a plan file ("grid_astar", alias "astar")."""
    return name in GRID_ASTAR_NAMES


def label(name: str) -> str:
    """The report label of a planner: the spec's label (IWOA, ...), "A*" for grid A*."""
    if is_grid_astar(name):
        return "A*"
    return algorithms.label(name) if algorithms.is_known(name) else name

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
    # the robust check (jiwoa.dynamics.disturbance; not in the paper): monte_carlo seeds of
    # wind (scene axes x, y[, z up], m/s), OU gusts and sensor noise on each chosen path
    wind: tuple = (0.0, 0.0, 0.0)
    gust_sigma: float = 0.0        # m/s
    gust_tau: float = 1.0          # s (Disturbance's default)
    drag: float = DEFAULT_DRAG     # 1/s, the airframe's linear drag on the airspeed
    drag_model: str = "airspeed"   # or "wind_push" (the earlier model: earlier numbers)
    position_noise: float = 0.0    # m
    velocity_noise: float = 0.0    # m/s
    attitude_noise_deg: float = 0.0
    rate_noise_deg: float = 0.0    # deg/s
    monte_carlo: int = 0           # seeds per chosen path; 0 = off
    monte_carlo_seed: int = 0

    def settings(self) -> FlightSettings:
        return FlightSettings(vehicle=self.vehicle, speed=self.speed, accel=self.accel,
                              dt=1.0 / self.rate_hz, goal_tolerance=self.goal_tolerance,
                              altitude=self.altitude, drag=float(self.drag),
                              drag_model=self.drag_model)

    def disturbance(self) -> Disturbance:
        """The Monte Carlo check's disturbance, NED (the wind from scene axes)."""
        wind = tuple(self.wind) + (0.0,) * (3 - len(self.wind))
        return Disturbance(wind=tuple(float(w) for w in scene_to_ned(wind)),
                           gust_sigma=self.gust_sigma, gust_tau=self.gust_tau,
                           position_noise=self.position_noise,
                           velocity_noise=self.velocity_noise,
                           attitude_noise=math.radians(self.attitude_noise_deg),
                           rate_noise=math.radians(self.rate_noise_deg))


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
    refine: RefineConfig | None = None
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
        if d["refine"] is None:     # studies without refinement keep their old fingerprint
            d.pop("refine")
        else:
            d["refine"] = self.refine._asdict()
        if self.flight is not None and not self.flight.monte_carlo:
            # without the Monte Carlo check its keys change nothing (older cells stay valid)
            d["flight"] = {k: v for k, v in d["flight"].items()
                           if k in _FLIGHT_KEYS[:_EVERY_FLIGHT]}
        dem = self.scene_raw.get("dem") if isinstance(self.scene_raw, dict) else None
        if isinstance(dem, dict) and isinstance(dem.get("path"), str):
            raster = Path(dem["path"])
            if raster.is_file():
                d["dem_sha256"] = hashlib.sha256(raster.read_bytes()).hexdigest()
        d["cost"] = self.cost_params._asdict()
        kind = self.scene_raw.get("kind") if isinstance(self.scene_raw, dict) else None
        if kind in ("terrain", "dem"):   # the ground distance's reading (jiwoa.uav.ground_bound)
            d["ground_bound"] = self.scene_raw.get("ground_bound", "local")
        return d

    def fingerprint(self, planning_only: bool = False) -> str:
        """Hash of the resolved study; ``planning_only``: without the flight settings (the
        planners' cached cells stay valid when only ``[flight]`` changes)."""
        d = self.resolved()
        if planning_only:   # neither the flight settings nor the export origin change a plan
            d.pop("flight", None)
            d["scene_raw"] = {k: v for k, v in d["scene_raw"].items() if k != "origin"}
        return cells.fingerprint(d)


_TYPES = {"name": str, "description": str, "paper": str, "reference": str, "num_trials": int,
          "population_size": int, "num_steps": int, "seed": int, "dtype": str,
          "num_waypoints": int, "num_samples": int, "frame": str, "astar_cell": float,
          "astar_margin": float, "optimum": bool, "spline": str, "compile": str}
_KEYS = tuple(_TYPES) + ("algorithms", "cost", "tasks", "flight", "scene", "refine")
_FLIGHT_KEYS = ("vehicle", "speed", "accel", "rate_hz", "goal_tolerance", "altitude", "payloads",
                "drag", "drag_model", "wind", "gust_sigma", "gust_tau", "position_noise",
                "velocity_noise", "attitude_noise_deg", "rate_noise_deg", "monte_carlo",
                "monte_carlo_seed")
_EVERY_FLIGHT = 9                                 # the first keys act in every flight
_DISTURBANCE_KEYS = _FLIGHT_KEYS[_EVERY_FLIGHT:16]
_COST_KEYS = ("w_threat", "w_length", "w_altitude", "d_min", "max_turn_deg", "max_pitch_deg",
              "penalty", "infeasible", "margin")
_TASK_KEYS = ("count", "num_trials", "algorithm", "seed")


_RANGES = (("num_trials", 1, 100_000), ("population_size", 2, 65536),
           ("num_steps", 1, 1_000_000), ("seed", 0, 2**31 - 1), ("num_waypoints", 2, 256),
           ("num_samples", 4, 100_000))


def load_plan(path: str | Path) -> PlanStudy:
    """Read and validate a plan file; raise :class:`PlanConfigError` on any problem."""
    return parse_plan(read_toml(path, PlanConfigError), str(Path(path)), Path(path).parent)


def _absolute_dem(scene: Any, base_dir: Path | None) -> Any:
    """The scene table with a relative ``[dem] path`` made absolute (from ``base_dir``)."""
    if not isinstance(scene, dict) or not isinstance(scene.get("dem"), dict):
        return scene
    path = scene["dem"].get("path")
    if not isinstance(path, str) or not path or Path(path).expanduser().is_absolute():
        return scene
    full = (Path(base_dir) if base_dir is not None else Path(".")) / path
    return {**scene, "dem": {**scene["dem"], "path": str(full.resolve())}}


def parse_plan(raw: dict, where: str = "<plan>", base_dir: str | Path | None = None) -> PlanStudy:
    """Validate a parsed plan file (the scene too) before anything is compiled.
    ``base_dir``: the folder a relative ``[scene.dem] path`` is read from (the plan file's;
    default: the working directory)."""
    if not isinstance(raw, dict):
        raise PlanConfigError(f"{where}: must be a table")
    for key in raw:
        if key not in _KEYS:
            raise PlanConfigError(f"{where}: unknown key {key!r}; accepted: {', '.join(_KEYS)}")
    values: dict[str, Any] = {}
    for key, kind in _TYPES.items():
        if key in raw:   # a float must be finite: TOML's inf and nan are rejected
            values[key] = _check(raw[key], kind, key, where)
    values.setdefault("name", Path(where).stem)
    if "scene" not in raw:
        raise PlanConfigError(f"{where}: missing table [scene]")
    for key, low, high in _RANGES:
        if key in values:
            _check(values[key], int, key, where, low, high)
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
    known = set(algorithms.names()) | set(GRID_ASTAR_NAMES)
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
        value = _check(value, float, f"cost.{key}", where)
        if key.endswith("_deg"):
            cost[key[:-4]] = math.radians(value)
        else:
            cost[key] = value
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
        _check(ts.count, int, "tasks.count", where, 1, 100_000)
        _check(ts.num_trials, int, "tasks.num_trials", where, 1, 10_000)
        if ts.algorithm not in known or is_grid_astar(ts.algorithm):
            raise PlanConfigError(f"{where}: key 'tasks.algorithm' must be a population "
                                  f"algorithm; got {ts.algorithm!r}")
        values["tasks"] = ts
    if "refine" in raw:
        values["refine"] = _parse_refine(raw["refine"], where)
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
                        or not all(value_ok(v, float) and v >= 0 for v in value)):
                    raise PlanConfigError(f"{where}: key 'flight.payloads' must be a non-empty "
                                          "list of masses >= 0 (kg)")
            elif key == "wind":
                if (not isinstance(value, list) or len(value) not in (2, 3)
                        or not all(value_ok(v, float) for v in value)):
                    raise PlanConfigError(f"{where}: key 'flight.wind' must be a list of 2 or 3 "
                                          "finite numbers (m/s, scene axes x, y[, z up]); got "
                                          f"{value!r}")
            elif key == "drag":
                _check(value, float, "flight.drag", where, 0.0)
            elif key == "drag_model":
                if value not in DRAG_MODELS:
                    raise PlanConfigError(f"{where}: key 'flight.drag_model' must be one of "
                                          f"{', '.join(map(repr, DRAG_MODELS))}; got {value!r}")
            elif key == "monte_carlo":
                _check(value, int, "flight.monte_carlo", where, 0, 10_000)
            elif key == "monte_carlo_seed":
                _check(value, int, "flight.monte_carlo_seed", where, 0, 2**31 - 1)
            elif key == "gust_tau":
                if _check(value, float, "flight.gust_tau", where) <= 0:
                    raise PlanConfigError(f"{where}: key 'flight.gust_tau' must be > 0 (s); "
                                          f"got {value}")
            elif key in _DISTURBANCE_KEYS:
                _check(value, float, f"flight.{key}", where, 0.0)
            elif key != "vehicle":
                _check(value, float, f"flight.{key}", where)
        if not fl.get("monte_carlo", 0) and any(k in fl for k in _DISTURBANCE_KEYS):
            raise PlanConfigError(f"{where}: keys {', '.join(_DISTURBANCE_KEYS)} of [flight] "
                                  "act only in the Monte Carlo check: set flight.monte_carlo "
                                  "to the number of seeds (>= 1)")
        fs = FlightStudy(**{k: (tuple(float(x) for x in v) if k in ("payloads", "wind") else
                                v if k in ("vehicle", "drag_model", "monte_carlo",
                                           "monte_carlo_seed")
                                else float(v)) for k, v in fl.items()})
        try:
            fs.settings()
        except ValueError as err:
            raise PlanConfigError(f"{where}: [flight]: {err}") from None
        values["flight"] = fs
    study = PlanStudy(scene_raw=_absolute_dem(raw["scene"], base_dir), source=where, **values)
    try:
        parse_scene(study.scene_raw, f"{where}: [scene]")
        study.path_config  # noqa: B018  (validates the waypoint / sample counts)
    except (SceneError, ValueError) as err:
        raise PlanConfigError(str(err)) from None
    return study


def _parse_refine(t, where) -> RefineConfig:
    if not isinstance(t, dict):
        raise PlanConfigError(f"{where}: key 'refine' must be a table")
    for key in t:
        if key not in RefineConfig._fields:
            raise PlanConfigError(f"{where}: unknown key {key!r} in [refine]; accepted: "
                                  f"{', '.join(RefineConfig._fields)}")
    try:
        return check_refine(RefineConfig(**t))
    except (TypeError, ValueError) as err:
        raise PlanConfigError(f"{where}: [refine]: {err}") from None


def _check(value, kind, key, where, low=None, high=None):
    return check_value(value, kind, key, where=where, error=PlanConfigError, low=low, high=high)
