"""One trial of a big population: a vmap of one trial against the plain (unbatched) run.

    python benchmarks/big_population.py [--algorithms iwoa,pso] [--steps 200] [--repeats 5]
                                        [--shapes 1000x1000,4096x100,65536x10]

Work: the sphere on [-100, 100]^D, one trial, float32, ``diagnostics=False`` where the
algorithm has it, ``--steps`` steps, for each ``POPULATIONxDIMS`` shape. Two programs of the
same trial (key ``fold_in(key(0), 0)``):

* ``vmap(1)``: ``jiwoa.core.run_batch`` of one trial, a leading trial axis of size 1 (what
  ``run_trials`` compiled for ``num_trials=1`` before it learned to pick);
* ``plain``: ``jiwoa.core.run`` of the one trial, no trial axis at all;

and ``run_trials(num_trials=1)`` (the ``vmap(1)`` program, with its host-side work). Median
seconds of ``--repeats`` executions (compile apart), ns per particle-dimension update, and
whether the numbers agree. ``run_trials`` keeps the trial axis for one trial: the plain program
rounds some fitness values differently (an ulp: XLA fuses the unbatched step otherwise), and a
trial's numbers must not depend on how many trials run beside it.
Targets (issue 16): PSO and IWOA at 4,096 x 100-D, 200 steps, <= 0.08 s.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import jiwoa
from jiwoa import core


def sphere(x):
    return jnp.sum(x * x)


def timed(compiled, args, repeats):
    out = jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - start)
    return float(np.median(times)), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algorithms", default="iwoa,pso")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--shapes", default="1000x1000,4096x100,65536x10")
    args = ap.parse_args()
    print(f"# One big population: sphere, {args.steps} steps, one trial, float32")
    print()
    print("| algorithm | population x dims | vmap(1) s | plain s | run_trials s | "
          "ns / particle-dim (run_trials) | same numbers |")
    print("|---|---|---|---|---|---|---|")
    for shape in args.shapes.split(","):
        pop, dims = (int(v) for v in shape.split("x"))
        box = jiwoa.Problem(sphere, np.full(dims, -100.0), np.full(dims, 100.0), name="sphere")
        for name in args.algorithms.split(","):
            spec = jiwoa.algorithms.get(name)
            options = {"diagnostics": False} if "diagnostics" in spec.config_fields else {}
            opt = spec.make(pop, args.steps, **options)
            problem, params = core.prepare(opt, box, None, "float32")
            keys = core.trial_keys(0, 1)
            batched = jax.jit(core.run_batch, static_argnums=0).lower(
                opt, keys, problem, params).compile()
            plain = jax.jit(core.run, static_argnums=0).lower(
                opt, keys[0], problem, params).compile()
            a_s, (a_state, _) = timed(batched, (keys, problem, params), args.repeats)
            b_s, (b_state, _) = timed(plain, (keys[0], problem, params), args.repeats)
            jax.block_until_ready(core.run_trials(opt, 0, box, num_trials=1, dtype="float32"))
            times = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                c_state, _ = jax.block_until_ready(core.run_trials(opt, 0, box, num_trials=1,
                                                                   dtype="float32"))
                times.append(time.perf_counter() - start)
            c_s = float(np.median(times))
            same = (np.array_equal(np.asarray(a_state.best_fitness)[0],
                                   np.asarray(b_state.best_fitness))
                    and np.array_equal(np.asarray(c_state.best_fitness),
                                       np.asarray(a_state.best_fitness)))
            rel = abs(float(np.asarray(a_state.best_fitness)[0]) -
                      float(np.asarray(b_state.best_fitness))) / max(
                abs(float(np.asarray(a_state.best_fitness)[0])), 1e-300)
            ns = 1e9 * c_s / (pop * dims * args.steps)
            print(f"| {name} | {pop:,} x {dims} | {a_s:.3f} | {b_s:.3f} | {c_s:.3f} | {ns:.2f} | "
                  f"{'identical' if same else f'to rounding (best rel {rel:.1e})'} |",
                  flush=True)
    print()
    print("run_trials includes its host-side work (key, validation, dispatch), which the two "
          "compiled rows do not.")


if __name__ == "__main__":
    main()
