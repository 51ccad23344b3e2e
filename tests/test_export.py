"""Geodesy (WGS-84), waypoint thinning with the collision re-check, mission files, `--export`.

Few shapes: every clearance check of a path of M samples compiles once per (M, scene).
"""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink import mavwp

from jiwoa.cli import main
from jiwoa.experiments.plan import PlanConfigError, check_plan_export, parse_plan
from jiwoa.uav import export as ex
from jiwoa.uav import geodesy as geo
from jiwoa.uav.path import CostParams, PathTerms, segment_clearance
from jiwoa.uav.plan_result import PlanResult
from jiwoa.uav.scene import SceneError, parse_scene, scene_origin
from tests.helpers import toml_text as _toml

ORIGIN = [47.397742, 8.545594, 488.0]


# --------------------------------------------------------------------------- geodesy


def test_closed_form_cases():
    assert np.allclose(geo.geodetic_to_ecef([0.0, 0.0, 0.0]), [geo.WGS84_A, 0.0, 0.0],
                       atol=1e-9)
    assert np.allclose(geo.geodetic_to_ecef([90.0, 0.0, 0.0]), [0.0, 0.0, geo.WGS84_B],
                       atol=1e-6)
    assert geo.WGS84_B == pytest.approx(6356752.314245, abs=1e-6)
    assert np.allclose(geo.ecef_to_geodetic([0.0, 0.0, geo.WGS84_B]), [90.0, 0.0, 0.0],
                       atol=1e-9)
    assert np.allclose(geo.ecef_to_geodetic([0.0, geo.WGS84_A, 0.0]), [0.0, 90.0, 0.0],
                       atol=1e-9)
    assert np.allclose(geo.geodetic_to_local(ORIGIN, ORIGIN), 0.0, atol=1e-9)
    assert np.allclose(geo.local_to_geodetic([0.0, 0.0, 0.0], ORIGIN), ORIGIN, atol=1e-9)
    up = geo.local_to_geodetic([0.0, 0.0, 1000.0], ORIGIN)       # 1000 m up the normal
    assert np.allclose(up, [ORIGIN[0], ORIGIN[1], ORIGIN[2] + 1000.0], atol=1e-9)
    east = geo.geodetic_to_local([ORIGIN[0], ORIGIN[1] + 0.01, ORIGIN[2]], ORIGIN)
    north = geo.geodetic_to_local([ORIGIN[0] + 0.01, ORIGIN[1], ORIGIN[2]], ORIGIN)
    assert east[0] > 700 and abs(east[1]) < 1.0 and north[1] > 1100 and abs(north[0]) < 1e-6


def test_published_reference_points():
    # IOGP (EPSG) Guidance Note 7-2, "Coordinate Conversions and Transformations including
    # Formulas": the geographic/geocentric conversion example (method 9602) on WGS 84 and the
    # geocentric/topocentric example (method 9836), both to the millimetre.
    lat = 53 + 48 / 60 + 33.820 / 3600
    lon = 2 + 7 / 60 + 46.380 / 3600
    xyz = np.array([3771793.968, 140253.342, 5124304.349])
    assert np.abs(geo.geodetic_to_ecef([lat, lon, 73.0]) - xyz).max() < 1e-3
    back = geo.ecef_to_geodetic(xyz)
    # the published X, Y, Z are rounded to 1 mm: the point comes back within 1 mm
    assert np.linalg.norm(geo.geodetic_to_local(back, [lat, lon, 73.0])) < 1e-3
    # topocentric origin 55 N 5 E, h = 200 m, published as X, Y, Z; the target's E, N, U
    assert np.abs(geo.geodetic_to_ecef([55.0, 5.0, 200.0])
                  - [3652755.3058, 319574.6799, 5201547.3536]).max() < 1e-4
    enu = geo.ecef_to_enu(xyz, [55.0, 5.0, 200.0])
    assert np.abs(enu - [-189013.869, -128642.040, -4220.171]).max() < 1e-3


