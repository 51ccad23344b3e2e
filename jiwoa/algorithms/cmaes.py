"""CMA-ES: the (mu/mu_w, lambda) covariance matrix adaptation evolution strategy, with restarts.

The update equations are those of Hansen's tutorial (N. Hansen, "The CMA Evolution Strategy: A
Tutorial", arXiv:1604.00772, 2016; equation numbers below are the tutorial's), with its default
strategy parameters (its Table 1, positive weights only: no active CMA). Per generation g, with
lambda = ``population_size`` samples and mu = floor(lambda / 2) parents::

    y_k = B D z_k,  z_k ~ N(0, I),  x_k = m + sigma y_k                      (38-40)
    <y>_w = sum_{i<=mu} w_i y_{i:lambda},  m <- m + c_m sigma <y>_w          (41, c_m = 1)
    p_s <- (1 - c_s) p_s + sqrt(c_s (2 - c_s) mu_eff) C^{-1/2} <y>_w          (43)
    sigma <- sigma exp(c_s / d_s (|p_s| / E|N(0, I)| - 1))                   (44)
    p_c <- (1 - c_c) p_c + h_s sqrt(c_c (2 - c_c) mu_eff) <y>_w              (45)
    C <- (1 + c_1 delta(h_s) - c_1 - c_mu sum w) C + c_1 p_c p_c'
         + c_mu sum_{i<=mu} w_i y_{i:lambda} y_{i:lambda}'                    (47)

with w_i proportional to ln((lambda + 1) / 2) - ln i (49, positive part, summing to 1),
mu_eff = 1 / sum w_i^2, c_s = (mu_eff + 2) / (n + mu_eff + 5), d_s = 1 + 2 max(0,
sqrt((mu_eff - 1) / (n + 1)) - 1) + c_s (55), c_c = (4 + mu_eff / n) / (n + 4 + 2 mu_eff / n)
(56), c_1 = 2 / ((n + 1.3)^2 + mu_eff) (57), c_mu = min(1 - c_1, 2 (mu_eff - 2 + 1 / mu_eff) /
((n + 2)^2 + mu_eff)) (58), h_s = 1 iff |p_s| / sqrt(1 - (1 - c_s)^(2 (g + 1))) < (1.4 + 2 / (n +
1)) E|N(0, I)|, delta(h_s) = (1 - h_s) c_c (2 - c_c), E|N(0, I)| ~ sqrt(n) (1 - 1 / (4 n) + 1 /
(21 n^2)). B and D come from an eigendecomposition of C every generation (``jnp.linalg.eigh``;
the tutorial's lazy update saves time only where n^3 dominates, far beyond the BBOB
dimensions).

Readings and choices fixed here:

* Coordinates. The strategy runs in the box's unit coordinates u = (x - lower) / (upper -
  lower), so a box of unequal sides is a cube to it; ``sigma0`` (default 0.2, i.e. 2 on COCO's
  [-5, 5] box, the customary BBOB setting) is a fraction of the box's width.
* Start. ``init`` evaluates the common uniform population (N = lambda points, the same as every
  other jiwoa algorithm's trial i) and starts the mean at its best point.
* Box handling: resampling then repair. Each generation draws ``RESAMPLES + 1`` rounds of z;
  a sample outside the unit box takes the first round that falls inside, and if none does it is
  clipped to the box; the update uses the y of the point actually evaluated, its Mahalanobis
  norm limited to sqrt(n) + 2 n / (n + 2) (the tutorial's rule for injected solutions, section
  "Injecting solutions"), so a clipped sample cannot blow the paths up.
* Restarts (``Config.restarts = True``, the default): the tutorial's termination criteria
  (section B.3) end a run inside the compiled program and the state is reset under a select (no
  Python loop): a new mean uniform in the box, sigma0, C = I, zero paths. Criteria: TolFun (the
  range of this generation's values and of the best values of the last 10 + ceil(30 n /
  lambda) generations below ``tol_fun``), TolX (sigma max(sqrt(C_ii), |p_c|) below ``tol_x`` of
  the box), NoEffectCoord (adding 0.2 sigma sqrt(C_ii) changes no coordinate of the mean),
  ConditionCov (the condition number of C above 1e14, 1e12 in float32 where eigh loses the
  small eigenvalues), TolUpSigma (sigma above 1e20 sigma0). The population stays lambda: IPOP
  doubles lambda at each restart, which a fixed population array cannot do without evaluating
  masked members the budget would have to count; restarts here are with the same lambda.
* ``Config.diagonal = True``: sep-CMA-ES (Ros & Hansen 2008, "A simple modification in CMA-ES
  achieving linear time and space complexity"): C diagonal, c_1 and c_mu multiplied by (n + 2) /
  3, no eigendecomposition: O(n) per sample, for large n.
* ``population_size``: lambda. The tutorial's default 4 + floor(3 ln n) is
  :func:`default_population` (``jiwoa.minimize`` and the BBOB study use it); lambda >= 4.

Budget: init evaluates N points, every step evaluates exactly N: ``num_evals = N (T + 1)``.

Batch independence. A trial's numbers do not depend on the batch it runs in, bit for bit (the
registry's conformance tests), which takes care in a strategy that amplifies an ulp: sums over
the population and the coordinates are chains of additions in a fixed order (:func:`_sum`), the
matrix eigh reads is the stored one, and a step is divided by sigma as a multiplication by
``1 / sigma`` (XLA compiled a division by the broadcast scalar differently in a batched and an
unbatched program).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jiwoa.algorithms._spec import AlgorithmSpec, Range
from jiwoa.ops import population as pop_ops
from jiwoa.ops.random import materialize

__all__ = ["Config", "Params", "State", "StepInfo", "init", "step", "draw", "strategy",
           "Strategy", "default_population", "update", "RESAMPLES", "SPEC", "make"]

RESAMPLES = 4          # resampling rounds for a sample outside the box, before it is clipped


_sum = pop_ops.ordered_sum


def default_population(num_dims: int) -> int:
    """The tutorial's default lambda = 4 + floor(3 ln n) (its Table 1)."""
    return 4 + int(math.floor(3 * math.log(max(int(num_dims), 1))))


