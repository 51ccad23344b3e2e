"""Plain-NumPy SHADE (Tanabe & Fukunaga 2013), written from the paper's Algorithm 1 one member at a
time, with Python lists for the archive and the success sets. Does not import jiwoa.

The random numbers are given (the JAX module's draws): 32-bit words for the index choices (a word
w picks entry floor(w n / 2**32) of a list of n), uniforms in [0, 1) for the rest. Where the paper
leaves a choice open, the reading is jiwoa's (documented in jiwoa/algorithms/shade.py):

* CR_i = Normal(M_CR[r_i], 0.1) by the inverse normal distribution function of u + 2**-24,
  clipped to [0, 1];
* F_i = Cauchy(M_F[r_i], 0.1) by the inverse Cauchy distribution function of the given
  uniforms plus 2**-24, the first positive of them; if none is positive, the inverse
  distribution function of the Cauchy restricted to (0, inf) at 1 - fallback; then min(F, 1);
* p_i = 2/N + u (max(0.2, 2/N) - 2/N); the pbest candidates are the max(2, round-half-up(N p_i))
  best members (at most N), in stable order of fitness;
* the archive deletes, while it holds more than N members, the member with the largest key
  (the later one on ties): a random deletion driven by the given keys.

With ``next_size`` (L-SHADE's population size reduction, Tanabe & Fukunaga 2014), the worst
members (largest fitness, the later one on ties) are deleted after the generation until
``next_size`` remain, and the archive's capacity is ``next_size``. The population passed in is
then only the current members (the draws of rows 0 .. n-1 are theirs).
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

from tests.reference.de_np import from_word, pick, repair, value_of


def normal_cr(location: float, scale: float, unit: float) -> float:
    z = NormalDist().inv_cdf(unit + 2.0**-24)
    return min(max(location + scale * z, 0.0), 1.0)


def cauchy_f(location: float, scale: float, units, fallback: float) -> float:
    """Cauchy(location, scale) redrawn while <= 0 (over the given uniforms), truncated at 1."""
    for u in units:
        f = location + scale * math.tan(math.pi * (u + 2.0**-24 - 0.5))
        if f > 0:
            return min(f, 1.0)
    # the Cauchy conditioned on F > 0: its distribution function is c0 at F = 0
    c0 = 0.5 + math.atan((0.0 - location) / scale) / math.pi
    q = c0 + (1.0 - c0) * (1.0 - fallback)
    f = location + scale * math.tan(math.pi * (q - 0.5))
    return min(f, 1.0)


def pbest_count(p_unit: float, p_max: float, n: int) -> int:
    p_min = 2.0 / n
    p = p_min + p_unit * (max(p_max, p_min) - p_min)
    return min(max(int(math.floor(n * p + 0.5)), 2), n)


def step(state: dict, draws: dict, params: dict, lower, upper, fitness,
         next_size: int | None = None) -> dict:
    """One generation. ``state``: positions [N, D], fitness [N], archive (a list of [D] points, in
    entry order), memory_f, memory_cr (lists of H), memory_index, best_position, best_fitness.
    ``draws``: the fields of ``jiwoa.algorithms.shade.Draws`` as arrays. ``params``: p_max,
    scale_f, scale_cr. Returns the new state (same keys) plus ``trials``, ``trial_fitness``, ``f``,
    ``cr``."""
    x = np.array(state["positions"], dtype=np.float64)
    fx = np.array(state["fitness"], dtype=np.float64)
    archive = [np.array(a) for a in state["archive"]]
    memory_f, memory_cr = list(state["memory_f"]), list(state["memory_cr"])
    k = int(state["memory_index"])
    n, d = x.shape
    h = len(memory_f)
    union = [x[j] for j in range(n)] + archive
    ranked = list(np.argsort(fx, kind="stable"))

    trials = np.empty_like(x)
    f_used, cr_used = np.empty(n), np.empty(n)
    for i in range(n):
        r = from_word(draws["memory_words"][i], h)
        cr = normal_cr(memory_cr[r], params["scale_cr"], float(draws["cr_unit"][i]))
        f = cauchy_f(memory_f[r], params["scale_f"], [float(u) for u in draws["f_units"][i]],
                     float(draws["f_fallback"][i]))
        f_used[i], cr_used[i] = f, cr
        top = ranked[:pbest_count(float(draws["p_unit"][i]), params["p_max"], n)]
        pbest = top[from_word(draws["pbest_words"][i], len(top))]
        r1 = pick(draws["r1_words"][i], n, {i})
        r2 = pick(draws["r2_words"][i], len(union), {i, r1})
        j_rand = from_word(draws["j_rand_words"][i], d)
        for j in range(d):
            if draws["crossover"][i, j] < cr or j == j_rand:
                v = x[i, j] + f * ((x[pbest, j] - x[i, j]) + (x[r1, j] - union[r2][j]))
                trials[i, j] = repair(v, x[i, j], lower[j], upper[j])
            else:
                trials[i, j] = x[i, j]
    trial_f = np.array([value_of(fitness, u) for u in trials])

    keys = [int(w) for w in draws["archive_keys"]]
    rows = len(keys) // 2  # the draws cover every row of the JAX arrays: N >= n
    capacity = n if next_size is None else next_size
    entries = [(keys[s], archive[s]) for s in range(len(archive))]
    s_cr, s_f, s_delta = [], [], []
    new_x, new_f = x.copy(), fx.copy()
    for i in range(n):
        if trial_f[i] <= fx[i]:
            new_x[i], new_f[i] = trials[i], trial_f[i]
        if trial_f[i] < fx[i]:
            entries.append((keys[rows + i], x[i].copy()))
            s_cr.append(cr_used[i])
            s_f.append(f_used[i])
            s_delta.append(abs(fx[i] - trial_f[i]))
    while len(entries) > capacity:  # delete a random member: the largest key, later on ties
        top_key = max(key for key, _ in entries)
        last = max(j for j, (key, _) in enumerate(entries) if key == top_key)
        del entries[last]
    if s_cr:
        total = sum(s_delta)
        w = [delta / total for delta in s_delta]
        memory_cr[k] = sum(wi * c for wi, c in zip(w, s_cr))
        memory_f[k] = (sum(wi * f * f for wi, f in zip(w, s_f))
                       / sum(wi * f for wi, f in zip(w, s_f)))
        k = (k + 1) % h

    best_x, best_f = np.array(state["best_position"]), float(state["best_fitness"])
    for i in range(n):
        if trial_f[i] < best_f:
            best_x, best_f = trials[i].copy(), trial_f[i]
    if next_size is not None:  # L-SHADE: delete the worst until next_size remain
        members = list(range(n))
        while len(members) > next_size:
            worst = max(new_f[j] for j in members)
            members.remove(max(j for j in members if new_f[j] == worst))
        new_x, new_f = new_x[members], new_f[members]
    return dict(positions=new_x, fitness=new_f, archive=[a for _, a in entries],
                memory_f=memory_f, memory_cr=memory_cr, memory_index=k, best_position=best_x,
                best_fitness=best_f, trials=trials, trial_fitness=trial_f, f=f_used,
                cr=cr_used)