def test_inverse_accuracy_worldwide():
    rng = np.random.default_rng(0)
    llh = np.stack([rng.uniform(-90, 90, 4000), rng.uniform(-179.9, 179.9, 4000),
                    rng.uniform(-1e4, 1e5, 4000)], axis=-1)
    back = geo.ecef_to_geodetic(geo.geodetic_to_ecef(llh))
    assert np.abs(back[:, :2] - llh[:, :2]).max() < 1e-9   # degrees
    assert np.abs(back[:, 2] - llh[:, 2]).max() < 1e-6     # metres


@given(st.floats(-89.0, 89.0), st.floats(-180.0, 180.0), st.floats(-400.0, 5000.0),
       st.lists(st.floats(-5e4, 5e4), min_size=2, max_size=2), st.floats(-500.0, 3000.0))
def test_local_round_trip_within_50_km(lat, lon, alt, xy, z):
    local = np.array([xy[0] / math.sqrt(2), xy[1] / math.sqrt(2), z])   # within 50 km
    llh = geo.local_to_geodetic(local, [lat, lon, alt])
    assert np.linalg.norm(geo.geodetic_to_local(llh, [lat, lon, alt]) - local) < 1e-3


@pytest.mark.parametrize("bad, word", [([91.0, 0.0, 0.0], "latitude"),
                                       ([0.0, 180.5, 0.0], "longitude"),
                                       ([0.0, 0.0, float("inf")], "altitude"),
                                       ([0.0, 0.0], "origin")])
def test_origin_validation(bad, word):
    with pytest.raises(ValueError, match=word):
        geo.check_origin(bad)
    raw = dict(SCENE_2D, origin=bad)
    with pytest.raises(SceneError, match="'origin'"):
        parse_scene(raw)


# --------------------------------------------------------------------------- thinning

SCENE_2D = {"kind": "2d", "lower": [0.0, 0.0], "upper": [20.0, 20.0], "start": [1.0, 1.0],
            "goal": [19.0, 19.0], "safety_radius": 0.5, "origin": ORIGIN,
            "obstacles": [{"shape": "circle", "center": [15.0, 5.0], "radius": 2.0}]}
SCENE_3D = {"kind": "3d", "lower": [0.0, 0.0, 0.0], "upper": [40.0, 40.0, 20.0],
            "start": [2.0, 20.0, 10.0], "goal": [38.0, 20.0, 10.0], "safety_radius": 0.5,
            "origin": ORIGIN,
            "obstacles": [{"shape": "sphere", "center": [20.0, 20.0, 10.0], "radius": 5.0}]}


def _brute_deviation(points, kept):
    """Distance of each point to the polyline through kept, by dense sampling of every
    segment (independent of the module's formula)."""
    t = np.linspace(0.0, 1.0, 2001)[:, None]
    dense = np.concatenate([a + t * (b - a) for a, b in zip(kept[:-1], kept[1:])])
    return np.array([np.linalg.norm(dense - p, axis=1).min() for p in points])


def test_rdp_within_tolerance_endpoints_kept():
    rng = np.random.default_rng(3)
    s = np.linspace(0.0, 1.0, 64)
    pts = np.stack([30 * s, 5 * np.sin(6 * s), 2 * np.cos(4 * s)], -1) + rng.normal(0, 0.05,
                                                                                   (64, 3))
    for tol in (0.05, 0.3, 1.0):
        idx = ex.rdp(pts, tol)
        assert idx[0] == 0 and idx[-1] == 63 and np.all(np.diff(idx) > 0)
        dev = _brute_deviation(pts, pts[idx])
        assert dev.max() <= tol + 1e-6
        assert ex.polyline_deviation(pts, idx) == pytest.approx(dev.max(), abs=1e-4)
    assert len(ex.rdp(pts, 1.0)) < len(ex.rdp(pts, 0.05)) < 64


def _arc_around_sphere(m=64, radius=5.8):
    """A dense path from the start around the sphere (in the horizontal plane z = 10)."""
    ang = np.linspace(np.pi, 0.0, m - 2)
    arc = np.stack([20 + radius * np.cos(ang), 20 + radius * np.sin(ang),
                    np.full(m - 2, 10.0)], -1)
    return np.concatenate([[[2.0, 20.0, 10.0]], arc, [[38.0, 20.0, 10.0]]])


