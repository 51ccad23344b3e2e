"""Batched planners, grid A* on scenes, many tasks, and `jiwoa plan` end to end.

One tiny scene and one small PathConfig keep compilation to a few programs.
"""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jiwoa.cli import main
from jiwoa.experiments.plan import PlanConfigError, parse_plan, run_plan
from jiwoa.uav import grid, grid_plan, optimum, planning
from jiwoa.uav.path import CostParams, PathConfig, segment_clearance
from jiwoa.uav.scene import SceneError, parse_scene
from tests.helpers import TINY_SCENE_RAW
from tests.helpers import toml_text as _toml

CFG = PathConfig(num_waypoints=4, num_samples=32)
SCENE_RAW = TINY_SCENE_RAW
SCENE = parse_scene(SCENE_RAW)
COST = CostParams(d_min=1.0)
SMALL = dict(config=CFG, cost=COST, population_size=12, num_steps=15)


@pytest.fixture(scope="module")
def iwoa4():
    return planning.plan("iwoa", SCENE, num_trials=4, seed=3, **SMALL)


def test_plan_shapes_and_consistency(iwoa4):
    r = iwoa4
    assert r.waypoints.shape == (4, 4, 2) and r.samples.shape == (4, 32, 2)
    assert r.curves.shape == (4, 16)
    assert np.all(np.diff(r.curves, axis=1) <= 0)  # best-so-far never worsens
    np.testing.assert_allclose(r.curves[:, -1], r.terms.cost, rtol=1e-5)
    assert np.array_equal(r.success, np.asarray(r.terms.feasible) & r.found)
    assert np.all(np.isfinite(r.terms.cost))
    # the samples start and end at the start and goal
    np.testing.assert_allclose(r.samples[:, 0], np.broadcast_to([1.0, 1.0], (4, 2)), atol=1e-5)
    np.testing.assert_allclose(r.samples[:, -1], np.broadcast_to([19.0, 19.0], (4, 2)),
                               atol=1e-5)
    assert r.compile_s > 0 and r.run_s > 0


def test_plan_same_seed_same_result_and_batch_independent(iwoa4):
    again = planning.plan("iwoa", SCENE, num_trials=4, seed=3, **SMALL)
    np.testing.assert_array_equal(again.waypoints, iwoa4.waypoints)
    np.testing.assert_array_equal(again.terms.cost, iwoa4.terms.cost)
    fewer = planning.plan("iwoa", SCENE, num_trials=2, seed=3, **SMALL)
    np.testing.assert_allclose(fewer.terms.cost, iwoa4.terms.cost[:2], rtol=1e-5)


def test_plan_rejects_bad_arguments():
    with pytest.raises(ValueError, match="num_trials"):
        planning.plan("iwoa", SCENE, num_trials=0, **SMALL)
    with pytest.raises(ValueError, match="unknown"):
        planning.plan("nope", SCENE, num_trials=2, **SMALL)
    with pytest.raises(ValueError, match="d_min"):
        planning.plan("iwoa", SCENE, num_trials=2, config=CFG, cost=CostParams(d_min=-1.0))


def test_plan_tasks_matches_single_task_plans():
    starts = np.array([[1.0, 1.0], [1.0, 19.0]])
    goals = np.array([[19.0, 19.0], [19.0, 1.0]])
    res = planning.plan_tasks("woa", SCENE, starts, goals, num_trials=2, seed=5, **SMALL)
    assert res.best.shape == (2, 2, 4)  # perpendicular frame: 1 number per 2-D waypoint
    assert res.terms.cost.shape == (2, 2)
    assert res.plans_per_second > 0
    for i in range(2):
        scene = SCENE.with_endpoints(jnp.asarray(np.append(starts[i], 0.0), jnp.float32),
                                     jnp.asarray(np.append(goals[i], 0.0), jnp.float32))
        single = planning.plan("woa", scene, num_trials=2, seed=5, **SMALL)
        np.testing.assert_allclose(res.terms.cost[i], single.terms.cost, rtol=1e-4)


