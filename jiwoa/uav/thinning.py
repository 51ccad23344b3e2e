"""Thinning a planned path into waypoints, and re-checking the legs a vehicle flies.

The dense path (:attr:`PlanResult.samples`, the spline samples) is thinned by 3-D
Ramer-Douglas-Peucker within a cross-track ``tolerance`` (metres, default 0.5): every dense
sample lies within ``tolerance`` of the thinned polyline, the start and goal are kept. The
thinned polyline is then re-checked against the scene and the plan's limits, as a vehicle flies
it (straight legs between waypoints):

* collisions, with jiwoa's certified clearance (:func:`jiwoa.uav.path.segment_clearance`, in
  the scene's dtype, as the planner judged the path): every leg keeps ``safety_radius``;
* the turn at every waypoint: the angle between the horizontal directions of its two legs
  ``<= max_turn`` (legs shorter than ``TURN_TOLERANCE`` x the box diagonal turn by 0, as in the
  planner);
* the climb of every leg (3-D): ``|dz| - tan(max_pitch) |dxy| <= 0``;
* the altitude band (3-D): at the waypoints and, above ground (``altitude_reference =
  "agl"``), along every leg at steps of at most ``min(tolerance, 0.5)`` metres (a sampled
  check, as the planner's own band term; a band on z holds along a leg when it holds at its
  ends).

A leg that fails (for a turn: both legs of the waypoint) is thinned again with half the
tolerance over its stretch of samples, and so on (after ``MAX_HALVINGS`` halvings the stretch
keeps every dense sample: the dense path is what the planner judged, and a leg between two
consecutive samples is accepted as it is). The export records the certified clearance, the
largest turn and climb angle and the band check of the polyline it wrote, and how many legs
were thinned again for each reason.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import numpy as np

from jiwoa.uav.path import TURN_TOLERANCE, CostParams, segment_clearance
from jiwoa.uav.scene import Scene, host_ground

__all__ = ["DEFAULT_TOLERANCE", "MAX_HALVINGS", "BAND_STEP", "rdp", "polyline_deviation",
           "LegChecks", "leg_checks", "Thinning", "thin_certified"]

DEFAULT_TOLERANCE = 0.5   # metres of cross-track deviation
MAX_HALVINGS = 12
BAND_STEP = 0.5           # metres: the most between two band checks along a leg (agl)


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``[N, S]`` distances from points ``p [N, 3]`` to segments ``a -> b [S, 3]``."""
    ab = b - a
    den = np.maximum(np.einsum("sk,sk->s", ab, ab), 1e-300)
    t = np.clip(np.einsum("nsk,sk->ns", p[:, None, :] - a[None], ab) / den, 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - closest, axis=-1)