def test_recheck_refines_a_cut_corner():
    scene = parse_scene(SCENE_3D)
    pts = _arc_around_sphere()
    tol = 4.0
    naive = ex.rdp(pts, tol)
    a, b = pts[naive[:-1]], pts[naive[1:]]
    cut = segment_clearance(a.astype(np.float32), b.astype(np.float32), scene)
    assert float(np.min(np.asarray(cut))) < 0.5          # naive thinning cuts the sphere
    th = ex.thin_certified(pts, scene, tol)
    assert th.refinements > 0 and th.clearance >= 0.5
    assert th.indices[0] == 0 and th.indices[-1] == len(pts) - 1
    assert _brute_deviation(pts, pts[th.indices]).max() <= tol + 1e-6
    assert len(th.indices) < len(pts)
    # the certified clearance is a lower bound of the true distance to the sphere
    dense = np.concatenate([u + np.linspace(0, 1, 200)[:, None] * (v - u) for u, v in
                            zip(pts[th.indices[:-1]], pts[th.indices[1:]])])
    true = np.linalg.norm(dense - [20.0, 20.0, 10.0], axis=1).min() - 5.0
    assert th.clearance <= true + 1e-4


# --------------------------------------------------------------------------- files


def _result(samples, name="iwoa"):
    n = len(PathTerms._fields)
    terms = PathTerms(*([np.zeros(1)] * n))._replace(
        feasible=np.array([True]), cost=np.array([42.0]), length=np.array([50.0]))
    return PlanResult(algorithm=name, waypoints=samples[None, ::8], samples=samples[None],
                      terms=terms, curves=np.zeros((1, 2)), found=np.array([True]),
                      compile_s=0.0, run_s=0.0)


def test_files_round_trip_to_local(tmp_path):
    scene = parse_scene(SCENE_3D)
    origin = scene_origin(SCENE_3D)
    pts = _arc_around_sphere()
    data = ex.export_results({"iwoa": _result(pts)}, scene, tmp_path, "plan,wpl,geojson,csv",
                             origin=origin, tolerance=0.5)
    info = data["planners"]["iwoa"]
    assert info["clear"] and info["clearance"] >= 0.5 and info["max_deviation"] <= 0.5
    local = pts[info["sample_indices"]]
    home = ex.home_point(scene, pts[0])
    assert home.tolist() == [2.0, 20.0, 0.0]
    home_h = geo.local_to_geodetic(home, origin)[2]

    plan = json.loads((tmp_path / "iwoa.plan").read_text())
    assert plan["fileType"] == "Plan" and plan["version"] == 1
    assert plan["groundStation"] == "QGroundControl"
    assert plan["geoFence"]["polygons"] == [] and plan["rallyPoints"]["points"] == []
    m = plan["mission"]
    assert m["version"] == 2 and len(m["plannedHomePosition"]) == 3
    assert np.linalg.norm(geo.geodetic_to_local(m["plannedHomePosition"], origin) - home) < 1e-3
    cmds = [it["command"] for it in m["items"]]
    assert cmds == [22] + [16] * (len(local) - 1) + [21]
    assert [it["doJumpId"] for it in m["items"]] == list(range(1, len(cmds) + 1))
    for it in m["items"]:
        assert it["type"] == "SimpleItem" and it["frame"] == 3 and len(it["params"]) == 7
        assert it["Altitude"] == it["params"][6] and it["AltitudeMode"] == 1
        assert it["autoContinue"] is True and it["AMSLAltAboveTerrain"] is None
    llh = np.array([[it["params"][4], it["params"][5], it["params"][6] + home_h]
                    for it in m["items"][:-1]])
    err_plan = np.abs(geo.geodetic_to_local(llh, origin) - local).max()

    lines = (tmp_path / "iwoa.waypoints").read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    rows = [ln.split("\t") for ln in lines[1:]]
    assert all(len(r) == 12 for r in rows)
    assert rows[0][:4] == ["0", "1", "0", "16"] and float(rows[0][10]) == pytest.approx(home_h)
    assert [int(r[3]) for r in rows[1:]] == cmds and [int(r[0]) for r in rows] == list(
        range(len(rows)))
    llh = np.array([[float(r[8]), float(r[9]), float(r[10]) + float(rows[0][10])]
                    for r in rows[1:-1]])
    err_wpl = np.abs(geo.geodetic_to_local(llh, origin) - local).max()

    gj = json.loads((tmp_path / "paths.geojson").read_text())
    assert gj["type"] == "FeatureCollection" and len(gj["features"]) == 1
    f = gj["features"][0]
    assert f["geometry"]["type"] == "LineString"
    assert f["properties"]["planner"] == "iwoa" and f["properties"]["feasible"] is True
    assert f["properties"]["cost"] == 42.0 and f["properties"]["length"] == 50.0
    lonlat = np.array(f["geometry"]["coordinates"])
    err_gj = np.abs(geo.geodetic_to_local(lonlat[:, [1, 0, 2]], origin) - local).max()

    table = list(csv.DictReader(io.StringIO((tmp_path / "waypoints.csv").read_text())))
    assert list(table[0]) == ["planner", "index", "x", "y", "z", "lat", "lon", "alt_amsl",
                              "alt_ellipsoid"]
    assert {r["alt_ellipsoid"] for r in table} == {""}   # no geoid undulation: unknown
    xyz = np.array([[float(r[k]) for k in "xyz"] for r in table])
    llh = np.array([[float(r[k]) for k in ("lat", "lon", "alt_amsl")] for r in table])
    assert np.abs(xyz - local).max() < 1e-9
    err_csv = np.abs(geo.geodetic_to_local(llh, origin) - local).max()
    for err in (err_plan, err_wpl, err_gj, err_csv):
        assert err < 1e-3
    summary = json.loads((tmp_path / "export.json").read_text())
    assert summary["planners"]["iwoa"]["files"] == ["iwoa.plan", "iwoa.waypoints"]
    assert summary["datum"] == {"origin_datum": "amsl", "geoid_undulation": None,
                                "amsl_known": True, "ellipsoidal_known": False}
    assert f["properties"]["altitude"] == ex.ALTITUDE_AMSL
    assert len(summary["warnings"]) == 1 and "RFC 7946" in summary["warnings"][0]


