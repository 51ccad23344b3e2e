"""The exact shortest collision-free path among circular obstacles in the plane (host-side NumPy).

This is the reference optimum that the 2-D UAV path planners are compared against. The caller
passes circles that are already inflated by the vehicle's safety radius, so the vehicle is a
point and the free space is the plane (optionally an axis-aligned box) minus the *open* discs:
a path may touch a circle but not enter it.

Method: the tangent visibility graph
    A shortest path in this free space is made of straight segments and arcs of the obstacle
    circles, joined with a common tangent (it is C^1 wherever it touches a circle). Every
    segment therefore lies on a line tangent to the circles at its ends: start-goal, start or
    goal to one circle (two tangents each), or circle to circle (two outer and, when the discs
    are disjoint, two inner bitangents). Their tangent points are the graph's nodes, together
    with the start and the goal. The edges are

    * straight: each of those tangent segments that does not pass through the open interior of
      any circle (exact point-segment distance against every centre), and the start-goal
      segment;
    * arcs: on each circle, between every two angularly consecutive nodes of that circle, the
      arc joining them (so with n nodes on a circle there are n arcs that tile the circle),
      length ``r * delta_angle``, valid when it does not enter any other circle. The part of
      circle i inside disc j is one open angular interval, centred on the direction of j's
      centre with half-width ``arccos((d^2 + r_i^2 - r_j^2) / (2 r_i d))`` (empty, or all of
      circle i); the arc is valid when it misses every such interval.

    Nodes inside another disc, or outside the box, are dropped. Dijkstra (``heapq``) from the
    start then gives the length and the node sequence; arcs are sampled every <= 1 degree for
    the returned polyline.

Exactness
    Every graph path is a feasible curve (each edge is checked exactly, up to the tolerance
    below), so the graph distance is >= the optimum. Conversely the optimum (which exists: the
    free space is closed) is C^1 at its contacts and straight away from them, so it is a
    sequence of the tangent segments above and of arcs between tangent points; each arc is a
    union of consecutive arc edges, which are all valid because the arc stays in the free
    space. Hence the graph distance equals the optimum. Paths with a cusp (arriving on a
    tangent and leaving backwards along the circle) are in the graph too; they are feasible,
    just never shorter, so they do no harm.

    Overlapping circles: their union has concave corners where the circles cross; a shortest
    path never passes through such a corner (a chord near it is shorter and free), so no node
    is needed there. Inner bitangents of overlapping circles do not exist and are not built; a
    circle inside another one loses all its nodes and arcs. Identical circles are harmless.

    The box: segments between two points of the (convex) box stay in it, so only nodes and arcs
    are checked: an arc lies in the box iff its end points and the axis-extreme points of the
    circle that it passes (angles 0, 90, 180, 270 degrees) do. Restricting the graph this way
    is *still exact*, not merely an upper bound. Where the box wall meets the free space it is
    locally convex (a half-plane, a box corner, or a wedge of angle < 180 degrees where a circle
    crosses the wall), and a shortest path cannot bend at a locally convex part of the boundary
    (a chord near the bend is shorter and still free). So the box only ever removes candidate
    pieces and never adds a new kind of piece: the box-constrained optimum is still made of
    tangent segments and circle arcs that lie inside the box, and those are exactly the graph
    edges that survive the box checks. A segment that runs along a wall, or an arc of a circle
    that touches a wall from inside, is an ordinary edge (touching is allowed).

Tolerance and degenerate contacts
    ``tol = 1e-9 * scale`` (scale = the scene's largest coordinate or radius, at least 1).
    A point is inside a circle when its distance to the centre is < ``r - tol``; an arc enters
    circle j when it meets the part of circle i closer than ``r_j - tol`` to j's centre; a node
    is outside the box when it is beyond a wall by more than ``tol``. Gaps of width zero (two
    touching circles, a circle touching a wall, three circles on one tangent line) are
    therefore passable, and so are overlaps smaller than ``tol``; the result is exact for the
    closed free space up to this tolerance and ordinary floating-point rounding. A planner that
    needs a strictly positive clearance should inflate the radii a little more.

Cost
    With K circles there are ``2 + 4K + 4K(K - 1)`` candidate nodes and O(K^2) candidate
    segments, each tested against all K circles (vectorised), so building is O(K^3) NumPy work
    and Dijkstra is O(E log N): instant for the scenes of the paper (tens of circles).

``grid_shortest_length`` is an independent, much cruder cross-check used by the tests: Dijkstra
on a square grid with 16-connectivity whose edges are validated with the same exact
segment-circle test. It is an upper bound on the true length; as the resolution grows it tends
to the shortest length in the 16-direction metric, which exceeds the Euclidean one by at most
``2 sin(atan(1/2) / 2) / sin(atan(1/2)) - 1 ~ 2.75 %`` (0 for paths along the 16 directions), and
gaps narrower than about a cell are lost.

Longer than 450 lines: one algorithm (visibility graph of tangent segments and arcs, then
Dijkstra), about 310 lines of code and 120 of documentation of the geometry. Splitting the
tangent geometry from the search would make public what only this search uses.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

__all__ = ["ShortestPath", "shortest_path_circles", "grid_shortest_length", "ARC_STEP_DEG"]

ARC_STEP_DEG = 1.0  # the largest angle between consecutive polyline samples of an arc
_TWO_PI = 2.0 * math.pi
_REL_TOL = 1e-9
_CHUNK = 1 << 21  # segment-circle pairs per vectorised block


@dataclass(frozen=True)
class ShortestPath:
    """Result of :func:`shortest_path_circles`.

    ``found``      whether the goal is reachable;
    ``length``     the shortest length (``inf`` when not found);
    ``points``     ``[m, 2]`` polyline from start to goal (arcs sampled every <= ``ARC_STEP_DEG``
                   degrees, the samples lying on the circles); ``[0, 2]`` when not found;
    ``num_nodes``  the number of nodes of the visibility graph (after dropping nodes inside an
                   obstacle or outside the box).
    """

    found: bool
    length: float
    points: np.ndarray
    num_nodes: int


# --------------------------------------------------------------------------- input handling

def _point(name: str, value) -> np.ndarray:
    p = np.asarray(value, dtype=float).reshape(-1)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be 2 finite numbers, got {value!r}")
    return p


def _scene(centers, radii, start, goal, lower, upper):
    """Validated arrays (circles of radius 0 dropped), the tolerance and original indices."""
    c = np.asarray(centers, dtype=float)
    if c.size == 0:
        c = c.reshape(0, 2)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"centers must have shape [K, 2], got {c.shape}")
    r = np.asarray(radii, dtype=float)
    if r.size == 0:
        r = r.reshape(0)
    if r.shape != (c.shape[0],):
        raise ValueError(f"radii must have shape [{c.shape[0]}], got {r.shape}")
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r))):
        raise ValueError("centers and radii must be finite")
    if np.any(r < 0):
        raise ValueError("radii must be >= 0")
    s, g = _point("start", start), _point("goal", goal)
    lo = np.full(2, -np.inf) if lower is None else _point("lower", lower)
    hi = np.full(2, np.inf) if upper is None else _point("upper", upper)
    if np.any(lo > hi):
        raise ValueError(f"lower {lo} must be <= upper {hi}")

    parts = [np.abs(s), np.abs(g), np.abs(lo[np.isfinite(lo)]), np.abs(hi[np.isfinite(hi)]),
             (np.abs(c) + r[:, None]).reshape(-1)]
    scale = max(1.0, max(float(np.max(p)) for p in parts if p.size))
    tol = _REL_TOL * scale

    keep = np.flatnonzero(r > 0)
    c, r = c[keep], r[keep]
    for name, p in (("start", s), ("goal", g)):
        d = np.hypot(*(p[None, :] - c).T) if len(c) else np.zeros(0)
        inside = np.flatnonzero(d < r - tol)
        if inside.size:
            k = int(inside[0])
            raise ValueError(
                f"{name} {tuple(float(v) for v in p)} lies inside obstacle {int(keep[k])} "
                f"(centre {tuple(float(v) for v in c[k])}, radius {float(r[k])})")
        if np.any(p < lo - tol) or np.any(p > hi + tol):
            raise ValueError(f"{name} {tuple(float(v) for v in p)} lies outside the box "
                             f"[{tuple(lo.tolist())}, {tuple(hi.tolist())}]")
    return c, r, s, g, lo, hi, tol


def _segments_blocked(p: np.ndarray, q: np.ndarray, c: np.ndarray, r: np.ndarray,
                      tol: float) -> np.ndarray:
    """``[M]`` bool: segment ``p[m] -> q[m]`` comes closer than ``r - tol`` to some centre."""
    m = len(p)
    blocked = np.zeros(m, dtype=bool)
    if m == 0 or len(c) == 0:
        return blocked
    d = q - p
    l2 = np.einsum("mi,mi->m", d, d)
    l2 = np.where(l2 > 0, l2, 1.0)  # a point-segment has w.d = 0, hence t = 0
    lim2 = np.maximum(r - tol, 0.0) ** 2
    step = max(1, _CHUNK // len(c))
    for a in range(0, m, step):
        pa, da = p[a:a + step, None, :], d[a:a + step, None, :]
        w = c[None, :, :] - pa  # [b, K, 2]
        t = np.clip(np.einsum("bki,bki->bk", w, da) / l2[a:a + step, None], 0.0, 1.0)
        e = w - t[..., None] * da
        blocked[a:a + step] = np.any(np.einsum("bki,bki->bk", e, e) < lim2[None, :], axis=1)
    return blocked


def _unit(theta: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1)


# --------------------------------------------------------------------------- the graph

class _Nodes:
    """Growing node table: position, circle (-1 for start and goal) and angle on the circle."""

    def __init__(self, s, g):
        self.pos = [np.stack([s, g])]
        self.circ = [np.array([-1, -1])]
        self.ang = [np.full(2, np.nan)]
        self.n = 2

    def add_on_circles(self, c, r, circ, theta) -> np.ndarray:
        theta = np.mod(theta, _TWO_PI)
        self.pos.append(c[circ] + r[circ, None] * _unit(theta))
        self.circ.append(circ)
        self.ang.append(theta)
        ids = np.arange(self.n, self.n + len(circ))
        self.n += len(circ)
        return ids

    def arrays(self):
        return np.concatenate(self.pos), np.concatenate(self.circ), np.concatenate(self.ang)


def _candidates(c, r, s, g, tol):
    """All candidate nodes and tangent segments (pairs of node ids)."""
    k = len(c)
    nodes = _Nodes(s, g)
    seg_u, seg_v = [np.array([0])], [np.array([1])]  # the direct start-goal segment
    ids_k = np.arange(k)
    for src, p in ((0, s), (1, g)):  # two tangents from the start / the goal to every circle
        w = p[None, :] - c
        d = np.hypot(w[:, 0], w[:, 1])
        base = np.arctan2(w[:, 1], w[:, 0])
        beta = np.arccos(np.clip(r / np.maximum(d, 1e-300), -1.0, 1.0))  # 0 on the circle
        for sign in (1.0, -1.0):
            t = nodes.add_on_circles(c, r, ids_k, base + sign * beta)
            seg_u.append(np.full(k, src))
            seg_v.append(t)
    if k >= 2:
        i, j = np.triu_indices(k, 1)
        dv = c[j] - c[i]
        d = np.hypot(dv[:, 0], dv[:, 1])
        phi = np.arctan2(dv[:, 1], dv[:, 0])
        ri, rj = r[i], r[j]
        # Outer bitangents: common unit normal n with n.(cj - ci) = ri - rj.
        m = d > np.abs(ri - rj)
        beta = np.arccos(np.clip((ri[m] - rj[m]) / d[m], -1.0, 1.0))
        for sign in (1.0, -1.0):
            th = phi[m] + sign * beta
            seg_u.append(nodes.add_on_circles(c, r, i[m], th))
            seg_v.append(nodes.add_on_circles(c, r, j[m], th))
        # Inner bitangents: normal n on circle i and -n on circle j, n.(cj - ci) = ri + rj.
        m = d >= ri + rj - tol
        beta = np.arccos(np.clip((ri[m] + rj[m]) / d[m], -1.0, 1.0))
        for sign in (1.0, -1.0):
            th = phi[m] + sign * beta
            seg_u.append(nodes.add_on_circles(c, r, i[m], th))
            seg_v.append(nodes.add_on_circles(c, r, j[m], th + math.pi))
    return nodes.arrays(), np.concatenate(seg_u), np.concatenate(seg_v)


def _blocking_intervals(c, r, tol):
    """For each ordered pair (i, j): the open angular interval of circle i inside disc j.

    Returns ``full [K, K]`` (all of circle i is inside j), ``has [K, K]`` (a proper interval),
    ``lo [K, K]`` (its start angle) and ``width [K, K]`` (its angular width, in (0, 2 pi)).
    """
    k = len(c)
    dv = c[None, :, :] - c[:, None, :]
    d = np.hypot(dv[..., 0], dv[..., 1])
    psi = np.arctan2(dv[..., 1], dv[..., 0])
    ri = np.broadcast_to(r[:, None], (k, k))
    rj = np.broadcast_to(r[None, :] - tol, (k, k))  # "inside" means closer than r_j - tol
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = (d * d + ri * ri - rj * rj) / (2.0 * ri * d)
    concentric = d == 0
    positive = rj > 0
    full = positive & np.where(concentric, ri < rj, kappa <= -1.0)
    has = positive & ~concentric & (kappa > -1.0) & (kappa < 1.0)
    gam = np.arccos(np.clip(np.where(has, kappa, 1.0), -1.0, 1.0))
    np.fill_diagonal(full, False)
    np.fill_diagonal(has, False)
    return full, has, np.mod(psi - gam, _TWO_PI), 2.0 * gam


def _arc_edges(c, r, lo, hi, tol, circ, ang):
    """Valid arcs between angularly consecutive nodes of each circle.

    Returns ``(u, v, circle, start_angle, delta)``: the arc runs counter-clockwise from node u at
    ``start_angle`` by ``delta`` to node v.
    """
    k = len(c)
    if k == 0:
        z = np.zeros(0, dtype=int)
        return z, z, z, np.zeros(0), np.zeros(0)
    full, has, blo, bwidth = _blocking_intervals(c, r, tol)
    # Which axis-extreme points (angles 0, pi/2, pi, 3pi/2) of each circle are outside the box.
    extremes = np.array([0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi])
    out = np.stack([c[:, 0] + r > hi[0] + tol, c[:, 1] + r > hi[1] + tol,
                    c[:, 0] - r < lo[0] - tol, c[:, 1] - r < lo[1] - tol], axis=1)  # [K, 4]
    us, vs, cs, a0s, dls = [], [], [], [], []
    order = np.lexsort((ang, circ))
    circ_sorted = circ[order]
    starts = np.searchsorted(circ_sorted, np.arange(k))
    ends = np.searchsorted(circ_sorted, np.arange(k), side="right")
    for i in range(k):
        ids = order[starts[i]:ends[i]]
        if len(ids) < 2:
            continue
        th = ang[ids]
        u, v = ids, np.roll(ids, -1)
        delta = np.empty(len(ids))
        delta[:-1] = np.diff(th)
        delta[-1] = th[0] + _TWO_PI - th[-1]
        bad = np.zeros(len(ids), dtype=bool)
        if np.any(full[i]):
            bad[:] = True
        else:
            js = np.flatnonzero(has[i])
            if js.size:
                s = np.mod(blo[i, js][None, :] - th[:, None], _TWO_PI)  # interval start, rel.
                hit = (s < delta[:, None]) | (s + bwidth[i, js][None, :] > _TWO_PI)
                bad |= np.any(hit, axis=1)
            if np.any(out[i]):
                rel = np.mod(extremes[None, :] - th[:, None], _TWO_PI)
                bad |= np.any((rel <= delta[:, None]) & out[i][None, :], axis=1)
        ok = ~bad
        us.append(u[ok])
        vs.append(v[ok])
        cs.append(np.full(int(ok.sum()), i))
        a0s.append(th[ok])
        dls.append(delta[ok])
    if not us:
        z = np.zeros(0, dtype=int)
        return z, z, z, np.zeros(0), np.zeros(0)
    return (np.concatenate(us), np.concatenate(vs), np.concatenate(cs), np.concatenate(a0s),
            np.concatenate(dls))


def _dijkstra(n, eu, ev, ew, source, target):
    adj = [[] for _ in range(n)]
    for e, (u, v, w) in enumerate(zip(eu.tolist(), ev.tolist(), ew.tolist())):
        adj[u].append((v, w, e, 1))
        adj[v].append((u, w, e, -1))
    dist = [math.inf] * n
    pred = [None] * n
    dist[source] = 0.0
    heap = [(0.0, source)]
    done = [False] * n
    while heap:
        du, u = heapq.heappop(heap)
        if done[u]:
            continue
        done[u] = True
        if u == target:
            break
        for v, w, e, direction in adj[u]:
            nd = du + w
            if nd < dist[v]:
                dist[v] = nd
                pred[v] = (u, e, direction)
                heapq.heappush(heap, (nd, v))
    return dist, pred


def shortest_path_circles(centers, radii, start, goal, lower=None, upper=None) -> ShortestPath:
    """The exact shortest path from ``start`` to ``goal`` avoiding the open discs.

    ``centers [K, 2]`` and ``radii [K]`` (already inflated by the safety radius; K may be 0),
    ``start``, ``goal [2]``; optional box ``lower``, ``upper [2]`` (either may be omitted: that
    side is unbounded) that the path must stay within. Raises ``ValueError`` when the start or
    the goal lies inside an obstacle (the message names which, and the obstacle's index) or
    outside the box. See the module docstring for the method and why it is exact.
    """
    c, r, s, g, lo, hi, tol = _scene(centers, radii, start, goal, lower, upper)

    (pos, circ, ang), seg_u, seg_v = _candidates(c, r, s, g, tol)

    # Drop nodes outside the box or inside another disc (start and goal were validated).
    keep = np.all((pos >= lo - tol) & (pos <= hi + tol), axis=1)
    if len(c):
        lim2 = np.maximum(r - tol, 0.0) ** 2
        step = max(1, _CHUNK // len(c))
        for a in range(0, len(pos), step):
            w = pos[a:a + step, None, :] - c[None, :, :]
            keep[a:a + len(w)] &= ~np.any(np.einsum("bki,bki->bk", w, w) < lim2, axis=1)
    keep[:2] = True
    new_id = np.full(len(pos), -1)
    new_id[keep] = np.arange(int(keep.sum()))
    pos, circ, ang = pos[keep], circ[keep], ang[keep]
    n = len(pos)

    sm = keep[seg_u] & keep[seg_v]
    su, sv = new_id[seg_u[sm]], new_id[seg_v[sm]]
    ok = ~_segments_blocked(pos[su], pos[sv], c, r, tol)
    su, sv = su[ok], sv[ok]
    sw = np.hypot(*(pos[sv] - pos[su]).T)

    au, av, acirc, a0, adelta = _arc_edges(c, r, lo, hi, tol, circ, ang)
    aw = r[acirc] * adelta if len(acirc) else np.zeros(0)

    ns = len(su)
    eu = np.concatenate([su, au]).astype(int)
    ev = np.concatenate([sv, av]).astype(int)
    ew = np.concatenate([sw, aw])
    dist, pred = _dijkstra(n, eu, ev, ew, 0, 1)

    if not math.isfinite(dist[1]):
        return ShortestPath(False, math.inf, np.zeros((0, 2)), n)

    chain = []
    v = 1
    while v != 0:
        u, e, direction = pred[v]
        chain.append((u, v, e, direction))
        v = u
    pts = [s]
    step = math.radians(ARC_STEP_DEG)
    for u, v, e, direction in reversed(chain):
        if e < ns:
            pts.append(pos[v][None, :])
            continue
        k = e - ns
        i, delta = int(acirc[k]), float(adelta[k])
        theta0 = float(a0[k]) if direction > 0 else float(a0[k]) + delta
        sweep = delta if direction > 0 else -delta
        m = max(1, math.ceil(abs(sweep) / step))
        th = theta0 + sweep * np.arange(1, m + 1) / m
        arc = c[i] + r[i] * _unit(th)
        arc[-1] = pos[v]
        pts.append(arc)
    points = np.concatenate([p.reshape(-1, 2) for p in pts])
    if len(points) > 2:  # drop repeated points from zero-length edges, keep both ends
        step_len = np.hypot(*np.diff(points, axis=0).T)
        keep_pt = np.concatenate([[True], step_len > tol])
        keep_pt[-1] = True
        points = points[keep_pt]
        if len(points) >= 3 and np.hypot(*(points[-1] - points[-2])) <= tol:
            points = np.delete(points, -2, axis=0)
    return ShortestPath(True, float(dist[1]), points, n)


# --------------------------------------------------------------------------- grid cross-check

_GRID_MOVES = np.array([(1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (1, 2), (2, -1), (1, -2)])


def grid_shortest_length(centers, radii, start, goal, lower, upper, resolution: int = 150) -> float:
    """An upper bound on the shortest length, by Dijkstra on a grid with 16-connectivity.

    The box ``[lower, upper]`` is covered by square cells of side ``h = max(extent) /
    (resolution - 1)``. Grid points in the free space are joined by the 16 moves (+-1, 0),
    (0, +-1), (+-1, +-1), (+-2, +-1), (+-1, +-2) whose straight segment stays outside every open
    disc (the same exact segment test as the visibility graph); the start and the goal are
    joined to the free grid points within ``3 h`` (and to each other) by valid segments. Every
    grid path is a feasible polyline, so the result (``inf`` when the grid finds none) is
    >= the true shortest length; it tends to the 16-direction length (<= 2.75 % longer) as
    ``resolution`` grows, and misses gaps narrower than about ``h``. For tests only.
    """
    if lower is None or upper is None:
        raise ValueError("grid_shortest_length needs a finite box")
    c, r, s, g, lo, hi, tol = _scene(centers, radii, start, goal, lower, upper)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("grid_shortest_length needs a finite box")
    if resolution < 2:
        raise ValueError("resolution must be >= 2")
    ext = hi - lo
    h = float(np.max(ext)) / (resolution - 1)
    if h <= 0:
        return float(np.hypot(*(g - s)))
    nx, ny = (np.floor(ext / h + 1e-9).astype(int) + 1).tolist()
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    grid = lo[None, :] + h * np.stack([ix.ravel(), iy.ravel()], axis=1).astype(float)
    npts = len(grid)
    free = np.ones(npts, dtype=bool)
    for ck, rk in zip(c, r):
        w = grid - ck
        free &= np.einsum("ni,ni->n", w, w) >= max(rk - tol, 0.0) ** 2

    eu, ev, ew = [], [], []
    flat = ix * ny + iy
    for dx, dy in _GRID_MOVES:
        sx = slice(max(0, -dx), nx - max(0, dx))
        sy = slice(max(0, -dy), ny - max(0, dy))
        a = flat[sx, sy].ravel()
        b = (ix[sx, sy] + dx).ravel() * ny + (iy[sx, sy] + dy).ravel()
        m = free[a] & free[b]
        a, b = a[m], b[m]
        ok = ~_segments_blocked(grid[a], grid[b], c, r, tol)
        eu.append(a[ok])
        ev.append(b[ok])
        ew.append(np.full(int(ok.sum()), h * math.hypot(dx, dy)))

    si, gi = npts, npts + 1
    for idx, p in ((si, s), (gi, g)):
        near = np.flatnonzero(free & (np.hypot(*(grid - p).T) <= 3.0 * h))
        ok = ~_segments_blocked(np.repeat(p[None, :], len(near), axis=0), grid[near], c, r, tol)
        near = near[ok]
        eu.append(np.full(len(near), idx))
        ev.append(near)
        ew.append(np.hypot(*(grid[near] - p).T))
    if not _segments_blocked(s[None, :], g[None, :], c, r, tol)[0]:
        eu.append(np.array([si]))
        ev.append(np.array([gi]))
        ew.append(np.array([float(np.hypot(*(g - s)))]))

    eu, ev = np.concatenate(eu), np.concatenate(ev)
    ew = np.maximum(np.concatenate(ew), 1e-300)  # csgraph drops zero-weight entries
    graph = coo_matrix((ew, (eu, ev)), shape=(npts + 2, npts + 2)).tocsr()
    dist = dijkstra(graph, directed=False, indices=si)
    return float(dist[gi])
