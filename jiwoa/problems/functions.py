"""The nine benchmark functions of section 4 (F1-F9) and shifted variants of F1-F6.

The definitions are those of the classic WOA test set (Mirjalili's ``Get_Functions_details.m``,
where the paper's F1..F9 are that set's F1, F4, F5, F9, F10, F11, F14, F19, F21); constants and
optima from the same set (Mirjalili, Lewis 2016, Table 1-3). Each function takes ONE point
``x: [num_dims]`` and returns a scalar; constants are cast to ``x.dtype`` so float32 and float64
runs are each exact to their precision.

Deviations from the paper's table, on purpose:

* F7's box is the customary [-65.536, 65.536], not the printed [-65, 65] (both contain the
  optimum at (-31.98, -31.98); the customary box is that of the reference code).
* F8 (Hartmann 3) has f* = -3.86278, F9 (Shekel 5) f* = -10.1532; the paper rounds them to
  -3.86 and -10.

Shifted variants ``F1s``..``F6s`` move the optimum away from the centre of the box (WOA-type
methods are biased toward the centre, and five of the nine optima sit at 0):
``f_s(x) = f(x - o + x*)`` with the same f*, where ``o`` is fixed: in every coordinate it lies
between 30% and 80% of the half-width from the centre, with a random sign (numpy seed 20240611).

Rotated variants ``F1r``..``F6r`` are the shifted ones turned by a fixed random rotation about
their optimum: ``f_r(x) = f(Q (x - o) + x*)`` with ``Q`` orthogonal (QR of a Gaussian matrix,
numpy seed ``ROTATION_SEED`` and the function's index, signs fixed so ``diag(R) > 0``), the same
``o`` and f*. A rotation couples the coordinates, so neither the box centre nor the coordinate
axes favour a method: a result that holds on F_k but not on F_kr measured the centre (or the
axes), not the search. The sphere is rotation-invariant, so F1r equals F1s (up to rounding): a
check that the rotation changes nothing else.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

__all__ = ["sphere", "schwefel_2_21", "rosenbrock", "rastrigin", "ackley", "griewank",
           "shekel_foxholes", "hartmann3", "shekel5", "SPECS", "SHIFT_SEED", "shift_vector",
           "ROTATION_SEED", "rotation_matrix", "make_rotated"]


def sphere(x):
    """F1, sphere: sum_i x_i^2 (section 4)."""
    return jnp.sum(x * x)


def schwefel_2_21(x):
    """F2, Schwefel 2.21: max_i |x_i| (section 4)."""
    return jnp.max(jnp.abs(x))


def rosenbrock(x):
    """F3, Rosenbrock: sum_{i<n} 100 (x_{i+1} - x_i^2)^2 + (x_i - 1)^2 (section 4)."""
    return jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (x[:-1] - 1.0) ** 2)


def rastrigin(x):
    """F4, Rastrigin: sum_i x_i^2 - 10 cos(2 pi x_i) + 10 (section 4)."""
    return jnp.sum(x * x - 10.0 * jnp.cos(2.0 * jnp.pi * x) + 10.0)


def ackley(x):
    """F5, Ackley: -20 exp(-0.2 sqrt(mean x^2)) - exp(mean cos(2 pi x)) + 20 + e (section 4).

    At x = 0 the value is 4.4e-16 in float64 and about 9.5e-7 in float32 (rounding of
    20 + e - 20 - e), not exactly 0.
    """
    n = x.shape[0]
    return (-20.0 * jnp.exp(-0.2 * jnp.sqrt(jnp.sum(x * x) / n))
            - jnp.exp(jnp.sum(jnp.cos(2.0 * jnp.pi * x)) / n) + 20.0 + jnp.e)


def griewank(x):
    """F6, Griewank: sum x_i^2 / 4000 - prod cos(x_i / sqrt(i)) + 1, i = 1..n (section 4)."""
    i = jnp.arange(1, x.shape[0] + 1, dtype=x.dtype)
    return jnp.sum(x * x) / 4000.0 - jnp.prod(jnp.cos(x / jnp.sqrt(i))) + 1.0


_FOXHOLE_ROW = np.array([-32.0, -16.0, 0.0, 16.0, 32.0])
FOXHOLES_A = np.stack([np.tile(_FOXHOLE_ROW, 5), np.repeat(_FOXHOLE_ROW, 5)])  # [2, 25]


def shekel_foxholes(x):
    """F7, Shekel's foxholes: [1/500 + sum_j 1 / (j + sum_i (x_i - a_ij)^6)]^-1 (section 4)."""
    a = jnp.asarray(FOXHOLES_A, x.dtype)
    j = jnp.arange(1, 26, dtype=x.dtype)
    inner = j + jnp.sum((x[:, None] - a) ** 6, axis=0)
    return 1.0 / (1.0 / 500.0 + jnp.sum(1.0 / inner))


HARTMANN3_A = np.array([[3.0, 10.0, 30.0], [0.1, 10.0, 35.0], [3.0, 10.0, 30.0],
                        [0.1, 10.0, 35.0]])