def test_2d_altitude_and_csv_without_origin(tmp_path):
    raw = {k: v for k, v in SCENE_2D.items() if k != "origin"}
    scene = parse_scene(raw)
    s = np.linspace(0.0, 1.0, 32)[:, None]
    pts = np.array([1.0, 1.0]) + s * np.array([18.0, 18.0])
    with pytest.raises(ValueError, match="scene has no origin"):
        ex.export_results({"pso": _result(pts, "pso")}, scene, tmp_path, "csv,plan")
    ex.export_results({"pso": _result(pts, "pso")}, scene, tmp_path, "csv", altitude_2d=7.5)
    table = list(csv.DictReader(io.StringIO((tmp_path / "waypoints.csv").read_text())))
    assert len(table) == 2 and {r["z"] for r in table} == {"7.5"} and table[0]["lat"] == ""
    assert table[0]["alt_amsl"] == table[0]["alt_ellipsoid"] == ""
    p = ex.export_path(pts, parse_scene(SCENE_2D), ORIGIN, altitude_2d=7.5)
    assert np.allclose(geo.geodetic_to_local(p.geodetic, ORIGIN)[:, 2], 7.5, atol=1e-6)


def test_bad_export_requests():
    for bad in ("plan,kml", "", ["geojson", "shp"]):
        with pytest.raises(ValueError, match="accepted: plan, wpl, geojson, csv"):
            ex.parse_formats(bad)
    with pytest.raises(ValueError, match="tolerance"):
        ex.check_export("csv", None, tolerance=0.0)
    study = parse_plan(dict(PLAN, scene={k: v for k, v in SCENE_2D.items() if k != "origin"}),
                       "tiny.toml")
    with pytest.raises(PlanConfigError, match="tiny.toml: scene has no origin"):
        check_plan_export(study, "geojson")
    assert check_plan_export(study, "csv")[1] is None


