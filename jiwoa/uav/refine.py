"""Gradient refinement of planned paths (memetic planning): a metaheuristic finds the basin, a
gradient method on the same differentiable cost polishes its best decision vectors, and trials
it left infeasible get restarts around their answer.

:func:`refine_batch` runs inside the compiled plan program (:func:`jiwoa.uav.planning.plan`
with ``refine=RefineConfig(...)``). Every trial's ``top_k`` candidates (the best-so-far point,
then the best points of the final population) are polished by ``steps`` iterations of the
chosen method on the path cost :func:`jiwoa.uav.path.evaluate` (penalties included, so the
gradient also pushes out of collisions and back into the altitude band and the turn and pitch
limits). A trial still infeasible after that gets ``restarts`` more descents from Gaussian
steps of ``restart_scale`` times the decision box's width, the even ones around its best point,
the odd ones around the box's centre (the straight start-goal line in the "line" and
"perpendicular" frames), drawn from the trial's own stream ``fold_in(trial key,
REFINE_STREAM)``: the metaheuristic often ends in a gap too narrow for the safety radius, a
local minimum of the collision penalty that no descent from it leaves. A refined candidate is kept only if

* its spline meets every constraint (``PathTerms.feasible``), and
* its cost is lower than the trial's best-so-far cost, or the best-so-far path is infeasible.

So refinement never returns a path worse than the metaheuristic's, and never turns a feasible
plan into an infeasible one (tested).

Methods. ``"ladder"`` (the default): L-BFGS directions (two-loop recursion, memory
``memory``) with a fixed line search: the loss at ``linesearch_steps`` step lengths
``2, 1, 1/2, ...`` along the direction, evaluated at once, the lowest kept if it decreases the
loss (else the iterate stays and the memory is dropped). Every iteration costs the same, so
under ``vmap`` no trial waits for another's search, and the program has no nested loop (it
compiles in seconds). It works in the box's unit coordinates ``u = (x - lower) / (upper -
lower)`` (the spherical encoding mixes metres and radians); the first step of a descent (no
curvature yet) is the gradient's direction scaled to ``FIRST_STEP`` of the box. ``"lbfgs"``:
optax L-BFGS with the zoom line search (at most ``linesearch_steps`` evaluations; the earlier
release's method, its numbers bit for bit with ``restarts=0``); ``"adam"``: optax Adam
(``learning_rate`` in decision units). The iterate is projected onto the decision box after
every step (the loss is evaluated at the projected point): the refined vector stays where the
optimiser's own search lives.

Work list. The descents of a batch are one list: the trials' candidates first, then the
restarts of the trials still infeasible after them; a ``lax.while_loop`` polishes it in chunks
of ``trials x top_k`` descents, so restarts cost time only for the trials that need them (a
batch that is all feasible after its candidates pays one chunk). A trial's numbers depend on its
own key and answer alone, not on the chunk its descents share (tested: independent of the batch
size).

The cost is piecewise smooth (the certified clearance is a minimum over obstacles, the
penalties are hinges), so curvature pairs can be poor where the active obstacle changes; the
line search keeps every accepted step a decrease, and the acceptance rule above keeps the
result safe whatever the iterations do. Non-finite values (a NaN gradient at a degenerate
spline) stop nothing: such a candidate fails the acceptance test and the metaheuristic's path is
kept.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from jiwoa.uav.path import CostParams, PathConfig, PathTerms, evaluate
from jiwoa.uav.scene import Scene

__all__ = ["RefineConfig", "check_refine", "refine_batch", "refine_trial", "REFINE_METHODS",
           "REFINE_STREAM", "FIRST_STEP"]

REFINE_METHODS = ("ladder", "lbfgs", "adam")
REFINE_STREAM = 0x5EF1       # fold_in(trial key, REFINE_STREAM): the restarts' random stream
FIRST_STEP = 0.05            # "ladder": a descent's first step, as a fraction of the box


class RefineConfig(NamedTuple):
    """Gradient refinement after the metaheuristic (static: part of the compiled program).

    ``top_k``: candidates polished per trial (the best-so-far point, then the best of the final
    population; in [1, 64]); ``steps``: gradient iterations per descent (in [1, 10000]);
    ``method``: "ladder" (L-BFGS directions, a fixed line search of ``linesearch_steps`` step
    lengths evaluated at once), "lbfgs" (optax L-BFGS with the zoom line search of at most
    ``linesearch_steps`` evaluations: under ``vmap`` every trial waits for the longest search of
    the batch) or "adam" (``learning_rate`` in decision units: the frame's metres); ``memory``:
    the L-BFGS memory; ``restarts``: descents added for each trial still infeasible after its
    candidates (in [0, 256]), from Gaussian steps of ``restart_scale`` (in (0, 1]) times the
    box's width around its best point and around the box's centre, alternately. The earlier
    release's refinement is ``RefineConfig(method="lbfgs", restarts=0)``, bit for bit.
    Defaults: measured on random 2-D scenes (``benchmarks/plan_quality.py``).
    """

    top_k: int = 1
    steps: int = 20
    method: str = "ladder"
    memory: int = 10
    learning_rate: float = 0.05
    linesearch_steps: int = 8
    restarts: int = 16
    restart_scale: float = 0.1


def check_refine(refine) -> RefineConfig | None:
    """``refine`` validated (None: no refinement), a ValueError naming the field otherwise."""
    if refine is None:
        return None
    if not isinstance(refine, RefineConfig):
        raise TypeError(f"refine must be a jiwoa.uav.refine.RefineConfig or None; got "
                        f"{type(refine).__name__}")
    for name, lo, hi in (("top_k", 1, 64), ("steps", 1, 10_000), ("memory", 1, 100),
                         ("linesearch_steps", 1, 100), ("restarts", 0, 256)):
        v = getattr(refine, name)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise ValueError(f"refine.{name} must be an integer in [{lo}, {hi}]; got {v!r}")
    if refine.method not in REFINE_METHODS:
        raise ValueError(f"refine.method must be one of {', '.join(map(repr, REFINE_METHODS))}; "
                         f"got {refine.method!r}")
    lr = refine.learning_rate
    if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not (
            math.isfinite(lr) and lr > 0):
        raise ValueError(f"refine.learning_rate must be a finite number > 0; got {lr!r}")
    sc = refine.restart_scale
    if isinstance(sc, bool) or not isinstance(sc, (int, float)) or not (
            math.isfinite(sc) and 0 < sc <= 1):
        raise ValueError(f"refine.restart_scale must be a number in (0, 1]; got {sc!r}")
    return refine


def _two_loop(g, S, Y, rho, valid):
    """The L-BFGS product ``H g`` (two-loop recursion; memory rows newest first, ``valid``
    marks the filled ones, the initial matrix scaled by ``s'y / y'y`` of the newest pair)."""
    def back(q, i):
        a = jnp.where(valid[i], rho[i] * jnp.dot(S[i], q), 0.0)
        return q - a * Y[i], a

    q, alphas = jax.lax.scan(back, g, jnp.arange(S.shape[0]))
    yy = jnp.dot(Y[0], Y[0])
    gamma = jnp.where(valid[0] & (yy > 0), jnp.dot(S[0], Y[0]) / jnp.where(yy > 0, yy, 1.0), 0.0)

    def forth(r, i):
        b = jnp.where(valid[i], rho[i] * jnp.dot(Y[i], r), 0.0)
        return r + S[i] * (alphas[i] - b), None

    r, _ = jax.lax.scan(forth, gamma * q, jnp.arange(S.shape[0])[::-1])
    return r


def _ladder(loss, u0, refine: RefineConfig):
    """``refine.steps`` L-BFGS iterations with the fixed ladder line search, in unit box
    coordinates (``loss`` takes ``u`` in [0, 1]^D); returns the last iterate.

    Each iteration takes the value and gradient at its start (one instance of the gradient in
    the program), adds the pair of the step that led there to the memory, then searches: the
    iterate after the last search is returned without a gradient.
    """
    dt = u0.dtype
    m = refine.memory
    value_and_grad = jax.value_and_grad(loss)
    rungs = 2.0 ** (1.0 - jnp.arange(refine.linesearch_steps, dtype=dt))     # 2, 1, 1/2, ...

    def step(carry, _):
        u, u_prev, g_prev, moved, S, Y, rho, valid = carry
        f, g = value_and_grad(u)
        s, y = u - u_prev, g - g_prev
        sy = jnp.dot(s, y)
        keep = moved & (sy > 0) & jnp.isfinite(sy)

        def push(buf, row):
            return jnp.where(keep, jnp.roll(buf, 1, axis=0).at[0].set(row), buf)

        S, Y = push(S, s), push(Y, y)
        rho = push(rho, 1.0 / jnp.where(sy > 0, sy, 1.0))
        valid = jnp.where(keep, jnp.roll(valid, 1).at[0].set(True), valid)
        r = _two_loop(g, S, Y, rho, valid)
        gn = jnp.sqrt(jnp.sum(g * g))
        steepest = -g * (FIRST_STEP / jnp.where(gn > 0, gn, 1.0))
        d = jnp.where(valid[0] & (jnp.dot(r, g) > 0), -r, steepest)
        trial = jnp.clip(u[None] + rungs[:, None] * d[None], 0.0, 1.0)
        ft = jax.vmap(loss)(trial)
        ft = jnp.where(jnp.isfinite(ft), ft, jnp.inf)
        j = jnp.argmin(ft)
        take = ft[j] < f
        valid = valid & take                  # a rejected step: stay, forget the curvature
        return (jnp.where(take, trial[j], u), u, g, take, S, Y, rho, valid), None

    zeros = jnp.zeros((m, u0.shape[0]), dt)
    carry = (u0, u0, jnp.zeros_like(u0), jnp.asarray(False), zeros, zeros, jnp.zeros(m, dt),
             jnp.zeros(m, bool))
    (u, *_), _ = jax.lax.scan(step, carry, None, length=refine.steps)
    return u


def _descend(loss, x0, refine: RefineConfig):
    """``refine.steps`` iterations of the chosen method from ``x0``; returns the last iterate."""
    if refine.method == "lbfgs":
        search = optax.scale_by_zoom_linesearch(max_linesearch_steps=refine.linesearch_steps)
        opt = optax.lbfgs(memory_size=refine.memory, linesearch=search)
        value_and_grad = optax.value_and_grad_from_state(loss)

        def step(carry, _):
            x, state = carry
            value, grad = value_and_grad(x, state=state)
            updates, state = opt.update(grad, state, x, value=value, grad=grad, value_fn=loss)
            return (optax.apply_updates(x, updates), state), None
    else:
        opt = optax.adam(refine.learning_rate)
        grad_fn = jax.grad(loss)

        def step(carry, _):
            x, state = carry
            updates, state = opt.update(grad_fn(x), state, x)
            return (optax.apply_updates(x, updates), state), None

    (x, _), _ = jax.lax.scan(step, (x0, opt.init(x0)), None, length=refine.steps)
    return x


def refine_trial(best_position, best_terms: PathTerms, positions, fitness, lower, upper,
                 scene: Scene, cost: CostParams, config: PathConfig, refine: RefineConfig):
    """One trial's refined ``(position, terms, accepted)``; see the module docstring.

    ``best_position [D]`` and ``best_terms`` (its scored path): the metaheuristic's answer;
    ``positions [N, D]``, ``fitness [N]``: its final population (candidates 2..top_k);
    ``lower``, ``upper``: the decision box.
    """
    def project(x):
        return jnp.clip(x, lower, upper)

    def loss(x):
        return evaluate(project(x), scene, cost, config).cost

    k = min(refine.top_k, positions.shape[0] + 1)
    order = jnp.argsort(jnp.where(jnp.isnan(fitness), jnp.inf, fitness))[: k - 1]
    starts = jnp.concatenate([best_position[None], positions[order]], axis=0)      # [k, D]
    ends = jax.vmap(lambda x0: project(_descend(loss, x0, refine)))(starts)
    terms = jax.vmap(lambda x: evaluate(x, scene, cost, config))(ends)
    finite = jnp.isfinite(terms.cost) & jnp.all(jnp.isfinite(ends), axis=1)
    ok = terms.feasible & finite
    score = jnp.where(ok, terms.cost, jnp.inf)
    pick = jnp.argmin(score)
    better = ok[pick] & ((score[pick] < best_terms.cost) | ~best_terms.feasible)
    chosen = jnp.where(better, ends[pick], best_position)
    chosen_terms = jax.tree_util.tree_map(lambda r, b: jnp.where(better, r[pick], b), terms,
                                          best_terms)
    return chosen, chosen_terms, better


def refine_batch(keys, best, best_terms: PathTerms, positions, fitness, lower, upper,
                 scene: Scene, cost: CostParams, config: PathConfig, refine: RefineConfig):
    """Every trial's refined ``(position [N, D], terms, accepted [N])``: the work list of the
    module docstring (the earlier release's per-trial :func:`refine_trial` for "lbfgs" and
    "adam" without restarts).

    ``keys [N]``: the trials' keys; ``best [N, D]`` and ``best_terms`` (``[N]`` leaves): the
    metaheuristic's answers; ``positions [N, P, D]``, ``fitness [N, P]``: its final
    populations; ``lower``, ``upper``: the decision box.
    """
    if refine.restarts == 0 and refine.method != "ladder":
        return jax.vmap(lambda b, t, p, f: refine_trial(b, t, p, f, lower, upper, scene, cost,
                                                        config, refine))(
            best, best_terms, positions, fitness)
    n, d = best.shape
    dt = best.dtype
    width = upper - lower
    unit = jnp.where(width > 0, width, 1.0)

    def project(x):
        return jnp.clip(x, lower, upper)

    def loss(x):
        return evaluate(project(x), scene, cost, config).cost

    def descend(x0):
        if refine.method == "ladder":      # in the box's unit coordinates
            u = _ladder(lambda u: loss(lower + jnp.clip(u, 0.0, 1.0) * width),
                        (project(x0) - lower) / unit, refine)
            return project(lower + jnp.clip(u, 0.0, 1.0) * width)
        return project(_descend(loss, x0, refine))

    k = min(refine.top_k, positions.shape[1] + 1)
    order = jnp.argsort(jnp.where(jnp.isnan(fitness), jnp.inf, fitness), axis=1)[:, : k - 1]
    cands = jnp.concatenate([best[:, None], jnp.take_along_axis(positions, order[..., None],
                                                                axis=1)], axis=1)  # [N, k, D]
    width_jobs = n * k                      # descents per chunk: chunk 0 = every candidate
    lanes = jnp.arange(width_jobs)
    restarts = refine.restarts
    stream = jax.vmap(lambda key: jax.random.fold_in(key, REFINE_STREAM))(keys)

    def restart_start(trial, r):
        step = jax.random.normal(jax.random.fold_in(stream[trial], r), (d,), dt)
        centre = jnp.where(r % 2 == 0, best[trial], 0.5 * (lower + upper))
        return project(centre + refine.restart_scale * width * step)

    def body(state):
        i, pos, terms, score, accepted, bad_order, nbad = state
        first = i == 0
        r = (i - 1) * width_jobs + lanes                       # restart job numbers
        slot = jnp.minimum(r // max(restarts, 1), n - 1)
        trial = jnp.where(first, lanes // k, bad_order[slot])
        valid = first | (r < nbad * restarts)
        again = jax.vmap(restart_start)(trial, r % max(restarts, 1))
        starts = jnp.where(first, cands.reshape(width_jobs, d), again)
        ends = jax.vmap(descend)(starts)
        ev = jax.vmap(lambda x: evaluate(x, scene, cost, config))(ends)
        ok = valid & ev.feasible & jnp.isfinite(ev.cost) & jnp.all(jnp.isfinite(ends), axis=1)
        sc = jnp.where(ok, ev.cost, jnp.inf)
        low = jax.ops.segment_min(sc, trial, num_segments=n)                      # [N]
        win = jax.ops.segment_min(jnp.where(ok & (sc == low[trial]), lanes, width_jobs),
                                  trial, num_segments=n)
        better = (win < width_jobs) & (low < score)
        w = jnp.minimum(win, width_jobs - 1)
        pos = jnp.where(better[:, None], ends[w], pos)
        terms = jax.tree_util.tree_map(lambda e, t: jnp.where(better, e[w], t), ev, terms)
        score = jnp.where(better, low, score)
        accepted = accepted | better
        still = ~terms.feasible
        bad_order = jnp.where(first, jnp.argsort(~still, stable=True), bad_order)
        nbad = jnp.where(first, jnp.sum(still), nbad)
        return i + 1, pos, terms, score, accepted, bad_order, nbad

    def more(state):
        i, nbad = state[0], state[6]
        return (i == 0) | ((i - 1) * width_jobs < nbad * restarts)

    score0 = jnp.where(best_terms.feasible, best_terms.cost, jnp.inf)
    state = (jnp.asarray(0), best, best_terms, score0, jnp.zeros(n, bool),
             jnp.arange(n), jnp.asarray(0))
    _, pos, terms, _, accepted, _, _ = jax.lax.while_loop(more, body, state)
    return pos, terms, accepted
