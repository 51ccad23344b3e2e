"""Plain-NumPy float64 oracle for the nine benchmark functions F1..F9 and their shifted variants.

Transcribed independently from the published definitions of the classic WOA test set (formulas, constants,
boxes, f*, x*); this module does not import jiwoa. Each function takes ONE point ``x`` of shape
``[num_dims]`` (or a batch ``[..., num_dims]``) and returns float64.
"""

from __future__ import annotations

import numpy as np

__all__ = ["sphere", "schwefel_2_21", "rosenbrock", "rastrigin", "ackley", "griewank",
           "shekel_foxholes", "hartmann3", "shekel5", "shifted", "TABLE", "FUNCTIONS"]


def _f64(x):
    return np.asarray(x, dtype=np.float64)


def sphere(x):
    """F1: sum_i x_i^2."""
    x = _f64(x)
    return np.sum(x**2, axis=-1)


def schwefel_2_21(x):
    """F2: max_i |x_i|."""
    x = _f64(x)
    return np.max(np.abs(x), axis=-1)


def rosenbrock(x):
    """F3: sum_{i=1}^{n-1} 100 (x_{i+1} - x_i^2)^2 + (x_i - 1)^2."""
    x = _f64(x)
    head, tail = x[..., :-1], x[..., 1:]
    return np.sum(100.0 * (tail - head**2) ** 2 + (head - 1.0) ** 2, axis=-1)


def rastrigin(x):
    """F4: sum_i [x_i^2 - 10 cos(2 pi x_i) + 10]."""
    x = _f64(x)
    return np.sum(x**2 - 10.0 * np.cos(2.0 * np.pi * x) + 10.0, axis=-1)


def ackley(x):
    """F5: -20 exp(-0.2 sqrt(1/n sum x_i^2)) - exp(1/n sum cos(2 pi x_i)) + 20 + e."""
    x = _f64(x)
    n = x.shape[-1]
    term1 = -20.0 * np.exp(-0.2 * np.sqrt(np.sum(x**2, axis=-1) / n))
    term2 = -np.exp(np.sum(np.cos(2.0 * np.pi * x), axis=-1) / n)
    return term1 + term2 + 20.0 + np.e


def griewank(x):
    """F6: 1/4000 sum x_i^2 - prod_i cos(x_i / sqrt(i)) + 1, i = 1..n."""
    x = _f64(x)
    i = np.arange(1, x.shape[-1] + 1, dtype=np.float64)
    return np.sum(x**2, axis=-1) / 4000.0 - np.prod(np.cos(x / np.sqrt(i)), axis=-1) + 1.0


# F7: a is 2 x 25; row 1 is (-32, -16, 0, 16, 32) five times over, row 2 each of those five times.
_ROW = [-32.0, -16.0, 0.0, 16.0, 32.0]
FOXHOLES_A = np.array([_ROW * 5, [v for v in _ROW for _ in range(5)]], dtype=np.float64)


def shekel_foxholes(x):
    """F7: [1/500 + sum_{j=1}^{25} 1 / (j + sum_{i=1}^{2} (x_i - a_ij)^6)]^-1."""
    x = _f64(x)
    total = 1.0 / 500.0
    for j in range(25):
        s = (j + 1.0) + (x[..., 0] - FOXHOLES_A[0, j]) ** 6 + (x[..., 1] - FOXHOLES_A[1, j]) ** 6
        total = total + 1.0 / s
    return 1.0 / total


HARTMANN3_A = np.array([[3.0, 10.0, 30.0],
                        [0.1, 10.0, 35.0],
                        [3.0, 10.0, 30.0],
                        [0.1, 10.0, 35.0]])
HARTMANN3_C = np.array([1.0, 1.2, 3.0, 3.2])
HARTMANN3_P = np.array([[0.3689, 0.117, 0.2673],
                        [0.4699, 0.4387, 0.747],
                        [0.1091, 0.8732, 0.5547],
                        [0.03815, 0.5743, 0.8828]])


def hartmann3(x):
    """F8: -sum_{i=1}^{4} c_i exp(-sum_{j=1}^{3} a_ij (x_j - p_ij)^2)."""
    x = _f64(x)
    total = 0.0
    for i in range(4):
        inner = sum(HARTMANN3_A[i, j] * (x[..., j] - HARTMANN3_P[i, j]) ** 2 for j in range(3))
        total = total - HARTMANN3_C[i] * np.exp(-inner)
    return total


SHEKEL_A = np.array([[4.0, 4.0, 4.0, 4.0],
                     [1.0, 1.0, 1.0, 1.0],
                     [8.0, 8.0, 8.0, 8.0],
                     [6.0, 6.0, 6.0, 6.0],
                     [3.0, 7.0, 3.0, 7.0]])
SHEKEL_C = np.array([0.1, 0.2, 0.2, 0.4, 0.4])


def shekel5(x):
    """F9: -sum_{i=1}^{5} 1 / ((x - a_i)(x - a_i)^T + c_i), over all four coordinates."""
    x = _f64(x)
    total = 0.0
    for i in range(5):
        d2 = sum((x[..., j] - SHEKEL_A[i, j]) ** 2 for j in range(4))
        total = total - 1.0 / (d2 + SHEKEL_C[i])
    return total


def shifted(f, offset, base_argmin):
    """The shifted variant f_s(x) = f(x - o + x*): its minimiser is ``offset``, value f*."""
    o = _f64(offset)
    xs = _f64(base_argmin)

    def f_s(x):
        return f(_f64(x) - o + xs)

    return f_s


# name: (function, dim, low, high, f*, x*): the classic WOA test set (Mirjalili & Lewis 2016).
TABLE = {
    "F1": (sphere, 30, -100.0, 100.0, 0.0, (0.0,) * 30),
    "F2": (schwefel_2_21, 30, -100.0, 100.0, 0.0, (0.0,) * 30),
    "F3": (rosenbrock, 30, -30.0, 30.0, 0.0, (1.0,) * 30),
    "F4": (rastrigin, 30, -5.12, 5.12, 0.0, (0.0,) * 30),
    "F5": (ackley, 30, -32.0, 32.0, 0.0, (0.0,) * 30),
    "F6": (griewank, 30, -600.0, 600.0, 0.0, (0.0,) * 30),
    "F7": (shekel_foxholes, 2, -65.536, 65.536, 0.998003837794, (-31.97833, -31.97833)),
    "F8": (hartmann3, 3, 0.0, 1.0, -3.862782147821, (0.114614, 0.555649, 0.852547)),
    "F9": (shekel5, 4, 0.0, 10.0, -10.153199679059, (4.00004, 4.00013, 4.00004, 4.00013)),
}

FUNCTIONS = {name: spec[0] for name, spec in TABLE.items()}


def random_search_median(name, num_samples, num_trials, seed=0):
    """Median over trials of the best of ``num_samples`` uniform points in the box of ``name``."""
    fitness, dim, low, high = TABLE[name][:4]
    rng = np.random.default_rng(seed)
    best = [np.min(fitness(rng.uniform(low, high, (num_samples, dim))))
            for _ in range(num_trials)]
    return float(np.median(best))