# --------------------------------------------------------------------------- CLI

PLAN = {"name": "tiny_export", "algorithms": ["iwoa", "pso"], "num_trials": 2,
        "population_size": 10, "num_steps": 8, "num_waypoints": 3, "num_samples": 32,
        "paper": "", "optimum": False, "cost": {"d_min": 1.0, "max_turn_deg": 90.0},
        "scene": SCENE_2D}




def test_cli_export_writes_the_files(tmp_path, capsys):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(_toml(PLAN))
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as stop:   # argparse: before anything runs
        main(["plan", "--config", str(cfg), "--out", str(out), "--export", "foo,plan"])
    assert stop.value.code == 2
    assert "--export" in capsys.readouterr().err
    assert not out.exists()
    no_origin = tmp_path / "no_origin.toml"
    no_origin.write_text(_toml(dict(PLAN, scene={k: v for k, v in SCENE_2D.items()
                                                 if k != "origin"})))
    assert main(["plan", "--config", str(no_origin), "--out", str(out), "--export", "wpl"]) == 2
    assert "scene has no origin" in capsys.readouterr().err and not out.exists()
    assert main(["plan", "--config", str(cfg), "--out", str(out), "--export",
                 "plan,wpl,geojson,csv", "--export-tolerance", "0.25"]) == 0
    summary = json.loads((out / "export" / "export.json").read_text())
    assert summary["tolerance"] == 0.25 and summary["origin"] == ORIGIN
    done = [n for n, s in summary["planners"].items() if s["trial"] is not None]
    assert done, summary
    assert (out / "plan.json").exists()
    for name in done:
        info = summary["planners"][name]
        assert info["clear"] and info["max_deviation"] <= 0.25
        assert (out / "export" / f"{name}.plan").exists()
        assert (out / "export" / f"{name}.waypoints").exists()
        assert info["trial"] in (0, 1)
    gj = json.loads((out / "export" / "paths.geojson").read_text())
    assert [f["properties"]["planner"] for f in gj["features"]] == done
    assert (out / "export" / "waypoints.csv").exists()


def test_home_is_on_the_ground_under_the_start_in_a_dem_scene():
    from jiwoa.experiments.plan import load_plan
    from jiwoa.experiments.reproduce import CONFIG_DIR
    from jiwoa.uav.scene import host_ground
    study = load_plan(CONFIG_DIR / "plan_dem.toml")
    scene = parse_scene(study.scene_raw)
    start = np.asarray(scene.start, dtype=np.float64)
    home = ex.home_point(scene, start)
    ground = float(host_ground(scene, start[0], start[1]))
    assert ground > float(np.asarray(scene.lower)[2]) + 1.0     # the hills lift it off the floor
    np.testing.assert_allclose(home, [start[0], start[1], ground])
    assert start[2] > home[2]                                     # the start is above its home


# --------------------------------------------------------------------------- vertical datum

def _export_3d(tmp_path, datum, formats="plan,wpl,geojson,csv"):
    scene = parse_scene(SCENE_3D)
    return ex.export_results({"iwoa": _result(_arc_around_sphere())}, scene, tmp_path, formats,
                             origin=ORIGIN, tolerance=0.5, datum=datum)


def _home_altitudes(folder):
    plan = json.loads((folder / "iwoa.plan").read_text())
    wpl = (folder / "iwoa.waypoints").read_text().splitlines()[1].split("\t")
    return plan["mission"]["plannedHomePosition"][2], float(wpl[10])


