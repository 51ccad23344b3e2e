"""Batch layout study: the trial axis leading (today's vmap) against the trial axis minor.

    python benchmarks/layout.py [--trials 5000] [--steps 500] [--algorithms iwoa,pso,...]
                                [--repeats 3]

Work: F1 (30-D sphere), population 30, float32, ``diagnostics=False`` where the algorithm has
it. Two ways to batch the same trials, with the same keys (trial ``i``: ``fold_in(key, i)``,
split for init and steps exactly as :func:`jiwoa.run` does):

* **leading** (``jiwoa.core.run_batch``): ``vmap`` over trials of the ``lax.scan`` of steps;
  every state array is ``[trials, population, dims]``, so XLA's innermost (vectorised) axis is
  the short dims axis (30) and a reduction over the population runs along a middle axis;
* **minor**: the ``lax.scan`` outside, ``vmap(step, in_axes=-1, out_axes=-1)`` inside, so every
  state array is carried as ``[population, dims, trials]`` and the elementwise work and the
  reductions over the population are vectorised along the long trial axis.

For each algorithm: the median seconds of ``--repeats`` executions (compile apart), ms per
trial, the ratio leading / minor (above 1: minor is faster), and whether the two give the same
numbers: "identical", or the first step whose best-so-far differs anywhere and the relative
difference there (a rounding-level difference, from XLA fusing and contracting the update
differently in the two programs, grows over the steps the way any perturbation of a
stochastic search does).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

import jiwoa
from jiwoa import core


def run_minor(optimizer, keys, problem, params):
    """The trials with the trial axis minor; returns (state with trials leading, curve)."""
    split = jax.vmap(jax.random.split)(keys)
    init_keys, steps_keys = split[:, 0], split[:, 1]
    state = jax.vmap(optimizer.init, in_axes=(0, None, None), out_axes=-1)(init_keys, problem,
                                                                           params)
    axes = jax.tree_util.tree_map(lambda a: -1, state)

    def body(state, t):
        step_keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(steps_keys, t)
        state, info = jax.vmap(optimizer.step, in_axes=(0, axes, None, None),
                               out_axes=(axes, 0))(step_keys, state, problem, params)
        return state, info.best_fitness

    initial = state.best_fitness
    state, best = lax.scan(body, state, jnp.arange(optimizer.num_steps, dtype=jnp.int32))
    curve = jnp.concatenate([initial[None], best], axis=0).T
    return jax.tree_util.tree_map(lambda a: jnp.moveaxis(a, -1, 0), state), curve


def run_leading(optimizer, keys, problem, params):
    state, trace = core.run_batch(optimizer, keys, problem, params, "curve")
    return state, trace.curve


def time_layout(fun, args, repeats):
    compiled = jax.jit(fun, static_argnums=0).lower(*args).compile()
    out = jax.block_until_ready(compiled(*args[1:]))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(*args[1:]))
        times.append(time.perf_counter() - start)
    return float(np.median(times)), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5000)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--algorithms", default=",".join(jiwoa.algorithms.names()))
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"# Batch layout: F1 30-D, population 30, {args.steps} steps, {args.trials} trials, "
          "float32")
    print()
    print("| algorithm | leading ms / trial | minor ms / trial | leading / minor | numbers |")
    print("|---|---|---|---|---|")
    for name in args.algorithms.split(","):
        spec = jiwoa.algorithms.get(name)
        options = {"diagnostics": False} if "diagnostics" in spec.config_fields else {}
        opt = spec.make(30, args.steps, **options)
        problem, params = core.prepare(opt, jiwoa.problems.get("F1"), None, "float32")
        keys = core.trial_keys(0, args.trials)
        a_s, (_, a_curve) = time_layout(run_leading, (opt, keys, problem, params), args.repeats)
        b_s, (_, b_curve) = time_layout(run_minor, (opt, keys, problem, params), args.repeats)
        a_curve, b_curve = np.asarray(a_curve), np.asarray(b_curve)
        differs = np.any(a_curve != b_curve, axis=0)
        if not differs.any():
            same = "identical"
        else:
            t = int(np.argmax(differs))
            a64, b64 = a_curve[:, t].astype(np.float64), b_curve[:, t].astype(np.float64)
            rel = np.max(np.abs(a64 - b64)
                         / np.maximum(np.abs(a64), 1e-300))
            same = f"first differ at step {t} (rel {rel:.1e})"
        n = args.trials
        print(f"| {name} | {1e3 * a_s / n:.3f} | {1e3 * b_s / n:.3f} | {a_s / b_s:.2f} | {same} |",
              flush=True)
    print()
    print("Both layouts unblocked (one vmap / one scan of all trials), compile apart.")


if __name__ == "__main__":
    main()
