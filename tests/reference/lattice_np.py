"""Plain-Python/NumPy transcription of jiwoa's best-first lattice search ("astar"), node by node.

The search of jiwoa/algorithms/lattice.py written with explicit loops over nodes and neighbours: an open
list sorted by fitness (greedy best-first, A* with g = 0), partial expansion of the best nodes
by exactly N neighbours a step, neighbours +- h along the axes clipped to the box, the lattice
step halved when no neighbour improves the best. Does not import jiwoa. The open list is a dict
of NumPy arrays with keys positions, fitness, axis, sign, cursor, remaining, filled.
"""

import numpy as np


def move(axis, sign, m, d):
    """(axis, sign) of move m of a node created by (axis, sign): same move, other axes, back."""
    if m == 0:
        return axis, sign
    if m == 2 * d - 1:
        return axis, -sign
    j = m - 1
    return (axis + 1 + j // 2) % d, (sign if j % 2 == 0 else -sign)


def slots(remaining, n):
    """[(node, offset)] for n slots, the due neighbours of the nodes taken in list order."""
    out = []
    for j, r in enumerate(remaining):
        for o in range(int(r)):
            if len(out) == n:
                return out
            out.append((j, o))
    return out


def merge(open_list, new):
    """Best C of the old list and the new nodes: by fitness, old before new, empties last."""
    cap = len(open_list["fitness"])
    keys = []
    for j in range(cap):
        keys.append((open_list["fitness"][j], not open_list["filled"][j], 0, j))
    for i in range(len(new["fitness"])):
        keys.append((new["fitness"][i], not new["filled"][i], 1, i))
    order = sorted(range(len(keys)), key=lambda t: keys[t])[:cap]
    out = {}
    for name in open_list:
        both = np.concatenate([np.asarray(open_list[name]), np.asarray(new[name])])
        out[name] = both[order]
    return out


def reopen(open_list, d):
    out = dict(open_list)
    out["remaining"] = np.where(open_list["filled"], 2 * d, 0)
    return out


def step(open_list, level, best_position, best_fitness, n, lattice_fraction, lower, upper,
         fitness_fn):
    """One step; returns (open_list, level, points, best_position, best_fitness)."""
    d = len(lower)
    ol = {k: np.array(v, copy=True) for k, v in open_list.items()}
    if ol["remaining"].sum() < n:
        level += 1
        ol = reopen(ol, d)
    h = lattice_fraction * (upper - lower) * 2.0 ** (-level)
    points, axes, signs, is_parent = [], [], [], []
    taken = np.zeros(len(ol["fitness"]), dtype=np.int64)
    for j, o in slots(ol["remaining"], n):
        m = (ol["cursor"][j] + o) % (2 * d)
        a, s = move(int(ol["axis"][j]), int(ol["sign"][j]), int(m), d)
        parent = ol["positions"][j]
        x = parent.copy()
        x[a] = x[a] + s * h[a]
        x = np.minimum(np.maximum(x, lower), upper)
        points.append(x)
        axes.append(a)
        signs.append(s)
        is_parent.append(bool(np.all(x == parent)))
        taken[j] += 1
    points = np.array(points)
    f = np.array([fitness_fn(x) for x in points])
    f = np.where(np.isnan(f), np.inf, f)
    i = int(np.argmin(f))
    improved = f[i] < best_fitness
    if improved:
        best_position, best_fitness = points[i], f[i]
    ol["cursor"] = (ol["cursor"] + taken) % (2 * d)
    ol["remaining"] = ol["remaining"] - taken
    is_parent = np.array(is_parent)
    children = {  # a neighbour clipped onto its parent is not inserted (an empty entry)
        "positions": points, "fitness": np.where(is_parent, np.inf, f), "axis": np.array(axes),
        "sign": np.array(signs), "cursor": np.zeros(n, dtype=np.int64),
        "remaining": np.where(is_parent, 0, 2 * d - 1),
        "filled": ~is_parent,
    }
    ol = merge(ol, children)
    if not improved:
        level += 1
        ol = reopen(ol, d)
    return ol, level, points, best_position, best_fitness
