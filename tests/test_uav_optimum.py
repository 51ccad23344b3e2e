"""The exact shortest path among circles (``jiwoa.uav.optimum``): closed forms, infeasible
scenes, the box, degenerate contacts, and random scenes against the independent grid bound."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from jiwoa.uav.optimum import ARC_STEP_DEG, grid_shortest_length, shortest_path_circles

BOX_LO, BOX_HI = np.array([0.0, 0.0]), np.array([10.0, 10.0])
RES = 150
H = 10.0 / (RES - 1)
DIRECTION_FACTOR = 2 * math.sin(math.atan(0.5) / 2) / math.sin(math.atan(0.5))  # ~1.0275


def _polyline_length(points):
    return float(np.sum(np.hypot(*np.diff(points, axis=0).T)))


def _check_polyline(res, centers, radii, start, goal, lower=None, upper=None):
    """The polyline runs start -> goal, stays outside every disc (its vertices exactly, its
    chords up to the sagitta of the arc sampling), inside the box, and has the right length."""
    pts = res.points
    assert pts.ndim == 2 and pts.shape[1] == 2 and len(pts) >= 2
    np.testing.assert_allclose(pts[0], start, atol=1e-12)
    np.testing.assert_allclose(pts[-1], goal, atol=1e-12)
    centers = np.asarray(centers, float).reshape(-1, 2)
    radii = np.asarray(radii, float).reshape(-1)
    if len(radii):
        d = np.hypot(*(pts[:, None, :] - centers[None]).transpose(2, 0, 1))
        assert np.all(d >= radii[None] - 1e-7)
        # Chords between consecutive samples: closest approach to every centre.
        p, q = pts[:-1], pts[1:]
        dq = q - p
        l2 = np.maximum(np.einsum("mi,mi->m", dq, dq), 1e-300)
        w = centers[None] - p[:, None]
        t = np.clip(np.einsum("mki,mi->mk", w, dq) / l2[:, None], 0, 1)
        e = w - t[..., None] * dq[:, None]
        dist = np.hypot(e[..., 0], e[..., 1])
        sag = math.cos(math.radians(ARC_STEP_DEG) / 2)
        assert np.all(dist >= radii[None] * sag - 1e-7)
    if lower is not None:
        assert np.all(pts >= np.asarray(lower) - 1e-7)
        assert np.all(pts <= np.asarray(upper) + 1e-7)
    pl = _polyline_length(pts)
    rel = math.radians(ARC_STEP_DEG) ** 2 / 24  # chord vs arc
    assert pl <= res.length + 1e-9
    assert pl >= res.length * (1 - 1.5 * rel) - 1e-9


def _around_one_circle(cy, r, a, side):
    """Length from (-a, 0) to (a, 0) around the circle at (0, cy) on ``side`` ('above'/'below'),
    computed from the tangent point by hand (independent of the module)."""
    D = math.hypot(a, cy)
    alpha = math.atan2(-cy, -a)  # direction from the centre to the start
    beta = math.acos(r / D)
    cands = [(alpha + beta) % (2 * math.pi), (alpha - beta) % (2 * math.pi)]
    if side == "above":
        th = max(cands, key=math.sin)  # in (pi/2, pi)
        arc = 2 * (th - math.pi / 2)
    else:
        th = min(cands, key=math.sin)  # in (pi, 3 pi/2)
        arc = 2 * (1.5 * math.pi - th)
    return 2 * math.sqrt(D * D - r * r) + r * arc


# --------------------------------------------------------------------------- closed forms

@pytest.mark.parametrize("lower,upper", [(None, None), ([-10, -10], [10, 10])])
def test_no_obstacles_is_the_segment(lower, upper):
    s, g = np.array([-2.0, 1.0]), np.array([3.0, -4.5])
    res = shortest_path_circles(np.zeros((0, 2)), np.zeros(0), s, g, lower, upper)
    assert res.found and res.num_nodes == 2
    assert res.length == pytest.approx(np.hypot(*(g - s)), abs=1e-12)
    np.testing.assert_allclose(res.points, [s, g])
    same = shortest_path_circles([], [], s, s)
    assert same.found and same.length == 0.0


@pytest.mark.parametrize("D,r,angle,centre", [
    (3.0, 1.0, 0.0, (0, 0)), (2.0, 1.9, 0.7, (5, -3)), (10.0, 0.5, 2.0, (-1, 2)),
    (1.0001, 1.0, -1.2, (0, 0))])
def test_one_circle_on_the_line_closed_form(D, r, angle, centre):
    c = np.array(centre, float)
    u = np.array([math.cos(angle), math.sin(angle)])
    s, g = c - D * u, c + D * u
    res = shortest_path_circles([c], [r], s, g)
    expected = 2 * math.sqrt(D * D - r * r) + r * (math.pi - 2 * math.acos(r / D))
    assert res.found
    assert res.length == pytest.approx(expected, abs=1e-9)
    assert res.num_nodes == 6  # start, goal, 2 + 2 tangent points
    _check_polyline(res, [c], [r], s, g)


def test_circle_off_the_line_is_ignored():
    s, g = np.array([0.0, 0.0]), np.array([10.0, 0.0])
    res = shortest_path_circles([[5.0, 1.5], [2.0, -3.0]], [1.0, 2.0], s, g)
    assert res.found and res.length == pytest.approx(10.0, abs=1e-12)
    # Exactly tangent to the line: touching is allowed.
    res = shortest_path_circles([[5.0, 1.0]], [1.0], s, g)
    assert res.length == pytest.approx(10.0, abs=1e-12)


def test_start_on_the_boundary_follows_the_circle():
    res = shortest_path_circles([[0.0, 0.0]], [1.0], [-1.0, 0.0], [1.0, 0.0])
    assert res.found and res.length == pytest.approx(math.pi, abs=1e-12)
    _check_polyline(res, [[0.0, 0.0]], [1.0], [-1.0, 0.0], [1.0, 0.0])


# --------------------------------------------------------------------------- the box

def test_box_forces_the_longer_side():
    c, r, a = (0.0, -0.3), 1.0, 3.0
    s, g = [-a, 0.0], [a, 0.0]
    free = shortest_path_circles([c], [r], s, g)
    above, below = _around_one_circle(c[1], r, a, "above"), _around_one_circle(c[1], r, a, "below")
    assert above < below
    assert free.length == pytest.approx(above, abs=1e-9)
    # The top of the circle is at y = 0.7; a ceiling at 0.5 closes the upper side.
    lo, hi = [-5.0, -5.0], [5.0, 0.5]
    boxed = shortest_path_circles([c], [r], s, g, lo, hi)
    assert boxed.found and boxed.length == pytest.approx(below, abs=1e-9)
    _check_polyline(boxed, [c], [r], s, g, lo, hi)
    assert np.all(boxed.points[:, 1] <= 1e-12)
    # A box that does not bind changes nothing.
    loose = shortest_path_circles([c], [r], s, g, [-5, -5], [5, 5])
    assert loose.length == pytest.approx(free.length, abs=1e-12)
    # Only one side given: the other is unbounded.
    assert shortest_path_circles([c], [r], s, g, upper=hi).length == pytest.approx(below, abs=1e-9)


def test_circle_touching_the_wall_leaves_a_passable_cusp():
    # The circle touches the ceiling at (5, 10); a path along the ceiling is straight.
    res = shortest_path_circles([[5.0, 9.0]], [1.0], [0.0, 10.0], [10.0, 10.0], BOX_LO, BOX_HI)
    assert res.found and res.length == pytest.approx(10.0, abs=1e-12)


def test_outside_the_box_raises():
    with pytest.raises(ValueError, match="goal"):
        shortest_path_circles([], [], [1.0, 1.0], [11.0, 1.0], BOX_LO, BOX_HI)
    with pytest.raises(ValueError, match="lower"):
        shortest_path_circles([], [], [1.0, 1.0], [2.0, 1.0], [5, 5], [0, 0])


# --------------------------------------------------------------------------- no path

def test_wall_of_overlapping_circles():
    centers, radii = [[5.0, 1.0], [5.0, 3.0]], [1.5, 1.5]
    s, g = [1.0, 2.0], [9.0, 2.0]
    lo, hi = [0.0, 0.0], [10.0, 4.0]
    res = shortest_path_circles(centers, radii, s, g, lo, hi)
    assert not res.found and res.length == math.inf and res.points.shape == (0, 2)
    assert grid_shortest_length(centers, radii, s, g, lo, hi, 60) == math.inf
    # Without the box the wall can be walked around.
    free = shortest_path_circles(centers, radii, s, g)
    assert free.found and free.length > 8.0
    _check_polyline(free, centers, radii, s, g)


def test_ring_enclosing_the_start():
    ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    centers = 3.0 * np.stack([np.cos(ang), np.sin(ang)], axis=1)  # spacing 1.55 < 2 r
    radii = np.ones(12)
    for s, g in (([0.0, 0.0], [10.0, 0.0]), ([10.0, 0.0], [0.0, 0.0])):
        res = shortest_path_circles(centers, radii, s, g)
        assert not res.found and res.length == math.inf
    assert grid_shortest_length(centers, radii, [0, 0], [8, 0], [-9, -9], [9, 9], 60) == math.inf
    # Inside the ring the start can still reach an inner goal.
    inner = shortest_path_circles(centers, radii, [0.0, 0.0], [1.0, 0.5])
    assert inner.found and inner.length == pytest.approx(math.hypot(1.0, 0.5))


# --------------------------------------------------------------------------- degenerate contacts

def test_touching_and_overlapping_pairs():
    s, g = [0.0, 0.0], [10.0, 0.0]
    touching = shortest_path_circles([[5, 1], [5, -1]], [1, 1], s, g)  # contact at (5, 0)
    assert touching.found and touching.length == pytest.approx(10.0, abs=1e-12)
    gap = shortest_path_circles([[5, 1.0005], [5, -1.0005]], [1, 1], s, g)
    assert gap.length == pytest.approx(10.0, abs=1e-12)
    overlap = shortest_path_circles([[5, 0.9995], [5, -0.9995]], [1, 1], s, g)
    assert overlap.found and overlap.length > 10.5
    # Around the pair: the union's outer hull from (0,0) to (10,0), checked against the grid.
    ub = grid_shortest_length([[5, 0.9995], [5, -0.9995]], [1, 1], s, g, [-1, -4], [11, 4], 150)
    assert overlap.length <= ub + 1e-9 and ub <= DIRECTION_FACTOR * overlap.length + 4 * 12 / 149
    _check_polyline(overlap, [[5, 0.9995], [5, -0.9995]], [1, 1], s, g)


def test_contained_and_duplicate_circles_change_nothing():
    centers, radii = [[5.0, 0.3], [2.0, -1.0]], [1.5, 0.8]
    s, g = [0.0, 0.0], [10.0, 0.5]
    base = shortest_path_circles(centers, radii, s, g)
    more = shortest_path_circles(centers + [[5.2, 0.4], [5.0, 0.3]], radii + [0.5, 1.5], s, g)
    assert more.found and more.length == pytest.approx(base.length, abs=1e-12)


def test_inside_an_obstacle_raises():
    centers, radii = [[5.0, 5.0], [0.0, 0.0]], [1.0, 1.0]
    with pytest.raises(ValueError, match=r"start .* obstacle 1"):
        shortest_path_circles(centers, radii, [0.2, 0.1], [3.0, 0.0])
    with pytest.raises(ValueError, match=r"goal .* obstacle 0"):
        shortest_path_circles(centers, radii, [-3.0, 0.0], [5.5, 5.0])
    with pytest.raises(ValueError, match="start"):
        grid_shortest_length(centers, radii, [0.2, 0.1], [3.0, 3.0], [-5, -5], [5, 5], 20)


# --------------------------------------------------------------------------- random scenes

def _min_positive_gap(centers, radii, lo, hi):
    gaps = []
    for i in range(len(radii)):
        for j in range(i + 1, len(radii)):
            gaps.append(np.hypot(*(centers[i] - centers[j])) - radii[i] - radii[j])
        gaps += [centers[i, 0] - radii[i] - lo[0], hi[0] - centers[i, 0] - radii[i],
                 centers[i, 1] - radii[i] - lo[1], hi[1] - centers[i, 1] - radii[i]]
    gaps = [x for x in gaps if x > 0]
    return min(gaps) if gaps else math.inf


def _fit_scene(centers, radii, s, g):
    """Shrink circles that would swallow the start or the goal; drop the tiny ones."""
    centers, radii = np.asarray(centers, float).reshape(-1, 2), np.asarray(radii, float)
    if len(radii):
        clear = np.minimum(np.hypot(*(centers - s).T), np.hypot(*(centers - g).T)) - 0.05
        radii = np.minimum(radii, clear)
        keep = radii > 0.1
        centers, radii = centers[keep], radii[keep]
    return centers, radii


coord = st.floats(-1.0, 11.0, allow_nan=False)
inner = st.floats(0.1, 9.9, allow_nan=False)


@st.composite
def scenes(draw):
    k = draw(st.integers(0, 6))
    centers = np.array([[draw(coord), draw(coord)] for _ in range(k)]).reshape(-1, 2)
    radii = np.array([draw(st.floats(0.3, 2.5)) for _ in range(k)])
    s = np.array([draw(inner), draw(inner)])
    g = np.array([draw(inner), draw(inner)])
    centers, radii = _fit_scene(centers, radii, s, g)
    return centers, radii, s, g


def _compare_with_grid(centers, radii, s, g):
    res = shortest_path_circles(centers, radii, s, g, BOX_LO, BOX_HI)
    ub = grid_shortest_length(centers, radii, s, g, BOX_LO, BOX_HI, RES)
    straight = float(np.hypot(*(g - s)))
    if not res.found:
        assert ub == math.inf  # no path at all, so none on the grid either
        return res, ub
    assert straight - 1e-9 <= res.length <= ub + 1e-6
    if math.isfinite(ub) and _min_positive_gap(centers, radii, BOX_LO, BOX_HI) >= 4 * H:
        assert ub <= DIRECTION_FACTOR * res.length + 4 * H
    _check_polyline(res, centers, radii, s, g, BOX_LO, BOX_HI)
    return res, ub


@settings(max_examples=50)
@given(scenes())
def test_random_scenes_against_the_grid(scene):
    _compare_with_grid(*scene)


@pytest.mark.parametrize("seed", range(4))
def test_wide_gap_scenes_are_within_a_few_percent_of_the_grid(seed):
    """Scenes with detours and no narrow gaps: the grid bound must also be close."""
    rng = np.random.default_rng(seed)
    while True:
        k = int(rng.integers(3, 7))
        s = np.array([0.3, rng.uniform(0.5, 9.5)])
        g = np.array([9.7, rng.uniform(0.5, 9.5)])
        centers, radii = _fit_scene(rng.uniform(1, 9, (k, 2)), rng.uniform(0.5, 2.0, k), s, g)
        if _min_positive_gap(centers, radii, BOX_LO, BOX_HI) < 4 * H:
            continue
        res = shortest_path_circles(centers, radii, s, g, BOX_LO, BOX_HI)
        if res.found and res.length > np.hypot(*(g - s)) + 0.05:
            break
    res, ub = _compare_with_grid(centers, radii, s, g)
    assert ub <= DIRECTION_FACTOR * res.length + 4 * H


@given(scenes(), st.floats(0, 2 * math.pi), st.floats(-50, 50), st.floats(-50, 50))
def test_rigid_motion_and_reversal_invariance(scene, angle, tx, ty):
    centers, radii, s, g = scene
    res = shortest_path_circles(centers, radii, s, g)
    back = shortest_path_circles(centers, radii, g, s)
    assert back.found == res.found
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    t = np.array([tx, ty])
    moved = shortest_path_circles(centers @ rot.T + t, radii, rot @ s + t, rot @ g + t)
    assert moved.found == res.found
    if res.found:
        assert back.length == pytest.approx(res.length, rel=1e-9, abs=1e-9)
        assert moved.length == pytest.approx(res.length, rel=1e-8, abs=1e-8)