def rdp(points: Any, tolerance: float) -> np.ndarray:
    """Ramer-Douglas-Peucker indices of ``points [M, d]`` (any d; float64): the first and last
    kept, and every point within ``tolerance`` (point-to-segment distance, the points' units)
    of the thinned polyline. Iterative (no recursion limit)."""
    pts = np.asarray(points, dtype=np.float64)
    m = len(pts)
    if m <= 2:
        return np.arange(m)
    keep = np.zeros(m, dtype=bool)
    keep[[0, m - 1]] = True
    stack = [(0, m - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        d = _point_segment(pts[i + 1:j], pts[i][None], pts[j][None])[:, 0]
        k = int(np.argmax(d))
        if d[k] > tolerance:
            keep[i + 1 + k] = True
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return np.flatnonzero(keep)


def polyline_deviation(points: Any, indices: Any) -> float:
    """Largest distance from any of ``points [M, d]`` to the polyline through
    ``points[indices]`` (brute force over every segment)."""
    pts = np.asarray(points, dtype=np.float64)
    idx = np.asarray(indices)
    if len(idx) < 2:
        return float(np.max(np.linalg.norm(pts - pts[idx[0]], axis=-1)))
    return float(_point_segment(pts, pts[idx[:-1]], pts[idx[1:]]).min(axis=1).max())


_clearance = jax.jit(segment_clearance)


def _segments_clearance(points3: np.ndarray, pairs: list, scene: Scene, rows: int) -> np.ndarray:
    """Certified clearance of the segments ``points3[i] -> points3[j]`` for ``(i, j)`` in
    ``pairs``, in the scene's dtype, padded to ``rows`` segments (one compiled shape)."""
    i = np.array([p[0] for p in pairs] + [pairs[0][0]] * (rows - len(pairs)))
    j = np.array([p[1] for p in pairs] + [pairs[0][1]] * (rows - len(pairs)))
    dt = np.asarray(scene.lower).dtype
    c = _clearance(points3[i].astype(dt), points3[j].astype(dt), scene)
    return np.asarray(c, dtype=np.float64)[:len(pairs)]


class LegChecks(NamedTuple):
    """The limits of a polyline's legs as a vehicle flies them (module docstring).

    turn ``[K]``: the horizontal turn at each waypoint, radians (0 at the start and goal);
    pitch ``[K - 1]``: each leg's climb angle ``atan2(|dz|, |dxy|)``, radians (2-D: 0);
    turn_ok ``[K]``, pitch_ok ``[K - 1]``, band_ok ``[K - 1]``: within ``max_turn``,
    ``max_pitch`` and the altitude band (2-D: no pitch or band limit, True).
    """

    turn: np.ndarray
    pitch: np.ndarray
    turn_ok: np.ndarray
    pitch_ok: np.ndarray
    band_ok: np.ndarray


def _turns(pts: np.ndarray, short: float) -> np.ndarray:
    """Horizontal turn angle at each vertex of the polyline ``pts [K, 3]`` (0 at the ends and
    where a leg is shorter than ``short``)."""
    d = np.diff(pts[:, :2], axis=0)
    n = np.linalg.norm(d, axis=1)
    turn = np.zeros(len(pts))
    if len(d) < 2:
        return turn
    u, v, nu, nv = d[:-1], d[1:], n[:-1], n[1:]
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    ang = np.abs(np.arctan2(cross, np.einsum("sk,sk->s", u, v)))
    turn[1:-1] = np.where((nu > short) & (nv > short), ang, 0.0)
    return turn


def _band_ok(a: np.ndarray, b: np.ndarray, scene: Scene, step: float) -> np.ndarray:
    """``[S]``: every leg ``a -> b`` inside the altitude band (z at its ends; above ground,
    samples at most ``step`` apart along it)."""
    lo, hi = (float(v) for v in np.asarray(scene.altitude, dtype=np.float64))
    if scene.altitude_reference != "agl":
        z = np.stack([a[:, 2], b[:, 2]], -1)
        return np.all((z >= lo) & (z <= hi), axis=1)
    counts = np.maximum(2, np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(int) + 1)
    leg = np.repeat(np.arange(len(a)), counts)              # every leg's samples, in one array
    starts = np.cumsum(counts) - counts
    t = (np.arange(len(leg)) - starts[leg]) / (counts[leg] - 1)
    p = a[leg] + t[:, None] * (b - a)[leg]
    h = p[:, 2] - host_ground(scene, p[:, 0], p[:, 1])
    return np.logical_and.reduceat((h >= lo) & (h <= hi), starts)


def leg_checks(points: Any, scene: Scene, cost: CostParams | None = None,
               band_step: float = BAND_STEP) -> LegChecks:
    """The turn, climb and band checks of the polyline ``points [K, 2 or 3]`` (scene
    coordinates) against ``cost``'s ``max_turn`` and ``max_pitch`` (default
    :class:`jiwoa.uav.path.CostParams`) and the scene's band (module docstring)."""
    cost = CostParams() if cost is None else cost
    pts = np.asarray(points, dtype=np.float64)
    p3 = np.pad(pts, ((0, 0), (0, 3 - pts.shape[1])))
    turn = _turns(p3, TURN_TOLERANCE * scene.diagonal)
    turn_ok = turn <= float(cost.max_turn)
    legs = len(p3) - 1
    if scene.ndim == 2:
        return LegChecks(turn, np.zeros(legs), turn_ok, np.ones(legs, bool), np.ones(legs, bool))
    d = np.diff(p3, axis=0)
    dxy, dz = np.linalg.norm(d[:, :2], axis=1), np.abs(d[:, 2])
    pitch = np.arctan2(dz, dxy)
    pitch_ok = dz - math.tan(float(cost.max_pitch)) * dxy <= 0.0
    return LegChecks(turn, pitch, turn_ok, pitch_ok,
                     _band_ok(p3[:-1], p3[1:], scene, band_step))


class Thinning(NamedTuple):
    """The waypoints kept from a dense path and what they certify.

    indices: ``[K]`` sample indices (first and last included); clearance: certified lower
    bound (metres) of the distance from the thinned polyline to every obstacle; deviation:
    the largest distance of a dense sample from it (<= tolerance); refinements: how many
    thinned legs were thinned again (or replaced by the samples) for clearance;
    limit_refinements: how many for a turn, climb or band check; max_turn, max_pitch: the
    largest turn at a waypoint and climb angle of a leg (radians); within_limits: every
    waypoint and leg passes the turn, climb and band checks (:func:`leg_checks`; legs between
    two consecutive dense samples are the planner's path, taken as they are).
    """

    indices: np.ndarray
    clearance: float
    deviation: float
    refinements: int
    limit_refinements: int = 0
    max_turn: float = 0.0
    max_pitch: float = 0.0
    within_limits: bool = True


def thin_certified(points: Any, scene: Scene, tolerance: float = DEFAULT_TOLERANCE, *,
                   max_halvings: int = MAX_HALVINGS, cost: CostParams | None = None,
                   band_step: float | None = None) -> Thinning:
    """RDP-thin the dense path ``points [M, ndim]`` (scene coordinates; 2-D: the plane z = 0)
    within ``tolerance`` metres, halving the tolerance over any stretch whose thinned leg
    comes closer than the scene's ``safety_radius`` to an obstacle, or fails the turn, climb
    or band check of :func:`leg_checks` (``cost``'s limits; module docstring)."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3) or len(pts) < 2:
        raise ValueError(f"points must be [M >= 2, 2 or 3]; got shape {pts.shape}")
    p3 = np.pad(pts, ((0, 0), (0, 3 - pts.shape[1])))
    rows = len(p3) - 1
    safety = float(scene.safety_radius)
    floor = tolerance / 2.0 ** max_halvings
    step = min(tolerance, BAND_STEP) if band_step is None else float(band_step)

    def split(a: int, b: int, tol: float) -> list:
        half = tol / 2.0
        sub = (np.arange(a, b + 1) if half < floor else rdp(p3[a:b + 1], half) + a)
        return [(int(u), int(v), half) for u, v in zip(sub[:-1], sub[1:])]

    first = rdp(p3, tolerance)
    pending = [(int(a), int(b), tolerance) for a, b in zip(first[:-1], first[1:])]
    accepted: dict = {}              # (a, b) -> (tolerance, clearance) of the accepted legs
    refinements = limit_refinements = 0
    while True:
        while pending:               # collisions first (the certified clearance)
            clear = _segments_clearance(p3, [(a, b) for a, b, _ in pending], scene, rows)
            again = []
            for (a, b, tol), c in zip(pending, clear):
                if c >= safety or b - a == 1:
                    accepted[(a, b)] = (tol, float(c))
                    continue
                refinements += 1
                again += split(a, b, tol)
            pending = again
        legs = sorted(accepted)
        chk = leg_checks(p3[[legs[0][0]] + [b for _, b in legs]], scene, cost, step)
        bad = ~(chk.pitch_ok & chk.band_ok)
        bad[:-1] |= ~chk.turn_ok[1:-1]
        bad[1:] |= ~chk.turn_ok[1:-1]
        redo = [leg for leg, b in zip(legs, bad) if b and leg[1] - leg[0] > 1]
        if not redo:
            break
        for a, b in redo:
            limit_refinements += 1
            pending += split(a, b, accepted.pop((a, b))[0])
    idx = np.array([legs[0][0]] + [b for _, b in legs])
    clearance = min(c for _, c in accepted.values())
    ok = bool(chk.turn_ok.all() and chk.pitch_ok.all() and chk.band_ok.all())
    return Thinning(idx, clearance, polyline_deviation(p3, idx), refinements,
                    limit_refinements, float(chk.turn.max()), float(chk.pitch.max(initial=0.0)),
                    ok)
