"""Mission export: a planner's chosen path as waypoint files for ground stations and GIS tools.

Frames. Scene coordinates are local East-North-Up metres (x east, y north, z up) about the
scene's ``origin = [lat_deg, lon_deg, alt_m]`` (:func:`jiwoa.uav.scene.scene_origin`), converted
exactly on the WGS-84 ellipsoid by :mod:`jiwoa.uav.geodesy`. The origin's altitude is a height
above mean sea level by default (``origin_datum = "amsl"``; ``"ellipsoid"`` for a raw GNSS
height), and ``geoid_undulation`` (metres, ``h = H + N``, read off a geoid model for the
origin) relates the two: :func:`jiwoa.uav.scene.scene_datum`, :class:`jiwoa.uav.geodesy.Datum`.
Each format gets the datum it is read in: QGroundControl and MAVLink read the home altitude as
above mean sea level, GeoJSON (RFC 7946) reads ellipsoidal heights; a height the datum cannot
give is not written as if it could (below). 2-D scenes fly in the plane z = 0 of the scene:
their paths are checked there and exported at local ``z = altitude_2d`` (default 1 m, the
flight altitude of 2-D plans in :class:`jiwoa.dynamics.feasibility.FlightSettings`; the plan
study passes its ``[flight]`` altitude).

Waypoints: the dense path is thinned within a cross-track tolerance and the thinned legs are
re-checked against the scene and the plan's limits as a vehicle flies them
(:mod:`jiwoa.uav.thinning`, whose names this module re-exports).

Formats (``FORMATS``; all need the origin except ``csv``, which leaves lat/lon/alt empty
without one):

* ``plan``: a QGroundControl plan file per planner (``<planner>.plan``, JSON: file version 1,
  mission version 2, empty ``geoFence`` and ``rallyPoints``). Items are ``SimpleItem``\\ s: one
  MAV_CMD_NAV_TAKEOFF (22) to the path's start, a MAV_CMD_NAV_WAYPOINT (16) per further
  waypoint up to the goal, then MAV_CMD_NAV_LAND (21) at the goal (altitude 0, which the
  autopilots ignore when landing). Frame 3, MAV_FRAME_GLOBAL_RELATIVE_ALT (QGroundControl's
  ``AltitudeMode`` 1, "relative"): altitudes relative to the home position, which is written as
  ``plannedHomePosition`` on the ground under the start (2-D: z = 0; terrain and elevation
  models: the ground; other 3-D kinds: the box's lower z), its altitude above mean sea level
  as QGroundControl reads it. Relative altitudes are differences of two heights a few hundred
  metres apart, the same in either datum. An ``"ellipsoid"`` origin needs
  ``geoid_undulation`` for this format (no mean-sea-level home otherwise: a ValueError).
* ``wpl``: the same mission as MAVLink's plain-text waypoint file (``<planner>.waypoints``,
  first line ``QGC WPL 110``, tab-separated ``INDEX CURRENT_WP COORD_FRAME COMMAND PARAM1..4
  LAT LON ALT AUTOCONTINUE``); item 0 is the home position (frame 0, MAV_FRAME_GLOBAL: its
  altitude above mean sea level; the same datum rule as ``plan``).
* ``geojson``: ``paths.geojson``, a FeatureCollection with one LineString per planner,
  coordinates ``[lon, lat, alt]``, properties ``planner``, ``trial``, ``length``, ``cost``,
  ``feasible``, ``clearance``, ``tolerance``, ``altitude``. ``alt`` is the ellipsoidal height
  RFC 7946 asks for where the datum gives it (an ellipsoidal origin, or an undulation given);
  an amsl origin without ``geoid_undulation`` writes heights above mean sea level instead, and
  says so in every feature's ``altitude`` property and in ``export.json``'s ``warnings``.
* ``csv``: ``waypoints.csv``, one row per exported waypoint: ``planner, index, x, y, z`` (local
  metres) ``, lat, lon, alt_amsl, alt_ellipsoid`` (degrees, degrees, metres above mean sea
  level, ellipsoidal metres; a height the datum cannot give, and all four without an origin,
  empty).

``export.json`` sums up each planner's export (trial, waypoint count, measured deviation,
certified clearance, turn, climb and band checks, refinements, files) and the datum.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

from jiwoa import report
from jiwoa.uav import geodesy
from jiwoa.uav.geodesy import Datum
from jiwoa.uav.path import CostParams
from jiwoa.uav.plan_result import PlanResult
from jiwoa.uav.scene import Scene, host_ground
from jiwoa.uav.thinning import (BAND_STEP, DEFAULT_TOLERANCE, MAX_HALVINGS, LegChecks, Thinning,
                                leg_checks, polyline_deviation, rdp, thin_certified)

__all__ = ["FORMATS", "GEODETIC_FORMATS", "DEFAULT_TOLERANCE", "MAX_HALVINGS", "parse_formats",
           "check_export", "rdp", "polyline_deviation", "thin_certified", "Thinning",
           "LegChecks", "leg_checks", "ExportedPath", "export_path", "home_point", "qgc_plan",
           "wpl_text", "geojson", "csv_text", "chosen_trial", "export_results", "BAND_STEP",
           "geojson_altitude", "ALTITUDE_ELLIPSOIDAL", "ALTITUDE_AMSL"]

FORMATS = ("plan", "wpl", "geojson", "csv")
GEODETIC_FORMATS = ("plan", "wpl", "geojson")
CMD_WAYPOINT, CMD_LAND, CMD_TAKEOFF = 16, 21, 22        # MAV_CMD_NAV_*
FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT = 0, 3          # MAV_FRAME_*
ALTITUDE_MODE_RELATIVE = 1                              # QGroundControl's AltMode "relative"
NO_ORIGIN = "scene has no origin: add origin = [lat, lon, alt] to [scene]"


def parse_formats(value: str | Sequence[str], name: str = "export") -> tuple[str, ...]:
    """``"plan,wpl"`` or ``["plan", "wpl"]`` -> the format names, each once, in order; a
    ValueError naming ``name`` and the accepted values otherwise."""
    names = ([t.strip() for t in value.split(",")] if isinstance(value, str)
             else [str(t) for t in value])
    names = [n for n in names if n]
    if not names:
        raise ValueError(f"no {name} format given; accepted: {', '.join(FORMATS)}")
    for n in names:
        if n not in FORMATS:
            raise ValueError(f"unknown {name} format {n!r}; accepted: {', '.join(FORMATS)}")
    return tuple(dict.fromkeys(names))


def check_export(formats, origin, tolerance: float = DEFAULT_TOLERANCE,
                 altitude_2d: float = 1.0,
                 datum: Datum | None = None) -> tuple[tuple[str, ...], np.ndarray | None]:
    """Validate an export request before anything is planned: the formats, ``tolerance``
    (metres, finite > 0), ``altitude_2d`` (metres, finite), the origin (required by every
    format but ``csv``) and its ``datum`` (default: mean sea level; an ellipsoidal origin
    needs its geoid undulation for the ``plan`` and ``wpl`` home altitude). Returns the
    formats and the origin (float64 ``[3]`` or None)."""
    datum = Datum() if datum is None else datum
    formats = parse_formats(formats)
    if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"export tolerance must be a finite number of metres > 0; "
                         f"got {tolerance!r}")
    if not (isinstance(altitude_2d, (int, float)) and math.isfinite(altitude_2d)):
        raise ValueError(f"export altitude_2d must be a finite number of metres; "
                         f"got {altitude_2d!r}")
    if origin is None:
        if any(f in GEODETIC_FORMATS for f in formats):
            raise ValueError(f"{NO_ORIGIN} (needed by the {', '.join(GEODETIC_FORMATS)} "
                             "exports; csv alone works without it)")
        return formats, None
    _check_home_datum(datum, [f for f in formats if f in ("plan", "wpl")])
    return formats, geodesy.check_origin(origin, "scene origin")


def _check_home_datum(datum: Datum, formats: Sequence[str]) -> None:
    """The ``plan`` and ``wpl`` files carry a home altitude above mean sea level: a ValueError
    where ``datum`` cannot give one."""
    if formats and not datum.amsl_known:
        raise ValueError(f"origin_datum = 'ellipsoid' needs geoid_undulation (metres, h = H + "
                         f"N) for the {', '.join(formats)} export: its home altitude is above "
                         "mean sea level")


# --------------------------------------------------------------------------- paths


class ExportedPath(NamedTuple):
    """One planner's exported path.

    local ``[K, 3]``: the waypoints in local metres (x east, y north, z up; 2-D scenes at
    ``z = altitude_2d``); geodetic ``[K, 3]`` (lat deg, lon deg, ellipsoidal m about
    ``datum.ellipsoidal_origin``: exact where ``datum.ellipsoidal_known``) or None without an
    origin; home ``[3]`` local metres (on the ground under the start); thinning:
    :class:`Thinning`; length, cost, feasible: the planner's terms of the dense path; datum:
    the origin's :class:`jiwoa.uav.geodesy.Datum`.
    """

    planner: str
    trial: int
    local: np.ndarray
    geodetic: np.ndarray | None
    home: np.ndarray
    thinning: Thinning
    tolerance: float
    safety_radius: float
    num_samples: int
    length: float
    cost: float
    feasible: bool
    datum: Datum = Datum()


def home_point(scene: Scene, start: Any) -> np.ndarray:
    """The home position (local metres) below ``start``: z = 0 in 2-D, else the ground under the
    start (:func:`jiwoa.uav.scene.host_ground`: the terrain, the elevation model, or the box's
    lower z in flat 3-D scenes)."""
    x, y = float(start[0]), float(start[1])
    if scene.ndim == 2:
        return np.array([x, y, 0.0])
    return np.array([x, y, float(host_ground(scene, x, y))])


def export_path(samples: Any, scene: Scene, origin: Any = None, *, planner: str = "path",
                trial: int = 0, tolerance: float = DEFAULT_TOLERANCE, altitude_2d: float = 1.0,
                length: float = math.nan, cost: float = math.nan,
                feasible: bool = True, limits: CostParams | None = None,
                datum: Datum | None = None) -> ExportedPath:
    """Thin and certify one dense path ``samples [M, ndim]`` (:func:`thin_certified`, against
    ``limits``' turn and climb limits, default :class:`jiwoa.uav.path.CostParams`) and convert
    its waypoints to geodetic coordinates about ``origin`` in ``datum`` (None: local only;
    default datum: mean sea level)."""
    datum = Datum() if datum is None else datum
    samples = np.asarray(samples, dtype=np.float64)
    th = thin_certified(samples, scene, tolerance, cost=limits)
    local = np.pad(samples[th.indices], ((0, 0), (0, 3 - samples.shape[1])))
    if scene.ndim == 2:
        local[:, 2] = altitude_2d
    home = home_point(scene, samples[0])
    geo = (None if origin is None else
           geodesy.local_to_geodetic(local, datum.ellipsoidal_origin(origin)))
    return ExportedPath(planner, int(trial), local, geo, home, th, float(tolerance),
                        float(scene.safety_radius), len(samples), float(length), float(cost),
                        bool(feasible), datum)


def chosen_trial(res: PlanResult) -> int | None:
    """The successful trial of lowest cost (the report's choice), or None."""
    ok = res.success
    if not ok.any():
        return None
    return int(np.argmin(np.where(ok, np.asarray(res.terms.cost, dtype=np.float64), np.inf)))


# --------------------------------------------------------------------------- writers


def _mission(path: ExportedPath, origin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(waypoints geodetic [K, 3], altitudes relative to home [K], home [3]: lat, lon and its
    altitude above mean sea level)."""
    _check_home_datum(path.datum, ["plan", "wpl"])
    o = path.datum.ellipsoidal_origin(origin)
    geo = geodesy.local_to_geodetic(path.local, o)
    home = geodesy.local_to_geodetic(path.home, o)
    rel = geo[:, 2] - home[2]
    home[2] = float(path.datum.amsl(home[2]))
    return geo, rel, home


def _commands(k: int) -> list[int]:
    return [CMD_TAKEOFF] + [CMD_WAYPOINT] * (k - 1) + [CMD_LAND]


def qgc_plan(path: ExportedPath, origin: Any, *, firmware_type: int = 12, vehicle_type: int = 2,
             cruise_speed: float = 15.0, hover_speed: float = 5.0) -> dict:
    """The QGroundControl plan file (a dict to write as JSON) of one path: takeoff to the
    start, waypoints to the goal, land (module docstring). ``firmware_type``: MAV_AUTOPILOT
    (12 PX4, 3 ArduPilot); ``vehicle_type``: MAV_TYPE (2 quadrotor); speeds in m/s."""
    geo, rel, home = _mission(path, origin)
    items = []
    for n, cmd in enumerate(_commands(len(geo))):
        k = min(n, len(geo) - 1)
        alt = 0.0 if cmd == CMD_LAND else float(rel[k])
        items.append({"AMSLAltAboveTerrain": None, "Altitude": alt,
                      "AltitudeMode": ALTITUDE_MODE_RELATIVE, "autoContinue": True,
                      "command": cmd, "doJumpId": n + 1, "frame": FRAME_GLOBAL_RELATIVE_ALT,
                      "params": [0.0, 0.0, 0.0, None, float(geo[k, 0]), float(geo[k, 1]), alt],
                      "type": "SimpleItem"})
    return {"fileType": "Plan",
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "groundStation": "QGroundControl",
            "mission": {"cruiseSpeed": float(cruise_speed), "firmwareType": int(firmware_type),
                        "globalPlanAltitudeMode": ALTITUDE_MODE_RELATIVE,
                        "hoverSpeed": float(hover_speed), "items": items,
                        "plannedHomePosition": [float(v) for v in home],
                        "vehicleType": int(vehicle_type), "version": 2},
            "rallyPoints": {"points": [], "version": 2},
            "version": 1}


def wpl_text(path: ExportedPath, origin: Any) -> str:
    """MAVLink's plain-text waypoint file (``QGC WPL 110``) of one path: item 0 the home
    (frame 0, altitude above mean sea level), then the mission of :func:`qgc_plan` (frame 3)."""
    geo, rel, home = _mission(path, origin)
    rows = [(0, 1, FRAME_GLOBAL, CMD_WAYPOINT, home[0], home[1], home[2])]
    for n, cmd in enumerate(_commands(len(geo))):
        k = min(n, len(geo) - 1)
        rows.append((n + 1, 0, FRAME_GLOBAL_RELATIVE_ALT, cmd, geo[k, 0], geo[k, 1],
                     0.0 if cmd == CMD_LAND else rel[k]))
    lines = ["QGC WPL 110"]
    for i, cur, frame, cmd, lat, lon, alt in rows:
        lines.append("\t".join([str(i), str(cur), str(frame), str(cmd), "0", "0", "0", "0",
                                f"{lat:.10f}", f"{lon:.10f}", f"{alt:.6f}", "1"]))
    return "\n".join(lines) + "\n"


ALTITUDE_ELLIPSOIDAL = "ellipsoidal height, WGS-84 (RFC 7946)"
ALTITUDE_AMSL = ("height above mean sea level: the scene gives no geoid_undulation, so the "
                "ellipsoidal height RFC 7946 asks for is unknown")


def geojson_altitude(datum: Datum) -> str:
    """What a GeoJSON export's third coordinate is, in ``datum`` (module docstring)."""
    return ALTITUDE_ELLIPSOIDAL if datum.ellipsoidal_known else ALTITUDE_AMSL


def geojson(paths: Sequence[ExportedPath]) -> dict:
    """A GeoJSON FeatureCollection: one LineString ``[lon, lat, alt]`` per path, ``alt`` the
    ellipsoidal height where the datum gives it (else above mean sea level, and the feature's
    ``altitude`` property says so)."""
    feats = []
    for p in paths:
        feats.append({"type": "Feature",
                      "geometry": {"type": "LineString",
                                   "coordinates": [[float(lon), float(lat), float(h)]
                                                   for lat, lon, h in _heights(p)]},
                      "properties": {"planner": p.planner, "trial": p.trial,
                                     "length": p.length, "cost": p.cost,
                                     "feasible": p.feasible, "clearance": p.thinning.clearance,
                                     "tolerance": p.tolerance,
                                     "altitude": geojson_altitude(p.datum)}})
    return {"type": "FeatureCollection", "features": feats}


def _heights(p: ExportedPath) -> np.ndarray:
    """``[K, 3]`` lat, lon and the GeoJSON height (ellipsoidal, else above mean sea level)."""
    geo = p.geodetic.copy()
    if not p.datum.ellipsoidal_known:
        geo[:, 2] = p.datum.amsl(geo[:, 2])
    return geo


def csv_text(paths: Sequence[ExportedPath]) -> str:
    """CSV, one row per waypoint: planner, index, x, y, z (local m), lat, lon, alt_amsl,
    alt_ellipsoid (a height the datum cannot give empty; all four empty without an origin)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["planner", "index", "x", "y", "z", "lat", "lon", "alt_amsl", "alt_ellipsoid"])
    for p in paths:
        for i, xyz in enumerate(p.local):
            geo = ["", "", "", ""]
            if p.geodetic is not None:
                lat, lon, h = (float(v) for v in p.geodetic[i])
                geo = [repr(lat), repr(lon),
                       repr(float(p.datum.amsl(h))) if p.datum.amsl_known else "",
                       repr(h) if p.datum.ellipsoidal_known else ""]
            w.writerow([p.planner, i] + [repr(float(v)) for v in xyz] + geo)
    return buf.getvalue()


def export_results(results: Mapping[str, PlanResult], scene: Scene, out: str | Path,
                   formats: str | Sequence[str] = FORMATS, *, origin: Any = None,
                   tolerance: float = DEFAULT_TOLERANCE, altitude_2d: float = 1.0,
                   trials: Mapping[str, int | None] | None = None, cruise_speed: float = 15.0,
                   hover_speed: float = 5.0, firmware_type: int = 12,
                   vehicle_type: int = 2, limits: CostParams | None = None,
                   datum: Datum | None = None) -> dict:
    """Export each planner's chosen path (``trials[name]``, default :func:`chosen_trial`: the
    feasible trial of lowest cost) into the folder ``out``, in ``formats``; planners without a
    feasible trial are listed and skipped. ``limits``: the plan's cost parameters (their
    ``max_turn`` and ``max_pitch`` are re-checked on the thinned legs; default
    :class:`jiwoa.uav.path.CostParams`); ``datum``: the origin altitude's
    (:func:`jiwoa.uav.scene.scene_datum`; default mean sea level). Writes
    ``out/export.json`` (the summary, also returned); every file is written atomically.
    Validates everything first (:func:`check_export`)."""
    datum = Datum() if datum is None else datum
    limits = CostParams() if limits is None else limits
    formats, origin = check_export(formats, origin, tolerance, altitude_2d, datum)
    out = Path(out)
    exported, summary = [], {}
    for name, res in results.items():
        trial = chosen_trial(res) if trials is None else trials.get(name)
        if trial is None:
            summary[name] = {"trial": None, "skipped": "no feasible trial"}
            continue
        p = export_path(res.samples[trial], scene, origin, planner=name, trial=trial,
                        tolerance=tolerance, altitude_2d=altitude_2d,
                        length=float(np.asarray(res.terms.length)[trial]),
                        cost=float(np.asarray(res.terms.cost)[trial]),
                        feasible=bool(res.success[trial]), limits=limits, datum=datum)
        exported.append(p)
        th = p.thinning
        summary[name] = {"trial": trial, "num_samples": p.num_samples,
                         "num_waypoints": len(th.indices), "sample_indices": th.indices.tolist(),
                         "max_deviation": th.deviation, "clearance": th.clearance,
                         "clear": th.clearance >= p.safety_radius,
                         "max_turn_deg": math.degrees(th.max_turn),
                         "max_pitch_deg": math.degrees(th.max_pitch),
                         "within_limits": th.within_limits,
                         "refinements": th.refinements,
                         "limit_refinements": th.limit_refinements,
                         "length": p.length, "cost": p.cost, "files": []}
        if "plan" in formats:
            f = report.atomic_write_json(out / f"{name}.plan", qgc_plan(
                p, origin, firmware_type=firmware_type, vehicle_type=vehicle_type,
                cruise_speed=cruise_speed, hover_speed=hover_speed))
            summary[name]["files"].append(f.name)
        if "wpl" in formats:
            f = report.atomic_write_text(out / f"{name}.waypoints", wpl_text(p, origin))
            summary[name]["files"].append(f.name)
    files = []
    if "geojson" in formats:
        files.append(report.atomic_write_json(out / "paths.geojson", geojson(exported)).name)
    if "csv" in formats:
        files.append(report.atomic_write_text(out / "waypoints.csv", csv_text(exported)).name)
    warnings = []
    if origin is not None and "geojson" in formats and not datum.ellipsoidal_known:
        warnings.append("paths.geojson: altitudes above mean sea level, not the ellipsoidal "
                        "heights RFC 7946 asks for (add geoid_undulation to [scene])")
    data = {"formats": list(formats),
            "frame": "local East-North-Up metres (x east, y north, z up) about the origin; "
                     "WGS-84; .plan/.waypoints: home altitude above mean sea level, mission "
                     "altitudes relative to home (MAV_FRAME_GLOBAL_RELATIVE_ALT); geojson: "
                     + geojson_altitude(datum),
            "origin": None if origin is None else origin.tolist(),
            "datum": datum.describe(), "warnings": warnings,
            "max_turn_deg": math.degrees(float(limits.max_turn)),
            "max_pitch_deg": math.degrees(float(limits.max_pitch)),
            "tolerance": float(tolerance), "safety_radius": float(scene.safety_radius),
            "altitude_2d": float(altitude_2d) if scene.ndim == 2 else None,
            "files": files, "planners": summary}
    report.atomic_write_json(out / "export.json", data)
    return data
