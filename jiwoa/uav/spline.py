"""Cubic B-spline trajectories through ordered waypoints (section 5.2), as precomputed matrices.

The paper builds its path from "cubic B-spline interpolation on the ordered waypoints": the
curve passes through the start, every waypoint and the goal. jiwoa fixes the knots and the
parameter values once (clamped, uniform knots; node i at u = i / (n - 1)), so the map from the
n points to any number of samples is a constant matrix::

    samples = S @ points,    S = N(u_samples) @ inv(N(u_nodes))          [num_samples, n]

where ``N(u)[j, i] = N_{i,3}(u_j)`` are the basis functions of the recurrence printed in
section 5.2 (Cox-de Boor), computed here in NumPy float64. Evaluating a trajectory is one
matrix product: exact, differentiable, vmappable over paths, and the same compiled code for
every path of the same size. The sample rows of ``N`` sum to 1 (partition of unity), and so do
those of ``S``.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["clamped_knots", "basis", "interpolation_matrix", "control_matrix", "node_parameters"]

DEGREE = 3


def clamped_knots(num_control: int, degree: int = DEGREE) -> np.ndarray:
    """Clamped uniform knot vector on [0, 1] for ``num_control`` control points."""
    if num_control < degree + 1:
        raise ValueError(f"num_control must be >= {degree + 1} for degree {degree}; "
                         f"got {num_control}")
    inner = np.linspace(0.0, 1.0, num_control - degree + 1)
    return np.concatenate([np.zeros(degree), inner, np.ones(degree)])


def basis(u: np.ndarray, knots: np.ndarray, degree: int = DEGREE) -> np.ndarray:
    """B-spline basis ``N_{i,degree}(u)`` by the recurrence of section 5.2: ``[len(u), n]``.

    ``N_{i,0}(u) = 1`` on ``[u_i, u_{i+1})`` (the last non-empty span also includes u = 1), and
    ``N_{i,k} = (u - u_i) / (u_{i+k} - u_i) N_{i,k-1} + (u_{i+k+1} - u) / (u_{i+k+1} - u_{i+1})
    N_{i+1,k-1}`` with 0/0 read as 0.
    """
    u = np.atleast_1d(np.asarray(u, dtype=np.float64))
    t = np.asarray(knots, dtype=np.float64)
    m = len(t) - 1
    N = np.zeros((len(u), m))
    for i in range(m):  # degree 0
        N[:, i] = (t[i] <= u) & (u < t[i + 1])
    last = np.max(np.nonzero(t[:-1] < t[1:])[0])  # close the last span at its right end
    N[u == t[-1], last] = 1.0
    for k in range(1, degree + 1):
        nxt = np.zeros((len(u), m - k))
        for i in range(m - k):
            left = t[i + k] - t[i]
            right = t[i + k + 1] - t[i + 1]
            a = (u - t[i]) / left * N[:, i] if left > 0 else 0.0
            b = (t[i + k + 1] - u) / right * N[:, i + 1] if right > 0 else 0.0
            nxt[:, i] = a + b
        N = nxt
    return N


def node_parameters(num_points: int) -> np.ndarray:
    """Parameter values of the start, waypoints and goal: uniform on [0, 1]."""
    return np.linspace(0.0, 1.0, num_points)


@functools.lru_cache(maxsize=64)
def _interpolation_matrix(num_points: int, num_samples: int) -> np.ndarray:
    knots = clamped_knots(num_points)
    nodes = basis(node_parameters(num_points), knots)  # [n, n], invertible (Schoenberg-Whitney)
    samples = basis(np.linspace(0.0, 1.0, num_samples), knots)
    matrix = np.linalg.solve(nodes.T, samples.T).T  # samples @ inv(nodes)
    matrix.setflags(write=False)
    return matrix


def interpolation_matrix(num_points: int, num_samples: int) -> np.ndarray:
    """``S`` with ``S @ points`` = the cubic B-spline through ``points`` at ``num_samples``
    uniformly spaced parameters (first and last sample: the first and last point).

    Args:
      num_points: start + waypoints + goal, >= 4 (a cubic needs four control points).
      num_samples: >= 2 samples along the curve.
    Returns:
      read-only float64 array ``[num_samples, num_points]`` (cached).
    """
    if not isinstance(num_points, (int, np.integer)) or num_points < DEGREE + 1:
        raise ValueError(f"num_points must be an integer >= {DEGREE + 1}; got {num_points!r}")
    if not isinstance(num_samples, (int, np.integer)) or num_samples < 2:
        raise ValueError(f"num_samples must be an integer >= 2; got {num_samples!r}")
    return _interpolation_matrix(int(num_points), int(num_samples))


@functools.lru_cache(maxsize=64)
def _control_matrix(num_points: int, num_samples: int) -> np.ndarray:
    matrix = basis(np.linspace(0.0, 1.0, num_samples), clamped_knots(num_points))
    matrix.setflags(write=False)
    return matrix


def control_matrix(num_points: int, num_samples: int) -> np.ndarray:
    """``N`` with ``N @ points`` = the clamped cubic B-spline ``P(u) = sum_i d_i N_{i,3}(u)``
    whose CONTROL points ``d_i`` are ``points`` (section 5.2's formula read literally), at
    ``num_samples`` uniform parameters. The curve starts at the first point and ends at the
    last, stays in the convex hull of every four consecutive points and moves only locally
    when one point moves; it does not pass through the inner points.
    """
    if not isinstance(num_points, (int, np.integer)) or num_points < DEGREE + 1:
        raise ValueError(f"num_points must be an integer >= {DEGREE + 1}; got {num_points!r}")
    if not isinstance(num_samples, (int, np.integer)) or num_samples < 2:
        raise ValueError(f"num_samples must be an integer >= 2; got {num_samples!r}")
    return _control_matrix(int(num_points), int(num_samples))
