"""Blocked batches: run_trials over blocks of trials gives the unblocked numbers bit for bit."""

import jax
import numpy as np
import pytest

import jiwoa
from jiwoa import core

PROBLEM = jiwoa.problems.get("F9")


@pytest.mark.parametrize("name", ["iwoa", "pso", "abc", "lattice"])
def test_blocks_give_the_unblocked_numbers(name):
    opt = jiwoa.algorithms.get(name).make(population_size=6, num_steps=8)
    whole = core.run_trials(opt, 3, PROBLEM, num_trials=10, block=0, compile="fast")
    for block in (5, 4):          # 4: padded to 12 trials, the two extra ones dropped
        parts = core.run_trials(opt, 3, PROBLEM, num_trials=10, block=block, compile="fast")
        for a, b in zip(jax.tree_util.tree_leaves(whole), jax.tree_util.tree_leaves(parts)):
            assert a.shape == b.shape and a.shape[0] == 10
            np.testing.assert_array_equal(a, b)


def test_block_size_follows_the_shapes():
    f1 = jiwoa.problems.get("F1").with_dtype(np.float32)           # 30-D
    opt = jiwoa.algorithms.get("iwoa").make(population_size=30, num_steps=5)
    per_trial = 30 * 30 * 4
    target = core.BLOCK_BYTES // per_trial                           # 582 trials
    assert core.block_trials(opt, f1, 500) == 0                      # under two blocks
    assert core.block_trials(opt, f1, 5000) == 625 and 5000 % 625 == 0   # a divisor near 582
    assert core.block_trials(opt, f1, 500_000) == 625
    prime = 1_000_003
    assert core.block_trials(opt, f1, prime) == target                # no divisor: padded
    big = jiwoa.algorithms.get("pso").make(population_size=4096, num_steps=5)
    wide = jiwoa.Problem(f1.fitness, np.full(100, -100.0), np.full(100, 100.0)).with_dtype(
        np.float32)
    assert core.block_trials(big, wide, 1) == 0                       # one big population
    # MIN_BLOCK trials (128), or the divisor of 1000 nearest to it (125)
    assert core.block_trials(big, wide, 1000) == 125


@pytest.mark.parametrize("bad", [-1, 2.5, "big", True])
def test_bad_block_is_named(bad):
    opt = jiwoa.algorithms.get("woa").make(population_size=4, num_steps=2)
    with pytest.raises(ValueError, match="block must be"):
        core.run_trials(opt, 0, PROBLEM, num_trials=2, block=bad)


def test_curve_only_trace_keeps_the_curve():
    opt = jiwoa.algorithms.get("iwoa").make(population_size=6, num_steps=8)
    full = core.run_trials(opt, 3, PROBLEM, num_trials=10, block=0, compile="fast")
    for block in (0, 5):
        state, trace = core.run_trials(opt, 3, PROBLEM, num_trials=10, block=block,
                                       trace="curve", compile="fast")
        assert trace.info is None
        np.testing.assert_array_equal(trace.curve, full[1].curve)
        np.testing.assert_array_equal(state.best_position, full[0].best_position)
    with pytest.raises(ValueError, match="trace must be"):
        core.run_trials(opt, 3, PROBLEM, num_trials=2, trace="none")
