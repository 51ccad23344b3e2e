"""Old vs new GA / IGA / ABC / IABC step: microseconds per step of both, side by side.

    python benchmarks/ga_abc_steps.py [--quick] [--algorithms ga,iga,abc,iabc]
                                      [--regime a|b|both] [--rounds 5]

What it measures. The "new" step is the algorithm's ``step`` as the library has it now; the
"old" step is the same ``step`` traced while ``jiwoa.ops.genetic.elitism`` is swapped for its
formulation before the speed rewrite (``tests/reference/genetic_bees_before.py``, which the
tests also use to check that both give the same bits). The bee colony's rewrites did not
survive the bit-for-bit rule, so the ABC and IABC rows time the same code twice and show how
much two timings of one program differ on this machine. Both are compiled in this process as a
``jax.jit`` of a ``lax.scan`` of K = 10 steps of the step vmapped over trials (compile time
excluded), from the same state (init plus one real step), on F1's sphere in float32:

* regime A: 5,000 trials x population 30 x 30-D (F1);
* regime B: 1 trial x population 4,096 x 100-D (the sphere on [-100, 100]^100).

``--quick``: A at 200 trials, B at 512 x 20-D. Rounds are interleaved (old, new, old, new,
... so that a drift of the machine's load hits both alike); the table gives the median over
the rounds of wall time / K, the ratio new / old (below 1: the new step is faster), whether
the two programs' outputs (K steps' states and infos) are equal bit for bit, and the
``uptime`` load before and after.

"Same result" here is one compiled program each; the tests also pin digests of whole seeded
runs (``run_trials``: init and steps in one program, few trials, XLA's "fast" level), a
stricter check: rewrites of the code that produces the evaluated points (the bee colony's
one-coordinate move, SBX without the interleaving concatenate) kept the positions bit for bit
but changed the last bit of fitness values there, because XLA fuses the objective's sum into
that code and vectorises the fused reduction differently.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jiwoa  # noqa: E402
from jiwoa.ops import genetic  # noqa: E402
from tests.reference import genetic_bees_before as before  # noqa: E402
from step_profile import patched, step_loop, stepped_state  # noqa: E402 (benchmarks/, the script's folder)

# what the old step is traced with: (module, attribute, the old formulation)
OLD = ((genetic, "elitism", before.elitism),)


def time_pair(name, trials, pop, dims, K, rounds):
    """Median seconds per step of the old and the new step, and whether their results agree."""
    opt = jiwoa.algorithms.get(name).make(pop, 500)
    problem, params, step_keys, state = stepped_state(opt, trials, dims)
    with patched(OLD):
        old = step_loop(opt, K).lower(step_keys, state, problem, params).compile()
    new = step_loop(opt, K).lower(step_keys, state, problem, params).compile()
    outs = [jax.block_until_ready(f(step_keys, state, problem, params)) for f in (old, new)]
    same = all(np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
               for a, b in zip(jax.tree_util.tree_leaves(outs[0]),
                               jax.tree_util.tree_leaves(outs[1])))
    times = {"old": [], "new": []}
    for _ in range(rounds):
        for label, f in (("old", old), ("new", new)):
            t = time.perf_counter()
            jax.block_until_ready(f(step_keys, state, problem, params))
            times[label].append((time.perf_counter() - t) / K)
    return float(np.median(times["old"])), float(np.median(times["new"])), same


def uptime():
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--algorithms", default="ga,iga,abc,iabc")
    ap.add_argument("--regime", choices=("a", "b", "both"), default="both")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    regimes = {"a": (200, 30, 30) if args.quick else (5000, 30, 30),
               "b": (1, 512, 20) if args.quick else (1, 4096, 100)}
    print(f"ga_abc_steps: jax {jax.__version__}, {platform.platform()}, "
          f"{jax.devices()[0].platform}, float32; uptime: {uptime()}")
    names = [n.strip() for n in args.algorithms.split(",") if n.strip()]
    for reg in ("ab" if args.regime == "both" else args.regime):
        trials, pop, dims = regimes[reg]
        print(f"\n## Regime {reg.upper()}: {trials} trial(s) x population {pop} x {dims}-D, "
              f"K = 10 steps per call, median of {args.rounds} interleaved rounds\n")
        print("| algorithm | old us / step | new us / step | new / old | same result |")
        print("|---|---|---|---|---|")
        for name in names:
            t_old, t_new, same = time_pair(name, trials, pop, dims, 10, args.rounds)
            print(f"| {jiwoa.algorithms.label(name)} | {t_old * 1e6:,.0f} | {t_new * 1e6:,.0f} "
                  f"| {t_new / t_old:.2f} | {'yes' if same else 'NO'} |", flush=True)
    print(f"\nuptime at the end: {uptime()}")


if __name__ == "__main__":
    main()
