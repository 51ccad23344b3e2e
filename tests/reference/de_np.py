"""Plain-NumPy DE/rand/1/bin (Storn & Price 1997), written one target and one coordinate at a time
as the paper describes a generation. Does not import jiwoa.

The random numbers are given (the JAX module's draws), as 32-bit words for the index choices and
uniforms in [0, 1) for the crossover; a word w picks entry floor(w n / 2**32) of a list of n.

Storn & Price (1997): for each target x_i, choose r1, r2, r3 at random, mutually different and
different from i; the mutant is v = x_r1 + F (x_r2 - x_r3); the trial takes coordinate j from v
if randb(j) <= CR or j = rnbr(i) (here: U_ij < CR), else from x_i; the trial replaces x_i in the
next generation if it is not worse. Out-of-box coordinates go halfway between the bound and the
target's coordinate (jiwoa's reading; the paper has no box rule).
"""

from __future__ import annotations

import numpy as np


def from_word(word, n: int) -> int:
    """floor(word * n / 2**32), exactly, with Python integers."""
    return (int(word) * n) >> 32


def pick(word, n: int, excluded) -> int:
    """A member of {0 .. n-1} minus ``excluded``, chosen by ``word`` from the remaining list."""
    remaining = [j for j in range(n) if j not in excluded]
    return remaining[from_word(word, len(remaining))]


def donors(i: int, words, n: int) -> tuple[int, int, int]:
    """r1, r2, r3 mutually different and different from i (one word each)."""
    r1 = pick(words[0], n, {i})
    r2 = pick(words[1], n, {i, r1})
    r3 = pick(words[2], n, {i, r1, r2})
    return r1, r2, r3


def repair(value: float, parent: float, low: float, high: float) -> float:
    """Halfway between the violated bound and the parent's coordinate; else unchanged."""
    if value < low:
        return (low + parent) / 2
    if value > high:
        return (high + parent) / 2
    return value


def value_of(fitness, point) -> float:
    f = float(fitness(point))
    return np.inf if np.isnan(f) else f


def step(x, fx, best_x, best_f, donor_words, j_rand_words, crossover, F, CR, lower, upper,
         fitness):
    """One synchronous generation. ``fitness`` maps one point to a float. Returns a dict with the
    new population (``positions``, ``fitness``), the best-so-far, the ``trials``, their
    ``trial_fitness`` and the number of ``repaired`` coordinates."""
    n, d = x.shape
    trials = np.empty_like(x)
    repaired = 0
    for i in range(n):
        r1, r2, r3 = donors(i, donor_words[i], n)
        j_rand = from_word(j_rand_words[i], d)
        for j in range(d):
            if crossover[i, j] < CR or j == j_rand:
                v = x[r1, j] + F * (x[r2, j] - x[r3, j])
                trials[i, j] = repair(v, x[i, j], lower[j], upper[j])
                repaired += int(trials[i, j] != v)
            else:
                trials[i, j] = x[i, j]
    trial_f = np.array([value_of(fitness, u) for u in trials])
    new_x, new_f = x.copy(), fx.copy()
    for i in range(n):
        if trial_f[i] <= fx[i]:
            new_x[i], new_f[i] = trials[i], trial_f[i]
    best_x, best_f = best_x.copy(), float(best_f)
    for i in range(n):  # the first of equal minima, strictly better than the incumbent
        if trial_f[i] < best_f:
            best_x, best_f = trials[i].copy(), trial_f[i]
    return dict(positions=new_x, fitness=new_f, best_position=best_x, best_fitness=best_f,
                trials=trials, trial_fitness=trial_f, repaired=repaired)