class Config(NamedTuple):
    """Static settings of CMA-ES (hashable; changing one recompiles).

    Attributes:
      population_size: lambda, samples per generation (>= 4).
      num_steps: generations T.
      restarts: restart inside the run when a termination criterion fires (module docstring).
      diagonal: sep-CMA-ES (a diagonal C) instead of the full covariance matrix.
    """

    population_size: int = 10
    num_steps: int = 500
    restarts: bool = True
    diagonal: bool = False


class Params(NamedTuple):
    """Dynamic numbers of CMA-ES (a new value never recompiles).

    Attributes:
      sigma0: the initial step size as a fraction of the box's width, in (0, 1].
      tol_fun: TolFun, absolute, >= 0.
      tol_x: TolX, as a fraction of the box's width, >= 0.
    """

    sigma0: float = 0.2
    tol_fun: float = 1e-12
    tol_x: float = 1e-12


class Strategy(NamedTuple):
    """The strategy parameters of the tutorial's Table 1 for (n, lambda) (host floats)."""

    mu: int
    weights: tuple
    mu_eff: float
    c_sigma: float
    d_sigma: float
    c_c: float
    c_1: float
    c_mu: float
    chi_n: float
    history: int


def strategy(num_dims: int, lam: int, diagonal: bool = False) -> Strategy:
    """Table 1 of the tutorial (equations 49-58) for dimension n and lambda; sep-CMA-ES's
    learning rates times (n + 2) / 3 when ``diagonal``."""
    n = float(num_dims)
    mu = lam // 2
    raw = [math.log((lam + 1) / 2) - math.log(i + 1) for i in range(mu)]
    total = sum(raw)
    w = tuple(r / total for r in raw)
    mu_eff = 1.0 / sum(x * x for x in w)
    c_sigma = (mu_eff + 2) / (n + mu_eff + 5)
    d_sigma = 1 + 2 * max(0.0, math.sqrt((mu_eff - 1) / (n + 1)) - 1) + c_sigma
    c_c = (4 + mu_eff / n) / (n + 4 + 2 * mu_eff / n)
    c_1 = 2 / ((n + 1.3) ** 2 + mu_eff)
    c_mu = min(1 - c_1, 2 * (mu_eff - 2 + 1 / mu_eff) / ((n + 2) ** 2 + mu_eff))
    if diagonal:
        c_1 = c_1 * (n + 2) / 3
        c_mu = min(1 - c_1, c_mu * (n + 2) / 3)
    chi_n = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
    history = 10 + int(math.ceil(30 * n / lam))
    return Strategy(mu, w, mu_eff, c_sigma, d_sigma, c_c, c_1, c_mu, chi_n, history)


