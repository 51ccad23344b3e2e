"""The whale update shared by WOA (section 2) and IWOA (section 3).

WOA and IWOA differ only in where the numbers come from (random C or the C(t) schedule, linear
a or IWOA's alpha, inertia weight gamma, uniform or Tent initialisation), not in the move
itself. ``whale_move`` is the deterministic move given those numbers; ``draw_whales`` turns one
block of random words into them; ``whale_init`` and ``whale_step`` assemble an algorithm from
a :class:`WhaleConfig`, so WOA is IWOA with every change switched off.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa import chaos, schedules
from jiwoa.ops import population as pop_ops
from jiwoa.ops.random import materialize, uniform_from_bits
from jiwoa.ops.whale_draws import WhaleDraws, draw_whales, draw_whales_data

__all__ = [
    "WhaleConfig",
    "WhaleParams",
    "WhaleState",
    "WhaleInfo",
    "WhaleBestInfo",
    "WhaleDraws",
    "whale_move",
    "draw_whales",
    "spiral_l",
    "whale_init",
    "whale_step",
    "DATA",
    "VARIANT_FIELDS",
    "WhaleDataParams",
    "shared_form",
]

class WhaleConfig(NamedTuple):
    """Static settings of the whale family (hashable; changing one recompiles).

    Attributes:
      population_size: number of whales N.
      num_steps: number of iterations T.
      init: "uniform" (WOA) or "tent" (IWOA, section 3.1).
      coefficient: "random" (WOA: C = 2 r2 per whale) or "nonlinear" (IWOA: C = 2 - (t/T)^3,
        section 3.2).
      convergence: "linear" (WOA: a = 2 (1 - t/T)) or "cosine" (IWOA's two-branch alpha,
        section 3.3).
      weight: inertia weight gamma: "fixed" (gamma = 1, WOA), "linear" or "adaptive" (IWOA,
        section 3.4). Table 4.1 compares the three.
      diagnostics: record the population diversity and the step-size statistics of
        exploration / exploitation moves (EDBI, Table 4.1) in every step's info. Two extra
        passes over the population, about a third of a step's time on a CPU; with False the
        info is a :class:`WhaleBestInfo` (best-so-far, mean fitness, a, gamma).
      coefficients: how the paper's "coefficient vectors" A and C are read (section 2.1):

        * "scalar" (default): one r1 and one r2 per whale, as in Mirjalili's reference code,
          so A = 2 a r1 - a and C = 2 r2 are per-whale scalars and the |A| >= 1 test picks
          exploration or encircling for the whole whale. Every move is then X* (or X_rand)
          plus a multiple of the one vector |C X* - X|, whose coordinates are all >= 0:
          one number scales every coordinate's step, which pulls towards the origin.
          ``python benchmarks/coefficients.py`` (50 trials x 500 steps, N = 30, float64)
          measures it: scalar WOA / IWOA reach 1e-84 / 6e-67 on F1 and exactly 0 on F4 and
          F6 (the paper's Table 4.2 IWOA: 0, 1e-72, 1e-10), but 4e4 / 5e4 on the shifted F1s
          and 4e2 / 6e2 on F6s. The vector reading gets 3e-22 / 8e-18 on F1 and about 150
          on F4, but 14 / 2.8 on F1s and 1.1 / 1.0 on F6s. The default stays "scalar": it
          reproduces Table 4.2 (IWOA solves 5 of F1-F6 as in the paper; vector: 2).
        * "vector": r1 and r2 drawn per whale AND per dimension, so A and C are [N, D] and the
          products of equations 2.1-2.2 are elementwise, as the paper's notation
          (A . D, C . X*) reads. For IWOA the C of section 3.2 is the deterministic C(t),
          the same for every coordinate, so there the vector reading changes A only.
          The branch test is per dimension: coordinate d follows the search rule (2.1,
          towards X_rand) where |A_d| >= 1 and the encircling rule (2.2, towards X*) where
          |A_d| < 1. Reason: 2.1 and 2.2 are elementwise equations, so the coordinate-wise
          test is the one that applies each equation where its coefficient says so; it keeps
          the exploration share of the a-schedule of the scalar reading (a coordinate
          explores with probability 1 - 1/a for a > 1, never once a < 1, the paper's "|A| < 1
          forces exploitation"). A norm test would not: ||A|| of D uniform coordinates in
          [-a, a] is about a sqrt(D / 3) (3.2 a for D = 30), so whales would keep exploring
          far into the a < 1 half of the run. The spiral coin p and l stay one per whale.
          For EDBI (``diagnostics``) a non-spiral whale counts as exploring when at least
          half of its coordinates follow the search rule.
      spiral: the spiral parameter l of the bubble-net move (section 2.3): "paper" (default)
        draws l ~ U(-1, 1) as the paper states; "mirjalili" follows Mirjalili's reference
        code, l = (a2 - 1) r + 1 with r ~ U(0, 1) and a2 = -1 - t/T falling linearly from -1
        to -2 over the run (so l in (a2, 1]: later spirals get e^{b l} < e^{-1}, tighter
        around X*).
    """

    population_size: int = 30
    num_steps: int = 500
    init: str = "tent"
    coefficient: str = "nonlinear"
    convergence: str = "cosine"
    weight: str = "adaptive"
    diagnostics: bool = True
    coefficients: str = "scalar"
    spiral: str = "paper"


CONFIG_CHOICES = {
    "init": ("uniform", "tent"),
    "coefficient": ("random", "nonlinear"),
    "convergence": ("linear", "cosine"),
    "weight": schedules.WEIGHT_STRATEGIES,
    "diagnostics": (True, False),
    "coefficients": ("scalar", "vector"),
    "spiral": ("paper", "mirjalili"),
}


class WhaleParams(NamedTuple):
    """Dynamic numbers of the whale family (a new value never recompiles).

    Attributes:
      b: spiral shape constant of the bubble-net move (section 2.3); 1 in the paper.
      p_alpha: probability threshold P_alpha of IWOA's alpha (section 3.3), in [0, 1]; unused
        by WOA. The paper gives no value. 0.7 had the best mean rank of median final error over
        F1-F9 in ``JAX_ENABLE_X64=1 python benchmarks/p_alpha_sweep.py`` (P_alpha in 0, 0.1,
        ..., 1; 30 trials x 500 steps, population 30, float64, seed 2024): mean ranks 9.06
        (0.0), 7.33, 6.33, 5.78, 5.22, 5.89, 5.33, 4.78 (0.7), 5.44, 5.00, 5.83 (1.0). Values
        below 0.3 fail on F2, F7 and F9; values below 0.6 stall on F3 (error 28.7 vs 0.22).
    """

    b: float = 1.0
    p_alpha: float = 0.7


# ---------------------------------------------------------------------------------------------
# The whale variants as data: one program for WOA, IWOA and every ablation of Table 4.1

DATA = "data"  # a config value: read this switch from WhaleDataParams (see shared_form)
VARIANT_FIELDS = ("init", "coefficient", "convergence", "weight", "spiral")
SHARED_FIELDS = ("init", "coefficient", "weight")   # made data by shared_form


class WhaleDataParams(NamedTuple):
    """:class:`WhaleParams` plus the switches of :data:`VARIANT_FIELDS` as int32 codes (the
    index of the value in ``CONFIG_CHOICES[field]``), for a config whose switches are
    :data:`DATA` (:func:`shared_form`)."""

    b: Any
    p_alpha: Any
    init: Any
    coefficient: Any
    convergence: Any
    weight: Any
    spiral: Any


def shared_form(config: WhaleConfig, params: WhaleParams):
    """``(config, params)`` of the program that serves every whale variant of these shapes.

    The whale variants differ in numbers that can be chosen at run time: the switches of
    :data:`SHARED_FIELDS` (init, C, inertia weight) become data (:class:`WhaleDataParams`
    codes), so every variant of the scalar reading (``coefficients="scalar"``) with the same
    convergence factor and spiral reading is ONE compiled program: Table 4.1's three inertia
    weights, and IWOA with uniform init or random C. It draws what the union of the variants
    needs (WOA's r2, the extra row of IWOA's alpha draws) from the same counter-based hash, so
    a variant's words are those of its static config (the first N hashes of N + 1 are the N
    hashes of N); the schedules are scalars per step, computed for every side and selected;
    the initial population is a ``lax.cond`` on an unbatched code (one branch runs); with the
    fixed weight the update is computed without the factor gamma = 1, as the static program
    computes it. Every variant's seeded numbers are then its static config's, bit for bit
    (tested: XLA's fused multiply-add contraction follows the expression, so this is checked,
    not assumed). Two switches stay static because as data they changed the last bit: the
    spiral reading (WOA: 1-ulp differences from step 33 on F8, then growing along the chaotic
    run) and the convergence factor (linear a with a non-unit weight), so WOA and IWOA keep a
    program each. The vector reading keeps its static program too (its draw layout depends on
    the variant). ``(config, params)`` are returned unchanged where the form does not apply.
    """
    if config.coefficients != "scalar" or any(getattr(config, f) == DATA
                                              for f in VARIANT_FIELDS):  # already shared
        return config, params
    codes = {f: np.int32(CONFIG_CHOICES[f].index(getattr(config, f))) for f in VARIANT_FIELDS}
    return (config._replace(**{f: DATA for f in SHARED_FIELDS}),
            WhaleDataParams(b=params.b, p_alpha=params.p_alpha, **codes))


class WhaleState(NamedTuple):
    positions: jax.Array  # [N, D]
    fitness: jax.Array  # [N], NaN mapped to +inf
    best_position: jax.Array  # [D], best point found so far
    best_fitness: jax.Array  # [], its fitness
    num_evals: jax.Array  # [] int32, fitness evaluations so far
    iteration: jax.Array  # [] int32, the next step index t


class WhaleInfo(NamedTuple):
    """Per-step record (stacked over steps by ``run``)."""

    best_fitness: jax.Array  # best-so-far after the step
    mean_fitness: jax.Array  # mean of the finite fitness values of the new population
    diversity: jax.Array  # mean distance to the best, relative to the box diagonal
    convergence: jax.Array  # a (WOA) or alpha (IWOA) used in the step
    gamma: jax.Array  # inertia weight used in the step
    moves: pop_ops.MoveStats  # step sizes of exploration / exploitation moves (EDBI)


class WhaleBestInfo(NamedTuple):
    """Per-step record without the population diagnostics (``diagnostics=False``)."""

    best_fitness: jax.Array
    mean_fitness: jax.Array
    convergence: jax.Array
    gamma: jax.Array


def whale_move(positions, best_position, rand_index, A, C, l, spiral, gamma, b,
               unit_gamma=None):
    """The synchronous whale update (sections 2.1-2.3; with gamma, section 3.4).

    For whale i with scalars A_i, C_i, l_i and coin p_i (``spiral`` = p_i >= 0.5)::

        encircle   (p < 0.5, |A| < 1):  X* - gamma A |C X* - X|                (2.2 / 3.4)
        spiral     (p >= 0.5):          gamma |X* - X| e^{b l} cos(2 pi l) + X* (2.3 / 3.4)
        search     (p < 0.5, |A| >= 1): X_rand - gamma A |C X_rand - X|         (2.1 / 3.4)

    computed as one expression ``target + k |c target - X|`` with ``target`` the best or the
    random whale, ``k = -gamma A`` or ``gamma e^{bl} cos(2 pi l)`` and ``c = C`` or 1.
    ``X*`` is the best position found so far (as in Mirjalili's reference code); all whales
    move from the positions of step t (the MATLAB code moves them one by one: a documented
    deviation). WOA is ``gamma = 1``. Clipping to the box is the caller's.

    With A of shape [N, D] (the vector reading, ``coefficients="vector"``) the products are
    elementwise and the branch is chosen per coordinate: coordinate d of a non-spiral whale
    uses X*_d where |A_id| < 1 and X_rand,d where |A_id| >= 1 (see :class:`WhaleConfig`).

    Args:
      positions: [N, D]; best_position: [D]; rand_index: int [N];
      A, C, l: [N] (C may be a scalar); or A [N, D] with C [N, D] or a scalar;
      spiral: bool [N]; gamma, b: scalars.
      unit_gamma: None, or (the variants as data, :func:`shared_form`) a traced bool saying
        that gamma is the fixed weight 1: ``k`` is then computed without the factor, as a
        static fixed-weight config's program computes it (where gamma = 1 folds away), so
        that the compiler's contraction of the update into fused multiply-adds, and with
        it the last bit, is the same as there.
    Returns:
      new positions [N, D] (unclipped).
    """
    if A.ndim == 2:
        return _whale_move_vector(positions, best_position, rand_index, A, C, l, spiral, gamma,
                                  b)
    num_whales = positions.shape[0]
    use_best = spiral | (jnp.abs(A) < 1)
    # row num_whales of the extended population is X*: one gather picks every target
    target_index = jnp.where(use_best, num_whales, rand_index)
    C = jnp.broadcast_to(C, A.shape)
    k = jnp.where(spiral, gamma * jnp.exp(b * l) * jnp.cos(2.0 * jnp.pi * l), -gamma * A)
    if unit_gamma is not None:
        k = jnp.where(unit_gamma, jnp.where(spiral, jnp.exp(b * l) * jnp.cos(2.0 * jnp.pi * l),
                                            -A), k)
    c = jnp.where(spiral, jnp.ones_like(C), C)
    # per-whale numbers computed once, not once per coordinate (ops/random.py: materialize)
    target_index, k, c = materialize((target_index, k, c))
    target = jnp.concatenate([positions, best_position[None, :]], axis=0)[target_index]
    return target + k[:, None] * jnp.abs(c[:, None] * target - positions)


def _whale_move_vector(positions, best_position, rand_index, A, C, l, spiral, gamma, b):
    """``whale_move`` with per-coordinate A [N, D] (and C [N, D] or scalar)."""
    rand_index, l, spiral = materialize((rand_index, l, spiral))
    spiral = spiral[:, None]
    use_best = spiral | (jnp.abs(A) < 1)  # [N, D]: the branch per coordinate
    target = jnp.where(use_best, best_position[None, :], positions[rand_index])
    spiral_k = gamma * jnp.exp(b * l) * jnp.cos(2.0 * jnp.pi * l)  # [N]
    k = jnp.where(spiral, spiral_k[:, None], -gamma * A)
    c = jnp.where(spiral, jnp.ones((), A.dtype), C)
    return target + k * jnp.abs(c * target - positions)


def spiral_l(u, t, T, dtype):
    """Mirjalili's spiral parameter ``l = (a2 - 1) u + 1``, ``a2 = -1 - t / T``, u ~ U(0, 1)."""
    a2 = (-1.0 - jnp.asarray(t, dtype) / T).astype(dtype)
    return (a2 - 1.0) * u + 1.0


def whale_init(config: WhaleConfig, key, problem, params) -> WhaleState:
    """Initial population (uniform, or Tent chaotic for IWOA, section 3.1) and its best."""
    lower, upper = problem.lower, problem.upper

    def tent(key):
        unit = chaos.tent(key, (config.population_size, problem.num_dims), lower.dtype)
        return pop_ops.scale_to_box(unit, lower, upper)  # section 3.1: map to the box

    def uniform(key):
        return pop_ops.uniform_population(key, config.population_size, lower, upper)

    if config.init == DATA:   # shared_form: the code is unbatched, one branch runs
        positions = jax.lax.cond(params.init == CONFIG_CHOICES["init"].index("tent"), tent,
                                 uniform, key)
    else:
        positions = tent(key) if config.init == "tent" else uniform(key)
    fitness = problem.evaluate(positions)
    i = jnp.argmin(fitness)
    return WhaleState(
        positions=positions,
        fitness=fitness,
        best_position=positions[i],
        best_fitness=fitness[i],
        num_evals=jnp.asarray(config.population_size, jnp.int32),
        iteration=jnp.asarray(0, jnp.int32),
    )


def _numbers(config: WhaleConfig, key, t, T, N, dtype, params, num_dims):
    """A step's draws and ``(a, C, gamma, l)``. A switch of the config that is :data:`DATA`
    (:func:`shared_form`) is read from ``params``: both sides are computed (scalars per step,
    or [N] words that the union of the variants draws anyway) and its code selects, so each
    variant gets the numbers of its static config."""
    def chosen(field, value):  # a Python bool for a static switch, a traced one for data
        if getattr(config, field) == DATA:
            return getattr(params, field) == CONFIG_CHOICES[field].index(value)
        return getattr(config, field) == value

    def pick(flag, yes, no):
        return (yes() if flag else no()) if isinstance(flag, bool) else jnp.where(flag, yes(),
                                                                                  no())

    random_c, cosine = chosen("coefficient", "random"), chosen("convergence", "cosine")
    if isinstance(random_c, bool) and isinstance(cosine, bool):
        draws, extra_words = draw_whales(key, N, dtype, with_r2=random_c, extra=cosine,
                                         num_dims=num_dims)
    else:
        draws, extra_words = draw_whales_data(key, N, dtype, random_c)
    a = pick(cosine,   # section 3.3: one (u, n) pair per step, from the extra row of words
             lambda: schedules.iwoa_alpha(t, T, *uniform_from_bits(extra_words, dtype),
                                          params.p_alpha).astype(dtype),
             lambda: schedules.woa_a(t, T).astype(dtype))  # section 2.1
    C = pick(random_c, lambda: 2.0 * draws.r2,  # section 2.1: C = 2 r
             lambda: schedules.iwoa_c(t, T).astype(dtype))  # section 3.2
    if config.weight == DATA:
        weights = [schedules.gamma(w, t, T).astype(dtype) for w in schedules.WEIGHT_STRATEGIES]
        gamma = jnp.select([params.weight == i for i in range(len(weights))], weights)
    else:
        gamma = schedules.gamma(config.weight, t, T).astype(dtype)  # section 3.4
    # Mirjalili's l: u recovered exactly (l = 2u - 1, u a multiple of 2**-23, ops/random.py);
    # the paper's: section 2.3, l ~ U(-1, 1)
    l = pick(chosen("spiral", "mirjalili"), lambda: spiral_l(0.5 * (draws.l + 1.0), t, T, dtype),
             lambda: draws.l)
    return draws, a, C, gamma, l


def whale_step(config: WhaleConfig, key, state: WhaleState, problem, params):
    """One synchronous step of every whale; returns ``(state, WhaleInfo)``."""
    N, T = config.population_size, config.num_steps
    t = state.iteration
    dtype = state.positions.dtype
    lower, upper = problem.lower, problem.upper
    vector = config.coefficients == "vector"
    draws, a, C, gamma, l = _numbers(config, key, t, T, N, dtype, params,
                                     problem.num_dims if vector else None)
    A = 2.0 * a * draws.r1 - a  # section 2.1: A = 2 a r - a

    unit = (params.weight == schedules.WEIGHT_STRATEGIES.index("fixed")
            if config.weight == DATA else None)
    moved = whale_move(state.positions, state.best_position, draws.rand_index, A, C, l,
                       draws.spiral, gamma, params.b, unit)
    positions = pop_ops.clip_to_box(moved, lower, upper)
    fitness = problem.evaluate(positions)
    best_position, best_fitness = pop_ops.update_best(positions, fitness, state.best_position,
                                                      state.best_fitness)
    finite = jnp.isfinite(fitness)
    mean_fitness = jnp.sum(jnp.where(finite, fitness, 0)) / jnp.maximum(jnp.sum(finite), 1)
    if config.diagnostics:
        search = jnp.abs(A) >= 1
        if vector:  # a whale explores when at least half its coordinates search
            search = 2 * jnp.sum(search, axis=1) >= problem.num_dims
        explore = ~draws.spiral & search  # search-for-prey moves (4.1, EDBI)
        info = WhaleInfo(
            best_fitness=best_fitness,
            mean_fitness=mean_fitness,
            diversity=pop_ops.diversity(positions, best_position, lower, upper),
            convergence=a,
            gamma=gamma,
            moves=pop_ops.move_stats(state.positions, positions, explore, lower, upper),
        )
    else:
        info = WhaleBestInfo(best_fitness, mean_fitness, a, gamma)
    new_state = WhaleState(
        positions=positions,
        fitness=fitness,
        best_position=best_position,
        best_fitness=best_fitness,
        num_evals=state.num_evals + jnp.int32(N),
        iteration=t + 1,
    )
    return new_state, info