def test_home_altitude_is_above_mean_sea_level_in_every_datum(tmp_path):
    """The home of a .plan / .waypoints file is read as AMSL by ground stations: an amsl origin
    writes it so with or without the undulation, an ellipsoidal one converts with N."""
    home_z = 0.0        # SCENE_3D's home: the box floor under the start (2, 20)
    n = 47.3
    cases = {"amsl": geo.Datum(), "amsl+N": geo.Datum("amsl", n),
             "ellipsoid+N": geo.Datum("ellipsoid", n)}
    homes, csvs = {}, {}
    for name, datum in cases.items():
        out = tmp_path / name.replace("+", "_")
        _export_3d(out, datum)
        homes[name] = _home_altitudes(out)
        csvs[name] = list(csv.DictReader(io.StringIO((out / "waypoints.csv").read_text())))
    curvature = (2.0 ** 2 + 20.0 ** 2) / (2 * 6.3e6)   # the plane z = 0 rises 32 um above it
    for name, want in (("amsl", ORIGIN[2]), ("amsl+N", ORIGIN[2]),
                       ("ellipsoid+N", ORIGIN[2] - n)):
        for got in homes[name]:
            assert abs(got - (want + home_z)) < curvature + 1e-6, (name, got)
    # the mission's altitudes relative to home are the same in every datum
    rel = [np.array([float(r["alt_amsl"]) for r in csvs[k]]) - homes[k][0] for k in cases]
    for r in rel[1:]:
        np.testing.assert_allclose(r, rel[0], atol=1e-6)
    # with N known, both heights are written and differ by N
    for name in ("amsl+N", "ellipsoid+N"):
        d = [float(r["alt_ellipsoid"]) - float(r["alt_amsl"]) for r in csvs[name]]
        np.testing.assert_allclose(d, n, atol=1e-9)


def test_geojson_heights_are_ellipsoidal_where_the_datum_gives_them(tmp_path):
    n = -31.0
    got = {}
    for name, datum in (("amsl", geo.Datum()), ("amsl_n", geo.Datum("amsl", n)),
                        ("ellipsoid", geo.Datum("ellipsoid"))):
        data = _export_3d(tmp_path / name, datum, "geojson")
        f = json.loads((tmp_path / name / "paths.geojson").read_text())["features"][0]
        got[name] = (np.array(f["geometry"]["coordinates"]), f["properties"]["altitude"],
                     data["warnings"])
    assert got["amsl"][1] == ex.ALTITUDE_AMSL and len(got["amsl"][2]) == 1
    for name in ("amsl_n", "ellipsoid"):
        assert got[name][1] == ex.ALTITUDE_ELLIPSOIDAL and got[name][2] == []
    # amsl + N: the ellipsoidal heights are the amsl ones + N (horizontal shift: sub-mm)
    np.testing.assert_allclose(got["amsl_n"][0][:, 2] - got["amsl"][0][:, 2], n, atol=1e-6)
    np.testing.assert_allclose(got["amsl_n"][0][:, :2], got["amsl"][0][:, :2], atol=1e-8)
    # an ellipsoidal origin of the same number: the same coordinates as the amsl one without N
    np.testing.assert_array_equal(got["ellipsoid"][0], got["amsl"][0])


def test_datum_errors_name_the_key_before_anything_is_planned(tmp_path):
    with pytest.raises(ValueError, match="origin_datum = 'ellipsoid' needs geoid_undulation"):
        ex.check_export("plan", ORIGIN, datum=geo.Datum("ellipsoid"))
    ex.check_export("geojson,csv", ORIGIN, datum=geo.Datum("ellipsoid"))   # no home: fine
    for key, bad, word in (("origin_datum", "wgs84", "one of amsl, ellipsoid"),
                           ("origin_datum", 3, "one of amsl, ellipsoid"),
                           ("geoid_undulation", 500.0, r"\[-120, 120\]"),
                           ("geoid_undulation", float("nan"), "finite"),
                           ("geoid_undulation", True, "finite"),
                           ("geoid_undulation", "30", "finite")):
        with pytest.raises(SceneError, match=f"key '{key}' must be .*{word}"):
            parse_scene(dict(SCENE_2D, **{key: bad}))
    raw = dict(SCENE_2D, origin_datum="ellipsoid", geoid_undulation=12.5)
    parse_scene(raw)
    from jiwoa.uav.scene import scene_datum
    assert scene_datum(raw) == geo.Datum("ellipsoid", 12.5)
    assert scene_datum(SCENE_2D) == geo.Datum()
    study = parse_plan(dict(PLAN, scene=dict(SCENE_2D, origin_datum="ellipsoid")), "e.toml")
    with pytest.raises(PlanConfigError, match="e.toml: origin_datum = 'ellipsoid' needs"):
        check_plan_export(study, "wpl")