class State(NamedTuple):
    positions: jax.Array  # [N, D] the last generation, in the box
    fitness: jax.Array  # [N], NaN mapped to +inf
    best_position: jax.Array  # [D]
    best_fitness: jax.Array  # []
    num_evals: jax.Array  # [] int32
    iteration: jax.Array  # [] int32, the next step index
    mean: jax.Array  # [D] in unit box coordinates
    sigma: jax.Array  # []
    cov: jax.Array  # [D, D] (diagonal: [D])
    basis: jax.Array  # [D, D] eigenvectors B (diagonal: unused, [1, 1])
    scales: jax.Array  # [D] the square roots of C's eigenvalues (D of the tutorial)
    path_sigma: jax.Array  # [D]
    path_c: jax.Array  # [D]
    generation: jax.Array  # [] int32, generations since the last (re)start
    history: jax.Array  # [H] best value of the last H generations (inf: not yet)
    restarts: jax.Array  # [] int32, restarts so far


class StepInfo(NamedTuple):
    best_fitness: jax.Array  # best-so-far after the step
    sigma: jax.Array  # the step size after the update
    restarted: jax.Array  # bool: the run restarted after this step


def _unit(problem, dtype):
    width = (problem.upper - problem.lower).astype(dtype)
    return problem.lower.astype(dtype), jnp.where(width > 0, width, 1.0)


def _fresh(mean, sigma, num_dims, history, diagonal, dtype):
    """The distribution at a (re)start: C = I, zero paths."""
    eye = jnp.ones(num_dims, dtype) if diagonal else jnp.eye(num_dims, dtype=dtype)
    basis = jnp.ones((1, 1), dtype) if diagonal else jnp.eye(num_dims, dtype=dtype)
    zeros = jnp.zeros(num_dims, dtype)
    return dict(mean=mean, sigma=jnp.asarray(sigma, dtype), cov=eye, basis=basis,
                scales=jnp.ones(num_dims, dtype), path_sigma=zeros, path_c=zeros,
                generation=jnp.asarray(0, jnp.int32),
                history=jnp.full((history,), jnp.inf, dtype))


def init(config: Config, key, problem, params: Params) -> State:
    """The common uniform population (N evaluations); the mean starts at its best point."""
    lam = config.population_size
    positions, fitness, i = pop_ops.initial_population(key, lam, problem)
    dtype = positions.dtype
    low, width = _unit(problem, dtype)
    d = positions.shape[1]
    st = strategy(d, lam, config.diagonal)
    mean = jnp.clip((positions[i] - low) / width, 0.0, 1.0)
    return State(positions=positions, fitness=fitness, best_position=positions[i],
                 best_fitness=fitness[i], num_evals=jnp.asarray(lam, jnp.int32),
                 iteration=jnp.asarray(0, jnp.int32), restarts=jnp.asarray(0, jnp.int32),
                 **_fresh(mean, params.sigma0, d, st.history, config.diagonal, dtype))


def draw(key, population_size: int, num_dims: int, dtype):
    """``(z [RESAMPLES + 1, N, D], restart_mean [D])``: the standard normal rounds of a
    generation and the uniform point a restart would take (in unit coordinates)."""
    kz, km = jax.random.split(key)
    z = jax.random.normal(kz, (RESAMPLES + 1, population_size, num_dims), dtype)
    return z, jax.random.uniform(km, (num_dims,), dtype)


