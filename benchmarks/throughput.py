"""Throughput of batched IWOA and WOA on F1 (30-D sphere), population 30, 500 steps.

    python benchmarks/throughput.py [--trials 1,50,450,4500] [--dtypes float32,float64]
                                    [--repeats 5] [--mealpy-trials 5]

For each algorithm, dtype and number of trials: compile seconds (ahead-of-time, apart from
execution), the median wall time of ``--repeats`` executions, milliseconds per trial and
whale-dimension updates per second (trials x population x dims x steps / seconds). When
mealpy is installed (``pip install -e '.[bench]'``) its ``OriginalWOA`` runs the same work (F1,
30-D, population 30, 500 epochs) in the same process, one trial at a time, and the ratio of its
time per trial to jiwoa's WOA at 450 trials in float32 is printed.

Targets (issue 2): <= 1.5 ms per trial at 450 trials in float32; >= 400x faster than mealpy.
Rows marked "full" record jiwoa's default per-step trace (best, mean fitness, diversity,
step-size statistics for EDBI); rows marked "best" run with ``diagnostics=False`` (best-so-far,
mean fitness, a, gamma), which is all Table 4.2 needs. mealpy records a per-epoch history too.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

import jiwoa
from jiwoa import compilation, core, report

POP, DIMS, STEPS = 30, 30, 500


def time_jiwoa(name: str, num_trials: int, dtype: str, repeats: int, diagnostics: bool = True):
    with jax.enable_x64(dtype == "float64"):
        opt = jiwoa.algorithms.get(name).make(POP, STEPS, diagnostics=diagnostics)
        keys = core.trial_keys(0, num_trials)
        problem, params = core.prepare(opt, jiwoa.problems.get("F1"), None, dtype)
        # the level of jiwoa's default compile="auto" for this batch (jiwoa.compilation)
        level = compilation.choose_level("auto", "population",
                                         core.batch_work(opt, problem, num_trials))
        compiled, info = core.run_batch_program.compile(level, opt, keys, problem, params)
        compile_s = info.seconds
        jax.block_until_ready(compiled(keys, problem, params))  # warm-up
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            state, _ = jax.block_until_ready(compiled(keys, problem, params))
            times.append(time.perf_counter() - start)
        best = float(np.median(np.asarray(state.best_fitness)))
    return compile_s, float(np.median(times)), best


# mealpy's model of each algorithm (module under mealpy., class); same work as jiwoa's F1 runs
MEALPY = {"woa": ("swarm_based.WOA", "OriginalWOA"), "pso": ("swarm_based.PSO", "OriginalPSO"),
          "ga": ("evolutionary_based.GA", "BaseGA"), "abc": ("swarm_based.ABC", "OriginalABC"),
          "aco": ("swarm_based.ACOR", "OriginalACOR")}


def time_mealpy_model(name: str, num_trials: int):
    """mealpy's ``name`` on F1 (30-D, population 30, 500 epochs), one trial at a time:
    ``{"seconds_per_trial", "median_final", "model"}`` (medians), or None without mealpy."""
    try:
        import importlib

        from mealpy import FloatVar
        module, cls = MEALPY[name]
        Model = getattr(importlib.import_module(f"mealpy.{module}"), cls)
    except ImportError:
        return None

    def sphere(x):
        return float(np.sum(x * x))

    problem = {"obj_func": sphere, "bounds": FloatVar(lb=[-100.0] * DIMS, ub=[100.0] * DIMS),
               "minmax": "min", "log_to": None}
    times, finals = [], []
    for seed in range(num_trials):
        model = Model(epoch=STEPS, pop_size=POP)
        start = time.perf_counter()
        best = model.solve(problem, seed=seed)
        times.append(time.perf_counter() - start)
        finals.append(best.target.fitness)
    return {"seconds_per_trial": float(np.median(times)),
            "median_final": float(np.median(finals)), "model": f"mealpy.{module}.{cls}"}


def time_mealpy(num_trials: int):
    res = time_mealpy_model("woa", num_trials)
    return None if res is None else (res["seconds_per_trial"], res["median_final"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", default="1,50,450,4500")
    ap.add_argument("--dtypes", default="float32,float64")
    ap.add_argument("--algorithms", default="iwoa,woa")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--mealpy-trials", type=int, default=5)
    args = ap.parse_args()
    env = report.environment()
    print("jiwoa throughput: F1 (sphere), {} dims, population {}, {} steps".format(DIMS, POP,
                                                                                  STEPS))
    print("  " + ", ".join(f"{k} {v}" for k, v in env.items() if k != "x64"))
    print(f"{'algorithm':9s} {'trace':5s} {'dtype':8s} {'trials':>6s} {'compile s':>9s} "
          f"{'run s':>8s} {'ms/trial':>9s} {'updates/s':>10s} {'median f':>10s}")
    reference = {}
    for dtype in args.dtypes.split(","):
        for name in args.algorithms.split(","):
            for n in (int(v) for v in args.trials.split(",")):
                for diagnostics in (True, False):
                    if not diagnostics and n != 450:
                        continue
                    repeats = args.repeats if n <= 450 else max(2, args.repeats // 2)
                    compile_s, run_s, best = time_jiwoa(name, n, dtype, repeats, diagnostics)
                    ms = 1e3 * run_s / n
                    rate = n * POP * DIMS * STEPS / run_s
                    trace = "full" if diagnostics else "best"
                    print(f"{name:9s} {trace:5s} {dtype:8s} {n:6d} {compile_s:9.2f} {run_s:8.3f} "
                          f"{ms:9.3f} {rate:10.3g} {best:10.3g}", flush=True)
                    if dtype == "float32" and n == 450:
                        reference[(name, trace)] = ms
                        if diagnostics:
                            print(f"  target <= 1.5 ms/trial at 450 trials, float32: "
                                  f"{'met' if ms <= 1.5 else 'NOT met'} ({ms:.3f})")
    mealpy = time_mealpy(args.mealpy_trials) if args.mealpy_trials > 0 else None
    if mealpy is None:
        print("mealpy not installed (pip install -e '.[bench]'): no comparison")
        return
    seconds, final = mealpy
    print(f"mealpy OriginalWOA, float64 NumPy, one trial at a time: {1e3 * seconds:.1f} ms/trial "
          f"(median of {args.mealpy_trials}; median f {final:.3g})")
    for trace in ("full", "best"):
        if ("woa", trace) in reference:
            ratio = 1e3 * seconds / reference[("woa", trace)]
            print(f"ratio mealpy / jiwoa WOA ({trace} trace, 450 trials, float32): {ratio:.0f}x  "
                  f"(target >= 400x: {'met' if ratio >= 400 else 'NOT met'})")


if __name__ == "__main__":
    main()
