"""Pure ``t -> value`` schedules of WOA and IWOA.

``t`` is the step index (0 .. T-1 inside a run; ``t = T`` is allowed for endpoints) and ``T``
the number of steps. Every function works on Python numbers and on traced arrays alike and is
elementwise, so it can be vmapped or plotted over ``t``.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = [
    "woa_a",
    "iwoa_c",
    "iwoa_alpha_cosine",
    "iwoa_alpha_random",
    "iwoa_alpha",
    "gamma_adaptive",
    "gamma_linear",
    "gamma_fixed",
    "gamma",
    "WEIGHT_STRATEGIES",
]

WEIGHT_STRATEGIES = ("fixed", "linear", "adaptive")


def _ratio(t, T):
    t = jnp.asarray(t)
    dtype = t.dtype if jnp.issubdtype(t.dtype, jnp.floating) else jnp.zeros(()).dtype
    return t.astype(dtype) / jnp.asarray(T, dtype)


def woa_a(t, T):
    """WOA convergence factor, section 2.1: a = 2 (1 - t / T), from 2 at t = 0 to 0 at t = T."""
    return 2.0 * (1.0 - _ratio(t, T))


def iwoa_c(t, T):
    """IWOA coefficient, section 3.2: C = 2 - (t / T)^3, from 2 at t = 0 to 1 at t = T."""
    return 2.0 - _ratio(t, T) ** 3


def iwoa_alpha_cosine(t, T):
    """First branch of IWOA's alpha, section 3.3: 2 cos(pi t / (2 T)), from 2 down to 0."""
    return 2.0 * jnp.cos(jnp.pi * _ratio(t, T) / 2.0)


def iwoa_alpha_random(n):
    """Second branch of IWOA's alpha, section 3.3: 2 n^2 sin(pi n), n ~ U(0, 1).

    In [0, 0.7995] on [0, 1) (maximum near n = 0.73), so |A| < 1 in this branch.
    """
    return 2.0 * n**2 * jnp.sin(jnp.pi * n)


def iwoa_alpha(t, T, u, n, p_alpha):
    """IWOA convergence factor, section 3.3.

    ``2 cos(pi t / 2T)`` when the step's draw ``u ~ U(0,1)`` satisfies ``u <= p_alpha``, else
    ``2 n^2 sin(pi n)`` with ``n ~ U(0,1)``. The paper's "P_alpha(t)" is read as the step's
    uniform draw ``u`` (jiwoa's reading).
    """
    return jnp.where(u <= p_alpha, iwoa_alpha_cosine(t, T), iwoa_alpha_random(n))


def gamma_adaptive(t, T):
    """IWOA adaptive inertia weight, section 3.4: cos(pi t / (2 T) + 1) + 1.

    1.5403 at t = 0, decreasing monotonically to 1 - sin(1) = 0.1585 at t = T.
    """
    return jnp.cos(jnp.pi * _ratio(t, T) / 2.0 + 1.0) + 1.0


def gamma_linear(t, T):
    """Table 4.1's "linear" weight: straight line from gamma_adaptive(0) to gamma_adaptive(T)."""
    r = _ratio(t, T)
    g0 = jnp.cos(1.0) + 1.0
    g1 = jnp.cos(jnp.pi / 2.0 + 1.0) + 1.0
    return g0 + (g1 - g0) * r


def gamma_fixed(t, T):
    """Table 4.1's "fixed" weight: gamma = 1 (IWOA's rule then has no inertia weight)."""
    return jnp.ones_like(_ratio(t, T))


def gamma(strategy: str, t, T):
    """The inertia weight of ``strategy`` in ``WEIGHT_STRATEGIES``."""
    if strategy == "adaptive":
        return gamma_adaptive(t, T)
    if strategy == "linear":
        return gamma_linear(t, T)
    if strategy == "fixed":
        return gamma_fixed(t, T)
    raise ValueError(f"weight strategy must be one of {WEIGHT_STRATEGIES}; got {strategy!r}")