# --------------------------------------------------------------------------- leg limits

def _semicircle(m=65, radius=6.0, climb=0.0):
    """Dense samples of a half circle about (20, 20), rising ``climb`` per radian of arc."""
    ang = np.linspace(np.pi, 0.0, m)
    return np.stack([20 + radius * np.cos(ang), 20 + radius * np.sin(ang),
                     4.0 + climb * radius * (np.pi - ang)], -1)


def test_turn_limit_holds_at_every_exported_waypoint():
    """RDP with a loose tolerance cuts a half circle into legs that turn 90 degrees; the
    re-check thins those stretches again until every waypoint turns within max_turn."""
    raw = {k: v for k, v in SCENE_2D.items() if k != "obstacles"}
    raw.update(upper=[40.0, 40.0], goal=[30.0, 30.0])
    scene = parse_scene(raw)
    pts = _semicircle()[:, :2]
    cost = CostParams(max_turn=math.radians(30.0))
    loose = ex.rdp(pts, 3.0)
    assert ex.leg_checks(pts[loose], scene, cost).turn.max() > math.radians(60.0)
    th = ex.thin_certified(pts, scene, 3.0, cost=cost)
    chk = ex.leg_checks(pts[th.indices], scene, cost)
    assert th.within_limits and chk.turn_ok.all() and th.limit_refinements > 0
    assert th.max_turn == pytest.approx(chk.turn.max()) and th.max_turn <= math.radians(30.0)
    assert th.refinements == 0 and th.deviation <= 3.0
    assert len(th.indices) < len(pts)
    # the planner's default limit (60 degrees) allows what 30 degrees refines
    assert len(ex.thin_certified(pts, scene, 3.0).indices) < len(th.indices)


def test_climb_limit_holds_on_every_exported_leg():
    """A helix within the pitch limit at every dense step has chords that climb too steeply."""
    raw = {k: v for k, v in SCENE_3D.items() if k != "obstacles"}
    climb = math.tan(math.radians(44.0))                 # 44 degrees along the arc
    pts = _semicircle(climb=climb)
    raw.update(upper=[40.0, 40.0, 40.0], start=pts[0].tolist(), goal=pts[-1].tolist())
    scene = parse_scene(raw)
    dense = ex.leg_checks(pts, scene)
    assert dense.pitch_ok.all() and dense.pitch.max() < math.radians(44.01)
    chord = ex.leg_checks(pts[[0, len(pts) - 1]], scene)
    assert not chord.pitch_ok.all()                      # 12 m across, 18 m up: 57 degrees
    assert len(ex.rdp(pts, 7.0)) == 2                    # what a 7-m tolerance keeps
    th = ex.thin_certified(pts, scene, 7.0, cost=CostParams(max_turn=math.pi))
    chk = ex.leg_checks(pts[th.indices], scene, CostParams(max_turn=math.pi))
    assert th.within_limits and chk.pitch_ok.all() and th.limit_refinements > 0
    assert th.max_pitch <= math.radians(45.0) and th.deviation <= 7.0
    assert len(th.indices) < len(pts) // 4