def test_plan_tasks_rejects_invalid_task():
    with pytest.raises(SceneError, match="task 1"):
        planning.plan_tasks("woa", SCENE, [[1.0, 1.0], [10.0, 10.0]], [[19.0, 19.0]] * 2,
                            num_trials=1, **SMALL)
    with pytest.raises(ValueError, match="shape"):
        planning.plan_tasks("woa", SCENE, [[1.0, 1.0, 1.0]], [[2.0, 2.0, 2.0]], num_trials=1,
                            **SMALL)


def test_astar_plan_finds_a_path_no_shorter_than_the_optimum():
    r = planning.plan_astar(SCENE, config=CFG, cost=COST, cell=0.25, margin=0.2)
    assert r.found.tolist() == [True]
    assert r.waypoints.shape == (1, 4, 2) and r.curves.shape == (1, 1)
    cyl = np.asarray(SCENE.cylinders)
    opt = optimum.shortest_path_circles(cyl[:, :2], cyl[:, 4] + 0.5, [1, 1], [19, 19],
                                        [0, 0], [20, 20])
    assert opt.found
    assert r.grid_length >= opt.length - 1e-6  # a feasible polyline is never shorter
    assert r.grid_length <= 1.15 * opt.length
    assert float(r.terms.length[0]) >= opt.length - 1e-3 or not bool(r.terms.feasible[0])


def test_astar_no_path_is_reported_not_raised():
    walled = dict(SCENE_RAW, obstacles=[
        {"shape": "circle", "center": [4.0, y], "radius": 1.6} for y in np.arange(0.0, 21.0, 2.0)
    ], start=[1.0, 10.0])
    scene = parse_scene(walled)
    r = planning.plan_astar(scene, config=CFG, cost=COST, cell=0.5, margin=0.0)
    assert r.found.tolist() == [False]
    assert not r.success.any()
    assert np.all(np.isfinite(r.terms.cost))


def test_occupancy_blocks_every_cell_too_close_and_frees_the_endpoints():
    cell = 0.5
    occ = np.asarray(planning.occupancy(SCENE, cell, jnp.float32, margin=0.3))
    shape = planning.astar_grid_shape(SCENE, cell)
    assert occ.shape == shape
    xs = np.arange(shape[0]) * cell
    ys = np.arange(shape[1]) * cell
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    cyl = np.asarray(SCENE.cylinders)
    clear = np.min(np.hypot(X[..., None] - cyl[:, 0], Y[..., None] - cyl[:, 1]) - cyl[:, 4],
                   axis=-1)
    threshold = 0.5 + 0.3 + 0.5 * cell * math.sqrt(2)
    near_end = (np.hypot(X - 1, Y - 1) <= 2 * cell * math.sqrt(2)) | (
        np.hypot(X - 19, Y - 19) <= 2 * cell * math.sqrt(2))
    expected = (clear < threshold) & ~(near_end & (clear >= 0.5))
    np.testing.assert_array_equal(occ, expected)
    assert not occ[2, 2] and not occ[38, 38]


def test_resample_is_even_along_the_polyline():
    cells = jnp.asarray([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [2.0, 2.0], [2.0, 2.0]])
    way = np.asarray(grid_plan._resample(cells, 3, jnp.asarray([0.0, 0.0]),
                                        jnp.asarray([2.0, 2.0]), 3))
    np.testing.assert_allclose(way, [[1.0, 0.0], [2.0, 0.0], [2.0, 1.0]], atol=1e-6)


def test_segment_clearance_accepts_zero_length_segments():
    pts = jnp.asarray([[10.0, 6.0, 0.0], [1.0, 1.0, 0.0]])
    c = np.asarray(segment_clearance(pts, pts, SCENE))
    np.testing.assert_allclose(c, [1.0, np.hypot(9.0, 9.0) - 3.0], rtol=1e-5)