HARTMANN3_C = np.array([1.0, 1.2, 3.0, 3.2])
HARTMANN3_P = np.array([[0.3689, 0.117, 0.2673], [0.4699, 0.4387, 0.747],
                        [0.1091, 0.8732, 0.5547], [0.03815, 0.5743, 0.8828]])


def hartmann3(x):
    """F8, Hartmann 3: -sum_i c_i exp(-sum_j a_ij (x_j - p_ij)^2) (section 4)."""
    a = jnp.asarray(HARTMANN3_A, x.dtype)
    c = jnp.asarray(HARTMANN3_C, x.dtype)
    p = jnp.asarray(HARTMANN3_P, x.dtype)
    return -jnp.sum(c * jnp.exp(-jnp.sum(a * (x[None, :] - p) ** 2, axis=1)))


SHEKEL_A = np.array([[4.0, 4.0, 4.0, 4.0], [1.0, 1.0, 1.0, 1.0], [8.0, 8.0, 8.0, 8.0],
                     [6.0, 6.0, 6.0, 6.0], [3.0, 7.0, 3.0, 7.0]])
SHEKEL_C = np.array([0.1, 0.2, 0.2, 0.4, 0.4])


def shekel5(x):
    """F9, Shekel 5: -sum_i 1 / ((x - a_i)(x - a_i)^T + c_i), all four coordinates (section 4)."""
    a = jnp.asarray(SHEKEL_A, x.dtype)
    c = jnp.asarray(SHEKEL_C, x.dtype)
    return -jnp.sum(1.0 / (jnp.sum((x[None, :] - a) ** 2, axis=1) + c))


# name: (function, num_dims, low, high, f*, x*)
SPECS = {
    "F1": (sphere, 30, -100.0, 100.0, 0.0, (0.0,) * 30),
    "F2": (schwefel_2_21, 30, -100.0, 100.0, 0.0, (0.0,) * 30),
    "F3": (rosenbrock, 30, -30.0, 30.0, 0.0, (1.0,) * 30),
    "F4": (rastrigin, 30, -5.12, 5.12, 0.0, (0.0,) * 30),
    "F5": (ackley, 30, -32.0, 32.0, 0.0, (0.0,) * 30),
    "F6": (griewank, 30, -600.0, 600.0, 0.0, (0.0,) * 30),
    "F7": (shekel_foxholes, 2, -65.536, 65.536, 0.998003837794449, (-31.97833, -31.97833)),
    "F8": (hartmann3, 3, 0.0, 1.0, -3.86278214782076, (0.114614, 0.555649, 0.852547)),
    "F9": (shekel5, 4, 0.0, 10.0, -10.1531996790582, (4.00004, 4.00013, 4.00004, 4.00013)),
}

SHIFT_SEED = 20240611


def shift_vector(num_dims: int, low: float, high: float, index: int) -> np.ndarray:
    """The fixed optimum location of shifted function ``index`` (1..6): see module docstring."""
    rng = np.random.default_rng([SHIFT_SEED, index])
    half = (high - low) / 2.0
    centre = (high + low) / 2.0
    magnitude = (0.3 + 0.5 * rng.random(num_dims)) * half
    sign = np.where(rng.random(num_dims) < 0.5, -1.0, 1.0)
    return centre + sign * magnitude


def make_shifted(base, offset: np.ndarray, base_argmin: np.ndarray):
    """``f(x - o + x*)``: the optimum of ``base`` moved from ``x*`` to ``o``."""
    delta = np.asarray(base_argmin, np.float64) - np.asarray(offset, np.float64)

    def shifted(x):
        return base(x + jnp.asarray(delta, x.dtype))

    shifted.__name__ = f"{base.__name__}_shifted"
    shifted.__doc__ = f"{base.__name__} with its optimum moved to a fixed off-centre point."
    return shifted


ROTATION_SEED = 20261216


def rotation_matrix(num_dims: int, index: int) -> np.ndarray:
    """The fixed rotation ``Q`` of rotated function ``index`` (1..6): orthogonal, det +1 or -1,
    from the QR factorisation of a seeded standard normal matrix (module docstring)."""
    rng = np.random.default_rng([ROTATION_SEED, index])
    q, r = np.linalg.qr(rng.standard_normal((num_dims, num_dims)))
    return q * np.sign(np.diag(r))


def make_rotated(base, offset: np.ndarray, base_argmin: np.ndarray, rotation: np.ndarray):
    """``f(Q (x - o) + x*)``: ``base`` turned by ``Q`` about its optimum, moved to ``o``."""
    offset = np.asarray(offset, np.float64)
    argmin = np.asarray(base_argmin, np.float64)
    rotation = np.asarray(rotation, np.float64)

    def rotated(x):
        y = jnp.asarray(rotation, x.dtype) @ (x - jnp.asarray(offset, x.dtype))
        return base(y + jnp.asarray(argmin, x.dtype))

    rotated.__name__ = f"{base.__name__}_rotated"
    rotated.__doc__ = (f"{base.__name__} turned by a fixed rotation about its optimum, moved to a "
                       "fixed off-centre point.")
    return rotated
