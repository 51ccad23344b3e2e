"""Plain NumPy oracle of one CMA-ES generation, from Hansen's tutorial (arXiv:1604.00772, 2016):
Table 1's strategy parameters (positive weights), sampling (38-40), the mean (41), the paths (43,
45), the step size (44) and the covariance matrix (47); sep-CMA-ES's diagonal variant (Ros &
Hansen 2008). Box handling as jiwoa's: the first of the resampling rounds inside the unit box,
else the last round clipped; the step's Mahalanobis norm limited to sqrt(n) + 2n/(n+2).

Written from the equations, not from the JAX code. The eigenbasis ``B`` and the scales ``D``
are inputs (an eigendecomposition's signs and order are not unique: the JAX state's are used
for the sampling, and the result is compared as C and its eigenvalues).
"""

from __future__ import annotations

import math

import numpy as np


def table1(n, lam, diagonal=False):
    """Strategy parameters as a dict (the tutorial's Table 1; sep-CMA's rates x (n + 2) / 3)."""
    mu = lam // 2
    w = np.array([math.log((lam + 1) / 2) - math.log(i) for i in range(1, mu + 1)])
    w = w / w.sum()
    mu_eff = 1 / np.sum(w ** 2)
    c_s = (mu_eff + 2) / (n + mu_eff + 5)
    d_s = 1 + 2 * max(0.0, math.sqrt((mu_eff - 1) / (n + 1)) - 1) + c_s
    c_c = (4 + mu_eff / n) / (n + 4 + 2 * mu_eff / n)
    c_1 = 2 / ((n + 1.3) ** 2 + mu_eff)
    alpha_mu = 2
    c_mu = min(1 - c_1, alpha_mu * (mu_eff - 2 + 1 / mu_eff) / ((n + 2) ** 2 + alpha_mu * mu_eff / 2))
    if diagonal:
        c_1 *= (n + 2) / 3
        c_mu = min(1 - c_1, c_mu * (n + 2) / 3)
    chi = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n ** 2))
    return dict(mu=mu, w=w, mu_eff=mu_eff, c_s=c_s, d_s=d_s, c_c=c_c, c_1=c_1, c_mu=c_mu, chi=chi)


def generation(f, lower, upper, m, sigma, C, B, D, p_s, p_c, g, z, diagonal=False):
    """One generation. ``f``: the objective on box points; ``m`` in unit coordinates; ``z``:
    [rounds, lambda, n] standard normal draws; ``g``: generations done since the (re)start.
    Returns (x [lambda, n], fx, m, sigma, C, p_s, p_c)."""
    rounds, lam, n = z.shape
    t = table1(n, lam, diagonal)
    A = np.diag(D) if diagonal else B @ np.diag(D)
    ys = np.einsum("rlk,dk->rld", z, A)
    us = m + sigma * ys
    u = np.empty((lam, n))
    for k in range(lam):
        for r in range(rounds):
            if np.all((us[r, k] >= 0) & (us[r, k] <= 1)):
                u[k] = us[r, k]
                break
        else:
            u[k] = np.clip(us[-1, k], 0, 1)
    width = upper - lower
    x = np.clip(lower + u * width, lower, upper)
    fx = np.array([f(xi) for xi in x], dtype=np.float64)
    fx = np.where(np.isnan(fx), np.inf, fx)
    y = (u - m) / sigma
    C_inv_half = np.diag(1 / D) if diagonal else B @ np.diag(1 / D) @ B.T
    limit = math.sqrt(n) + 2 * n / (n + 2)
    for k in range(lam):
        norm = np.linalg.norm(C_inv_half @ y[k])
        if norm > limit:
            y[k] *= limit / norm
    order = np.argsort(fx, kind="stable")[: t["mu"]]
    yw = t["w"] @ y[order]
    m_new = m + sigma * yw
    p_s = (1 - t["c_s"]) * p_s + math.sqrt(t["c_s"] * (2 - t["c_s"]) * t["mu_eff"]) * (C_inv_half @ yw)
    h = float(np.linalg.norm(p_s) / math.sqrt(1 - (1 - t["c_s"]) ** (2 * (g + 1)))
              < (1.4 + 2 / (n + 1)) * t["chi"])
    p_c = (1 - t["c_c"]) * p_c + h * math.sqrt(t["c_c"] * (2 - t["c_c"]) * t["mu_eff"]) * yw
    delta = (1 - h) * t["c_c"] * (2 - t["c_c"])
    Cm = C if not diagonal else np.diag(C)
    rank_mu = sum(wi * np.outer(yi, yi) for wi, yi in zip(t["w"], y[order]))
    C_new = ((1 + t["c_1"] * delta - t["c_1"] - t["c_mu"] * t["w"].sum()) * Cm
             + t["c_1"] * np.outer(p_c, p_c) + t["c_mu"] * rank_mu)
    if diagonal:
        C_new = np.diag(C_new)
    sigma_new = sigma * math.exp(t["c_s"] / t["d_s"] * (np.linalg.norm(p_s) / t["chi"] - 1))
    return x, fx, m_new, sigma_new, C_new, p_s, p_c