def test_above_ground_band_holds_along_every_exported_leg():
    """Over a hill, a leg between two waypoints sags towards the ground: with the band above
    ground level the re-check samples every leg and thins the ones that leave the band."""
    raw = {"kind": "terrain", "lower": [0.0, 0.0, 0.0], "upper": [60.0, 20.0, 40.0],
           "start": [2.0, 10.0, 9.0], "goal": [58.0, 10.0, 9.0], "safety_radius": 0.5,
           "altitude": [8.5, 30.0], "altitude_reference": "agl",
           "terrain": {"a": 0.0, "b": 0.0, "c": 0.0, "d": 0.0, "e": 0.0, "f": 0.0, "g": 0.0,
                       "amplitude": 0.0, "base": 0.0,
                       "peaks": [{"center": [30.0, 10.0], "height": 8.0,
                                  "spread": [10.0, 10.0]}]}}
    scene = parse_scene(raw)
    from jiwoa.uav.scene import host_ground
    x = np.linspace(2.0, 58.0, 129)
    ground = host_ground(scene, x, np.full_like(x, 10.0))
    pts = np.stack([x, np.full_like(x, 10.0), ground + 9.0], -1)   # 9 m above the ground
    dense = ex.leg_checks(pts, scene)
    assert dense.band_ok.all() and dense.pitch_ok.all()     # the hill climbs at 34 degrees
    loose = ex.rdp(pts, 2.5)                    # its legs dip to 8.2 m above the ground
    assert not ex.leg_checks(pts[loose], scene).band_ok.all()
    th = ex.thin_certified(pts, scene, 2.5)
    assert th.within_limits and th.limit_refinements > 0 and th.clearance >= 0.5
    kept = pts[th.indices]
    fine = np.concatenate([a + np.linspace(0, 1, 400)[:, None] * (b - a)
                           for a, b in zip(kept[:-1], kept[1:])])
    agl = fine[:, 2] - host_ground(scene, fine[:, 0], fine[:, 1])
    # a 400-point brute force agrees, to what the 0.5-m sampling of the check can miss
    assert agl.min() >= 8.5 - 1e-3


@given(st.integers(0, 10_000))
def test_any_smooth_2d_path_exports_within_its_limits(seed):
    """Random smooth walks (turning at most 6 degrees a step): the thinned polyline keeps every
    limit, the start and goal, the tolerance, and fewer waypoints than samples."""
    rng = np.random.default_rng(seed)
    raw = {k: v for k, v in SCENE_2D.items() if k != "obstacles"}
    raw.update(lower=[-200.0, -200.0], upper=[200.0, 200.0], start=[0.0, 0.0],
               goal=[1.0, 1.0])
    scene = parse_scene(raw)
    heading = np.cumsum(rng.uniform(-1, 1, 63) * math.radians(6.0)) + rng.uniform(0, 6.3)
    pts = np.concatenate([[[0.0, 0.0]], np.cumsum(
        np.stack([np.cos(heading), np.sin(heading)], -1), axis=0)])
    cost = CostParams(max_turn=math.radians(float(rng.choice([15.0, 30.0, 60.0]))))
    th = ex.thin_certified(pts, scene, 1.0, cost=cost)
    assert th.indices[0] == 0 and th.indices[-1] == len(pts) - 1
    assert th.within_limits and th.deviation <= 1.0 + 1e-9
    assert ex.leg_checks(pts[th.indices], scene, cost).turn.max() <= float(cost.max_turn)


def test_mavlink_reads_the_waypoints_file_as_written(tmp_path):
    """pymavlink (MAVLink's own reference library) loads the .waypoints file: the home item
    first (frame 0, its altitude above mean sea level), then takeoff, waypoints and land in
    frame 3, at the latitudes, longitudes and relative altitudes of the exported polyline."""
    n = 47.3
    data = _export_3d(tmp_path, geo.Datum("amsl", n), "wpl")
    info = data["planners"]["iwoa"]
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(tmp_path / "iwoa.waypoints")) == info["num_waypoints"] + 2
    items = [loader.wp(i) for i in range(loader.count())]
    home = items[0]
    assert (home.frame, home.command, home.current) == (0, 16, 1)
    assert abs(home.z - ORIGIN[2]) < 1e-4                   # AMSL: the origin's own altitude
    assert [it.command for it in items[1:]] == [22] + [16] * (info["num_waypoints"] - 1) + [21]
    assert {it.frame for it in items[1:]} == {3} and all(it.autocontinue for it in items)
    local = _arc_around_sphere()[info["sample_indices"]]
    ell = geo.Datum("amsl", n).ellipsoidal_origin(ORIGIN)
    llh = geo.local_to_geodetic(local, ell)
    home_h = geo.local_to_geodetic(ex.home_point(parse_scene(SCENE_3D), local[0]), ell)[2]
    got = np.array([[it.x, it.y, it.z] for it in items[1:-1]])
    np.testing.assert_allclose(got[:, :2], llh[:, :2], atol=1e-9)
    np.testing.assert_allclose(got[:, 2], llh[:, 2] - home_h, atol=1e-5)