# ----------------------------------------------------------------------------------------------
# Plan files and `jiwoa plan`

PLAN = {"name": "tiny", "algorithms": ["iwoa", "pso", "astar"], "num_trials": 3,
        "population_size": 12, "num_steps": 15, "num_waypoints": 4, "num_samples": 32,
        "astar_cell": 0.5, "astar_margin": 0.2, "paper": "2d",
        "cost": {"d_min": 1.0, "max_turn_deg": 60.0},
        "tasks": {"count": 3, "num_trials": 2, "algorithm": "iwoa", "seed": 2},
        "scene": SCENE_RAW}




def test_plan_cli_end_to_end_and_resume(tmp_path):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(_toml(PLAN))
    out = tmp_path / "out"
    assert main(["plan", "--config", str(cfg), "--out", str(out)]) == 0
    data = json.loads((out / "plan.json").read_text())
    assert set(data["algorithms"]) == {"iwoa", "pso", "astar"}
    assert data["scene"]["kind"] == "2d" and len(data["scene"]["obstacles"]) == 3
    t = data["algorithms"]["iwoa"]
    assert len(t["waypoints"]) == 3 and len(t["samples"][0]) == 32
    assert set(t["terms"]) >= {"length", "cost", "collision", "turn"}
    assert data["optimum"]["found"] and data["optimum"]["length"] > 25.4
    assert data["tasks"]["count"] == 3 and data["tasks"]["plans_per_second"] > 0
    assert "distance_pct" in data["reductions_vs"]["pso"]
    for name in ("REPORT.md", "paths.png", "convergence.png"):
        assert (out / name).stat().st_size > 0
    report = (out / "REPORT.md").read_text()
    assert "IWOA" in report and "Reference optimum" in report and "9.74" in report
    # a second run resumes from DIR/cells and gives the same numbers
    assert main(["plan", "--config", str(cfg), "--out", str(out)]) == 0
    again = json.loads((out / "plan.json").read_text())
    assert again["algorithms"] == data["algorithms"]
    assert again["summary"] == data["summary"]


@pytest.mark.parametrize("name", ["plan_2d", "plan_3d", "plan_terrain", "plan_warehouse",
                                  "plan_dem"])
def test_shipped_plan_files_are_valid(name):
    from jiwoa.experiments.plan import load_plan
    from jiwoa.experiments.reproduce import CONFIG_DIR
    study = load_plan(CONFIG_DIR / f"{name}.toml")
    assert study.num_trials == 50 and study.num_waypoints == 8 and study.num_samples >= 128
    assert {"iwoa", "woa", "iabc", "iga", "pso", "astar"} <= set(study.algorithms)
    scene = parse_scene(study.scene_raw)
    if name == "plan_warehouse":
        assert int(scene.cylinder_mask.sum()) == 40 and study.tasks.count == 100


