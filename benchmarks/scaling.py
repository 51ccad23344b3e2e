"""Time per trial and peak memory as the number of trials grows: blocked against one vmap.

    python benchmarks/scaling.py [--trials 5000,50000,500000] [--algorithms iwoa,pso]
                                 [--big 500000] [--repeats 3] [--quick]

Work: F1 (30-D sphere), population 30, 500 steps, float32, ``diagnostics=False`` where the
algorithm has it: the work of RESULTS.md section 1. Each row runs in a subprocess of its own so
that its peak resident memory (``VmHWM``) is its own. A row compiles ahead of time (its compile
seconds are printed apart), then times ``--repeats`` executions (one at 50,000 trials and more)
and reports the median in milliseconds per trial.

Rows per algorithm and trial count:

* ``vmap, full trace``: one ``jit(vmap(run))`` of all trials with every step's info (what
  ``run_trials`` did before blocks);
* ``blocks, full trace``: ``run_trials``' default now, ``lax.map`` over blocks of trials
  (``jiwoa.core.block_trials``) inside the one program;
* ``blocks, curve``: the same with ``trace="curve"`` (no per-step info, which at 500 steps is
  8 kB a trial for IWOA, more than its population).

The largest count (``--big``, default 500,000) runs only ``blocks, curve`` for the first
algorithm: one vmap of it does not fit the target's 4 GB. Targets (issue 16): time per trial
at 50,000 and 500,000 trials within 1.1x of that at 5,000; peak memory at 500,000 under 4 GB.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

CHILD = r'''
import json, sys, time
import jax, numpy as np
import jiwoa
from jiwoa import compilation, core
name, n, mode, repeats = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
spec = jiwoa.algorithms.get(name)
opt = spec.make(30, 500, **({"diagnostics": False} if "diagnostics" in spec.config_fields else {}))
problem, params = core.prepare(opt, jiwoa.problems.get("F1"), None, "float32")
level = compilation.choose_level("auto", "population", core.batch_work(opt, problem, n))
record = "curve" if mode == "blocks-curve" else "full"
block = core.block_trials(opt, problem, n) if mode != "vmap" else 0
padded = -(-n // block) * block if block else n
keys = core.trial_keys(0, padded)
if block:
    compiled, info = core.run_blocks_program.compile(level, opt, block, record, keys, problem,
                                                     params)
else:
    compiled, info = core.run_batch_program.compile(level, opt, keys, problem, params)
times = []
for _ in range(repeats):
    start = time.perf_counter()
    state, trace = jax.block_until_ready(compiled(keys, problem, params))
    times.append(time.perf_counter() - start)
    del trace
peak = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:"))
print("RESULT", json.dumps({"compile_s": info.seconds, "seconds": float(np.median(times)),
                            "block": block, "level": level, "peak_mib": peak / 1024,
                            "median_final": float(np.median(np.asarray(state.best_fitness)))}))
'''


def run_child(name: str, n: int, mode: str, repeats: int) -> dict:
    proc = subprocess.run([sys.executable, "-c", CHILD, name, str(n), mode, str(repeats)],
                          cwd=HERE.parent, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT "):])
    return {"error": proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else
            f"exit {proc.returncode}"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", default="5000,50000")
    ap.add_argument("--big", type=int, default=500_000)
    ap.add_argument("--algorithms", default="iwoa,pso")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    counts = [int(c) for c in args.trials.split(",")]
    big = args.big
    if args.quick:
        counts, big = [2000, 8000], 0
    names = args.algorithms.split(",")
    print("# Scaling in the number of trials: F1 30-D, population 30, 500 steps, float32")
    print()
    print("| algorithm | trials | layout | block | compile s | ms / trial | vs 5k-equivalent "
          "row | peak MiB | median final |")
    print("|---|---|---|---|---|---|---|---|---|")
    base = {}
    plan = [(name, n, mode) for name in names for n in counts
            for mode in ("vmap", "blocks-full", "blocks-curve")]
    if big:
        plan.append((names[0], big, "blocks-curve"))
    for name, n, mode in plan:
        r = run_child(name, n, mode, args.repeats if n < 50_000 else 1)
        if "error" in r:
            print(f"| {name} | {n:,} | {mode} | - | - | failed: {r['error']} | | | |", flush=True)
            continue
        ms = 1e3 * r["seconds"] / n
        base.setdefault((name, mode), ms)
        ratio = ms / base[(name, mode)]
        print(f"| {name} | {n:,} | {mode} | {r['block'] or '-'} | {r['compile_s']:.1f} | "
              f"{ms:.3f} | {ratio:.2f}x | {r['peak_mib']:.0f} | {r['median_final']:.3g} |",
              flush=True)
    print()
    print("ms / trial: median of the timed executions over the trial count (compile apart). "
          "\"vs 5k-equivalent row\": this row's ms / trial over the same layout's at the "
          "smallest count (target <= 1.1x).")


if __name__ == "__main__":
    main()
