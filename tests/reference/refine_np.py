"""Plain NumPy oracle of the "ladder" refinement (jiwoa.uav.refine._ladder): L-BFGS directions
by the two-loop recursion, a fixed line search over the step lengths 2, 1, 1/2, ... evaluated
together, the lowest kept if it decreases the loss, in unit box coordinates [0, 1]^D.

Written from the algorithm's description (Nocedal and Wright, Numerical Optimization, 2nd ed.,
algorithm 7.4 for the two-loop recursion), not from the JAX code: the memory is a Python list,
newest pair first; a rejected step drops the memory.
"""

from __future__ import annotations

import numpy as np


def two_loop(g, pairs):
    """``H g`` for the pairs ``[(s, y), ...]`` (newest first), H0 = s'y / y'y of the newest."""
    q = np.array(g, dtype=np.float64)
    alphas = []
    for s, y in pairs:
        a = np.dot(s, q) / np.dot(s, y)
        alphas.append(a)
        q = q - a * y
    if not pairs:
        return np.zeros_like(q)
    s0, y0 = pairs[0]
    r = (np.dot(s0, y0) / np.dot(y0, y0)) * q
    for (s, y), a in reversed(list(zip(pairs, alphas))):
        b = np.dot(y, r) / np.dot(s, y)
        r = r + s * (a - b)
    return r


def ladder(loss, grad, u0, steps, memory, rungs, first):
    """The last iterate of ``steps`` ladder iterations from ``u0`` (``loss``, ``grad``: NumPy
    functions of ``u``)."""
    u = np.array(u0, dtype=np.float64)
    f, g = loss(u), grad(u)
    pairs = []
    lengths = 2.0 ** (1.0 - np.arange(rungs))
    for _ in range(steps):
        r = two_loop(g, pairs)
        if pairs and np.dot(r, g) > 0:
            d = -r
        else:
            gn = np.linalg.norm(g)
            d = -g * (first / (gn if gn > 0 else 1.0))
        trial = np.clip(u[None] + lengths[:, None] * d[None], 0.0, 1.0)
        ft = np.array([loss(t) for t in trial])
        ft = np.where(np.isfinite(ft), ft, np.inf)
        j = int(np.argmin(ft))
        if not ft[j] < f:
            pairs = []            # rejected: stay, forget the curvature
            continue
        un = trial[j]
        fn, gn_ = loss(un), grad(un)
        s, y = un - u, gn_ - g
        if np.dot(s, y) > 0:
            pairs = ([(s, y)] + pairs)[:memory]
        u, f, g = un, fn, gn_
    return u