def sample(mean, sigma, basis, scales, z, diagonal: bool):
    """``(u [N, D], y [N, D])``: each sample's first resampling round inside the unit box (or
    its last round clipped); y = (u - m) / sigma, the step actually taken."""
    if diagonal:
        ys = z * scales[None, None, :]
    else:
        ys = _sum(basis[None, None] * (z * scales[None, None, :])[:, :, None, :],
                  axis=-1)                                         # B D z per round
    us = mean[None, None, :] + (sigma * ys)
    inside = jnp.all((us >= 0) & (us <= 1), axis=-1)              # [R, N]
    first = jnp.argmax(inside, axis=0)                             # 0 when none: fixed below
    anyin = jnp.any(inside, axis=0)
    pick = jnp.where(anyin, first, ys.shape[0] - 1)
    u = jnp.take_along_axis(us, pick[None, :, None], axis=0)[0]
    u = jnp.clip(u, 0.0, 1.0)
    return u, (u - mean[None, :]) * (1.0 / sigma)


def _inv_sqrt_apply(v, basis, scales, diagonal: bool):
    """C^{-1/2} v = B D^{-1} B' v (diagonal: v / D)."""
    if diagonal:
        return v / scales
    t = _sum(basis * v[:, None], axis=0) / scales                      # D^-1 B' v
    return _sum(basis * t[None, :], axis=1)


def update(mean, sigma, cov, basis, scales, path_sigma, path_c, generation, y, fitness,
           st: Strategy, diagonal: bool):
    """One generation's update (equations 41-47) from the samples' steps ``y [N, D]`` and
    values; returns ``(mean, sigma, cov, basis, scales, path_sigma, path_c)``."""
    dtype = y.dtype
    n = y.shape[1]
    # the Mahalanobis norm of each step limited (repaired samples; tutorial, injected solutions)
    limit = math.sqrt(n) + 2 * n / (n + 2)
    z_norm = jnp.sqrt(_sum(jax.vmap(lambda v: _inv_sqrt_apply(v, basis, scales, diagonal))(y)
                           ** 2, axis=1))
    y = y * jnp.minimum(1.0, limit / jnp.maximum(z_norm, 1e-30))[:, None]
    order = jnp.argsort(fitness, stable=True)[: st.mu]
    w = jnp.asarray(st.weights, dtype)
    ysel = y[order]                                                    # [mu, D]
    yw = _sum(w[:, None] * ysel)                                       # (41)
    mean = mean + (sigma * yw)
    cs, cc, c1, cmu = st.c_sigma, st.c_c, st.c_1, st.c_mu
    path_sigma = (((1 - cs) * path_sigma) + (math.sqrt(cs * (2 - cs) * st.mu_eff)
                  * _inv_sqrt_apply(yw, basis, scales, diagonal)))               # (43)
    ps_norm = jnp.sqrt(_sum(path_sigma ** 2))
    g1 = (generation + 1).astype(dtype)
    h_sigma = (ps_norm / jnp.sqrt(1 - (1 - cs) ** (2 * g1))
               < (1.4 + 2 / (n + 1)) * st.chi_n).astype(dtype)
    path_c = (((1 - cc) * path_c)
              + (h_sigma * math.sqrt(cc * (2 - cc) * st.mu_eff) * yw))       # (45)
    delta = (1 - h_sigma) * cc * (2 - cc)
    keep = 1 + c1 * delta - c1 - cmu                                   # sum w = 1
    if diagonal:
        cov = ((keep * cov) + (c1 * path_c ** 2)
               + (cmu * _sum(w[:, None] * ysel ** 2)))
        cov = jnp.maximum(cov, jnp.finfo(dtype).tiny)
        scales = jnp.sqrt(cov)
    else:
        rank_mu = _sum(w[:, None, None] * ysel[:, :, None] * ysel[:, None, :])
        cov = ((keep * cov) + (c1 * jnp.outer(path_c, path_c))
               + (cmu * rank_mu))                                    # (47)
        cov, = materialize((0.5 * (cov + cov.T),))      # eigh reads the stored matrix
        evals, basis = jnp.linalg.eigh(cov)
        scales = jnp.sqrt(jnp.maximum(evals, jnp.finfo(dtype).tiny))
    expo = jnp.clip(cs / st.d_sigma * (ps_norm / st.chi_n - 1), -50.0, 50.0)
    sigma = sigma * jnp.exp(expo)                                      # (44)
    return mean, sigma, cov, basis, scales, path_sigma, path_c


