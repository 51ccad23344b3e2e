"""Plain-NumPy transcription of the WOA / IWOA equations (sections 2.1-2.3, 3.2-3.4).

Written branch by branch, one whale at a time, exactly as the paper prints the update rule;
the library computes the same thing as one fused array expression.
"""

import math

import numpy as np


def woa_a(t, T):
    return 2.0 * (1.0 - t / T)  # section 2.1


def iwoa_c(t, T):
    return 2.0 - (t / T) ** 3  # section 3.2


def iwoa_alpha(t, T, u, n, p_alpha):
    if u <= p_alpha:  # section 3.3
        return 2.0 * math.cos(math.pi * t / (2.0 * T))
    return 2.0 * n**2 * math.sin(math.pi * n)


def gamma(strategy, t, T):
    g0, g1 = math.cos(1.0) + 1.0, math.cos(math.pi / 2 + 1.0) + 1.0
    if strategy == "adaptive":  # section 3.4
        return math.cos(math.pi * t / (2.0 * T) + 1.0) + 1.0
    if strategy == "linear":
        return g0 + (g1 - g0) * t / T
    return 1.0


def move(X, best, X_rand, A, C, l, p, gamma_, b):
    """X: [N, D]; X_rand: [N, D] (the random whale of each whale); A, C, l, p: [N]."""
    out = np.empty_like(X)
    for i in range(X.shape[0]):
        if p[i] < 0.5 and abs(A[i]) < 1:  # encircling prey, 2.2 / 3.4
            D2 = np.abs(C[i] * best - X[i])
            out[i] = best - gamma_ * A[i] * D2
        elif p[i] >= 0.5:  # bubble-net spiral, 2.3 / 3.4
            D3 = np.abs(best - X[i])
            out[i] = gamma_ * D3 * math.exp(b * l[i]) * math.cos(2 * math.pi * l[i]) + best
        else:  # searching for prey, 2.1 / 3.4
            D1 = np.abs(C[i] * X_rand[i] - X[i])
            out[i] = X_rand[i] - gamma_ * A[i] * D1
    return out


def mirjalili_l(t, T, u):
    """Mirjalili's reference code: a2 = -1 + t (-1 / T), l = (a2 - 1) rand + 1."""
    a2 = -1.0 + t * (-1.0 / T)
    return (a2 - 1.0) * u + 1.0


def move_vector(X, best, X_rand, A, C, l, p, gamma_, b):
    """The vector reading: A, C: [N, D] (the paper's coefficient vectors); l, p: [N].

    One coordinate at a time: a non-spiral whale's coordinate d encircles X* (2.2) where
    |A[i, d]| < 1 and searches around X_rand (2.1) where |A[i, d]| >= 1.
    """
    out = np.empty_like(X)
    for i in range(X.shape[0]):
        for d in range(X.shape[1]):
            if p[i] >= 0.5:  # bubble-net spiral, 2.3 / 3.4 (l and p per whale)
                D3 = abs(best[d] - X[i, d])
                out[i, d] = gamma_ * D3 * math.exp(b * l[i]) * math.cos(2 * math.pi * l[i]) + best[d]
            elif abs(A[i, d]) < 1:  # encircling prey, 2.2 / 3.4
                out[i, d] = best[d] - gamma_ * A[i, d] * abs(C[i, d] * best[d] - X[i, d])
            else:  # searching for prey, 2.1 / 3.4
                out[i, d] = X_rand[i, d] - gamma_ * A[i, d] * abs(C[i, d] * X_rand[i, d] - X[i, d])
    return out