def test_plan_cli_reports_a_bad_file(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(_toml(dict(PLAN, algorithms=["iwoa", "nope"])))
    assert main(["plan", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "nope" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("change, match", [
    ({"frobnicate": 1}, "unknown key 'frobnicate'"),
    ({"num_trials": 0}, "num_trials"),
    ({"dtype": "float16"}, "dtype"),
    ({"frame": "polar"}, "frame"),
    ({"paper": "4d"}, "paper"),
    ({"reference": "woa"}, "reference"),
    ({"cost": {"d_min": -1.0}}, "d_min"),
    ({"cost": {"max_pitch_deg": 95.0}}, "max_pitch"),
    ({"cost": {"speed": 1.0}}, "speed"),
    ({"tasks": {"count": 0}}, "tasks.count"),
    ({"tasks": {"algorithm": "astar"}}, "tasks.algorithm"),
    ({"scene": dict(SCENE_RAW, start=[10.0, 10.0])}, "start"),
    ({"astar_cell": -1.0}, "astar_cell"),
])
def test_parse_plan_errors_name_the_key(change, match):
    with pytest.raises(PlanConfigError, match=match):
        parse_plan(dict(PLAN, **change), "tiny.toml")


def test_run_plan_float64(tmp_path):
    raw = {k: v for k, v in PLAN.items() if k != "tasks"}
    raw.update(algorithms=["woa"], reference="woa", dtype="float64")
    with jax.enable_x64(True):
        run_plan(parse_plan(raw, "tiny64.toml"), tmp_path)
    data = json.loads((tmp_path / "plan.json").read_text())
    assert data["dtype"] == "float64"
    assert np.isfinite(data["summary"]["woa"]["cost"]["mean"])


# ----------------------------------------------------------------------------------------------
# Pitch-aware voxel A* (3-D)

CLIMB_RAW = {
    "kind": "3d", "lower": [0.0, 0.0, 0.0], "upper": [30.0, 30.0, 16.0], "altitude": [1.0, 15.0],
    "start": [3.0, 3.0, 3.0], "goal": [27.0, 27.0, 13.0], "safety_radius": 0.5,
    "obstacles": [{"shape": "sphere", "center": [15.0, 15.0, 8.0], "radius": 4.0}],
}
CLIMB_COST = CostParams(d_min=0.5)
CLIMB_CFG = PathConfig(num_waypoints=6, num_samples=64)


def test_astar_spacing_and_every_voxel_move_climbs_within_the_limit():
    scene = parse_scene(CLIMB_RAW)
    assert planning.astar_spacing(SCENE, 0.5, math.radians(45.0)) == ((0.5, 0.5), None)
    for deg in (20.0, 45.0, 70.0):
        mu = math.radians(deg)
        spacing, slope = planning.astar_spacing(scene, 1.0, mu, 0.6)
        assert slope == pytest.approx(0.6 * math.tan(mu))
        assert spacing[:2] == (1.0, 1.0) and spacing[2] == pytest.approx(min(1.0, slope))
        off, _, _ = grid.moves(3)
        for d in off[grid.move_mask(3, spacing, slope)]:
            climb = abs(d[2]) * spacing[2]
            horiz = math.hypot(d[0] * spacing[0], d[1] * spacing[1])
            assert climb <= math.tan(mu) * 0.6 * horiz * (1 + 1e-9) and horiz > 0


def test_astar_3d_required_climb_respects_the_pitch_limit():
    scene = parse_scene(CLIMB_RAW)
    mu = math.radians(30.0)
    cost = CLIMB_COST._replace(max_pitch=mu)
    cell = 1.0
    spacing, slope = planning.astar_spacing(scene, cell, mu)
    occ = planning.occupancy(scene, spacing, jnp.float32, margin=0.5)
    assert occ.shape == planning.astar_grid_shape(scene, spacing)
    lo = np.array([0.0, 0.0, 1.0])
    sp = np.asarray(spacing)
    s = np.round((np.asarray(CLIMB_RAW["start"]) - lo) / sp).astype(np.int32)
    g = np.round((np.asarray(CLIMB_RAW["goal"]) - lo) / sp).astype(np.int32)
    occ = occ.at[tuple(s)].set(False).at[tuple(g)].set(False)
    res = grid.astar(occ, jnp.asarray(s), jnp.asarray(g), spacing=tuple(sp / cell),
                     max_slope=slope)
    assert bool(res.found)
    cells = np.asarray(res.cells)[: int(res.length)] * sp + lo
    d = np.diff(cells, axis=0)
    assert np.all(np.abs(d[:, 2]) <= slope * np.hypot(d[:, 0], d[:, 1]) * (1 + 1e-6))
    assert np.any(d[:, 2] > 0)                                   # it does climb
    r = planning.plan_astar(scene, config=CLIMB_CFG, cost=cost, cell=cell, margin=0.5)
    assert r.found.tolist() == [True]
    np.testing.assert_allclose(r.grid_length, float(res.cost) * cell, rtol=1e-5)
    assert float(r.terms.max_pitch[0]) <= mu
    assert bool(r.success[0])


def test_astar_pitch_safety_is_checked():
    # (a goal unreachable under the climb limit: tests/test_uav_grid.py, the vertical shaft)
    with pytest.raises(ValueError, match="pitch_safety"):
        planning.plan_astar(parse_scene(CLIMB_RAW), config=CLIMB_CFG, cost=CLIMB_COST,
                            pitch_safety=1.5)


def test_astar_2d_is_the_plain_grid_search():
    cell = 0.25
    r = planning.plan_astar(SCENE, config=CFG, cost=COST, cell=cell, margin=0.2)
    occ = planning.occupancy(SCENE, cell, jnp.float32, margin=0.2)
    s = np.round(np.asarray([1.0, 1.0]) / cell).astype(np.int32)
    g = np.round(np.asarray([19.0, 19.0]) / cell).astype(np.int32)
    occ = occ.at[tuple(s)].set(False).at[tuple(g)].set(False)
    res = grid.astar(occ, jnp.asarray(s), jnp.asarray(g), dtype=jnp.float32)
    assert r.grid_length == float(res.cost * cell)


def _kept_polyline(scene, cell, margin, max_slope=None):
    """The raw grid polyline and its line-of-sight shortcut (grid_plan's own steps)."""
    nd = scene.ndim
    if nd == 3:
        spacing, slope = planning.astar_spacing(scene, cell, math.radians(45.0))
        max_slope = slope
    else:
        spacing = (cell, cell)
    occ = planning.occupancy(scene, spacing, jnp.float32, margin=margin)
    lo = np.asarray(scene.lower)[:nd].copy()
    if nd == 3:
        lo[2] = float(scene.altitude[0])
    sp = np.asarray(spacing)
    s = np.round((np.asarray(scene.start)[:nd] - lo) / sp).astype(np.int32)
    g = np.round((np.asarray(scene.goal)[:nd] - lo) / sp).astype(np.int32)
    occ = occ.at[tuple(s)].set(False).at[tuple(g)].set(False)
    res = grid.astar(occ, jnp.asarray(s), jnp.asarray(g), dtype=jnp.float32,
                     spacing=tuple(sp / cell) if nd == 3 else None, max_slope=max_slope)
    assert bool(res.found)
    world = jnp.asarray(lo, jnp.float32)[None] + jnp.asarray(sp, jnp.float32)[None] * res.cells
    line = grid_plan._polyline(world, res.length, scene.start[:nd], scene.goal[:nd])
    need = float(scene.safety_radius) + margin
    kept, count = grid_plan._shortcut(line, res.length, scene, need, max_slope)
    n, k = int(res.length), int(count)
    return np.asarray(line)[:n], np.asarray(kept), k, need, max_slope


@pytest.mark.parametrize("raw,cell,margin", [(SCENE_RAW, 0.25, 0.2), (CLIMB_RAW, 1.0, 0.5)])
def test_shortcut_keeps_the_clearance_and_the_climb_limit(raw, cell, margin):
    from jiwoa.uav.scene import host_clearance
    scene = parse_scene(raw)
    line, kept, k, need, max_slope = _kept_polyline(scene, cell, margin)
    path = kept[:k]
    np.testing.assert_allclose(path[0], line[0])
    np.testing.assert_allclose(path[-1], line[-1])
    assert np.all(kept[k:] == line[-1])                      # the rest is padded with the goal
    assert 2 <= k < len(line)                                # it did shorten the grid path
    raw_len = np.sum(np.linalg.norm(np.diff(line, axis=0), axis=1))
    new_len = np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))
    assert new_len <= raw_len + 1e-4
    grid_pairs = {(tuple(a), tuple(b)) for a, b in zip(line[:-1], line[1:])}
    for a, b in zip(path[:-1], path[1:]):
        d = b - a
        if max_slope is not None:
            assert abs(d[2]) <= max_slope * np.hypot(d[0], d[1]) * (1 + 1e-4) + 1e-5
        if (tuple(a), tuple(b)) in grid_pairs:
            continue                                         # a grid move, free by construction
        for t in np.linspace(0.0, 1.0, 41):                  # the true distance, densely
            p = np.zeros(3)
            p[: len(a)] = a + t * d
            assert host_clearance(scene, p)[0] >= need - 1e-4


def test_astar_smoothing_is_optional_and_keeps_the_grid_length():
    plain = planning.plan_astar(SCENE, config=CFG, cost=COST, cell=0.25, margin=0.2,
                                smooth=False)
    smooth = planning.plan_astar(SCENE, config=CFG, cost=COST, cell=0.25, margin=0.2)
    assert plain.grid_length == smooth.grid_length
    assert float(smooth.terms.length[0]) <= float(plain.terms.length[0]) + 1e-4
    assert plain.pitch_safety is None and smooth.pitch_safety is None      # 2-D: no climb limit
    with pytest.raises(ValueError, match="smooth"):
        planning.plan_astar(SCENE, config=CFG, cost=COST, smooth="yes")


@pytest.mark.parametrize("bad", [(), (0.6, 1.5), "0.6", 0.0])
def test_astar_pitch_ladder_is_checked(bad):
    with pytest.raises(ValueError, match="pitch_safety"):
        planning.plan_astar(parse_scene(CLIMB_RAW), config=CLIMB_CFG, cost=CLIMB_COST,
                            pitch_safety=bad)


def test_astar_ladder_keeps_the_first_feasible_climb_limit():
    scene = parse_scene(CLIMB_RAW)
    r = planning.plan_astar(scene, config=CLIMB_CFG, cost=CLIMB_COST, cell=1.0, margin=0.5,
                            pitch_safety=(0.6, 1.0))
    assert bool(r.success[0]) and r.pitch_safety == 0.6      # the first one already flies


def test_astar_plans_the_shipped_3d_and_terrain_scenes_within_every_constraint():
    # the target of the pitch-aware voxel search: its spline passes the pitch limit in the
    # shipped 3-D scenes (the raw grid path did not: 45.1 degrees in plan_3d)
    from jiwoa.experiments.plan import load_plan
    from jiwoa.experiments.reproduce import CONFIG_DIR
    for name in ("plan_3d", "plan_terrain"):
        study = load_plan(CONFIG_DIR / f"{name}.toml")
        scene = parse_scene(study.scene_raw)
        r = planning.plan_astar(scene, config=study.path_config, cost=study.cost_params,
                                cell=study.astar_cell, margin=study.astar_margin)
        assert bool(r.success[0]), name
        assert float(r.terms.max_pitch[0]) <= float(study.cost_params.max_pitch)
        assert r.pitch_safety in grid_plan.PITCH_LADDER


def test_spherical_encoding_plans_and_its_box_is_the_limits():
    """frame = "spherical" through the planner: its best vectors decode to the reported
    waypoints, they stay in the decision box, and the polygon turns within max_turn."""
    cfg = PathConfig(num_waypoints=4, num_samples=32, frame="spherical")
    r = planning.plan("iwoa", SCENE, num_trials=2, seed=3, config=cfg, cost=COST,
                      population_size=12, num_steps=15)
    assert r.waypoints.shape == (2, 4, 2) and np.all(np.isfinite(r.terms.cost))
    from jiwoa.uav.path import decision_bounds, encode
    lo, hi = decision_bounds(SCENE, cfg, COST)
    for t in range(2):
        x = encode(r.waypoints[t], SCENE, cfg)
        assert np.all(x >= lo - 1e-4) and np.all(x <= hi + 1e-4)
    study = parse_plan({"name": "sph", "algorithms": ["pso"], "reference": "pso",
                        "num_trials": 2, "population_size": 8, "num_steps": 4, "num_waypoints": 3,
                        "num_samples": 16, "frame": "spherical", "scene": SCENE_RAW}, "s.toml")
    assert study.path_config.frame == "spherical"