def step(config: Config, key, state: State, problem, params: Params):
    """One generation: sample lambda points, evaluate them, update; restart if a termination
    criterion fires. Returns ``(state, StepInfo)``."""
    lam = config.population_size
    dtype = state.positions.dtype
    d = state.positions.shape[1]
    st = strategy(d, lam, config.diagonal)
    low, width = _unit(problem, dtype)
    z, fresh_mean = draw(key, lam, d, dtype)
    u, y = sample(state.mean, state.sigma, state.basis, state.scales, z, config.diagonal)
    positions = pop_ops.clip_to_box(low[None, :] + u * width[None, :], problem.lower,
                                    problem.upper)
    fitness = problem.evaluate(positions)
    best_position, best_fitness = pop_ops.update_best(positions, fitness, state.best_position,
                                                      state.best_fitness)
    mean, sigma, cov, basis, scales, ps, pc = update(
        state.mean, state.sigma, state.cov, state.basis, state.scales, state.path_sigma,
        state.path_c, state.generation, y, fitness, st, config.diagonal)
    history = jnp.roll(state.history, 1).at[0].set(jnp.min(fitness))
    generation = state.generation + 1
    if config.restarts:
        finite = jnp.isfinite(fitness)
        span = jnp.max(jnp.where(finite, fitness, -jnp.inf)) - jnp.min(fitness)
        hspan = jnp.max(history) - jnp.min(history)
        tol_fun = (generation >= st.history) & (jnp.maximum(span, hspan) < params.tol_fun)
        diag_c = cov if config.diagonal else jnp.diagonal(cov)
        sd = jnp.sqrt(jnp.maximum(diag_c, 0.0))
        tol_x = sigma * jnp.maximum(jnp.max(sd), jnp.max(jnp.abs(pc))) < params.tol_x
        no_effect = jnp.any(mean == mean + 0.2 * sigma * sd)
        cond_max = 1e14 if dtype == jnp.float64 else 1e12
        cond = (jnp.max(scales) / jnp.min(scales)) ** 2 > cond_max
        up = sigma > 1e20 * params.sigma0
        bad = ~(jnp.all(jnp.isfinite(mean)) & jnp.isfinite(sigma) & jnp.all(jnp.isfinite(scales)))
        restart = tol_fun | tol_x | no_effect | cond | up | bad
        fresh = _fresh(fresh_mean, params.sigma0, d, st.history, config.diagonal, dtype)
        cur = dict(mean=mean, sigma=sigma, cov=cov, basis=basis, scales=scales, path_sigma=ps,
                   path_c=pc, generation=generation, history=history)
        dist = {k: jnp.where(restart, fresh[k], v) for k, v in cur.items()}
    else:
        restart = jnp.asarray(False)
        dist = dict(mean=mean, sigma=sigma, cov=cov, basis=basis, scales=scales, path_sigma=ps,
                    path_c=pc, generation=generation, history=history)
    new_state = State(positions=positions, fitness=fitness, best_position=best_position,
                      best_fitness=best_fitness, num_evals=state.num_evals + jnp.int32(lam),
                      iteration=state.iteration + 1,
                      restarts=state.restarts + restart.astype(jnp.int32), **dist)
    return new_state, StepInfo(best_fitness=best_fitness, sigma=dist["sigma"],
                               restarted=restart)


SPEC = AlgorithmSpec(
    name="cmaes",
    label="CMA-ES",
    config_type=Config,
    params_type=Params,
    init=init,
    step=step,
    ranges={"sigma0": Range(0.0, 1.0, low_open=True, note="a fraction of the box's width"),
            "tol_fun": Range(0.0), "tol_x": Range(0.0)},
    description="(mu/mu_w, lambda)-CMA-ES with restarts (Hansen 2016 tutorial)",
    defaults=("strategy parameters from Hansen's tutorial (2016, Table 1), sigma0 = 0.2 of the "
              "box, termination criteria and their tolerances from its appendix B.3."),
    population_rule=default_population,
)
make = SPEC.make
