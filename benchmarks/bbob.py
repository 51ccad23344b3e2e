"""The BBOB yardstick: jiwoa's algorithms on COCO's 24 noiseless functions (jiwoa.problems.bbob),
beside the field's reference tools run as a new user would run them, in one process.

    python benchmarks/bbob.py [--dim 5] [--instances 1-5] [--budget 2000]
                              [--algorithms cmaes,iwoa,woa,pso,ga] [--peers cmaes,scipy-de]
                              [--functions 1-24]

Every solver runs once per (function, instance) (COCO's convention: instances are the repeats),
on the box [-5, 5]^D, for ``--budget`` x D evaluations, float64. Reported per solver: the
fraction of runs that reached f - f_opt <= 1e-2 (the issue's measure), the same at 1e-8, the
fraction of (function, instance, target) pairs reached over COCO's 51 targets 10^2 .. 10^-8
(the end point of a runtime ECDF), and the wall time of the whole solver (jiwoa: compilation
included and apart; peers: their Python loops and cocoex's evaluations).

* jiwoa: the BBOB study's program (``jiwoa.experiments.bbob_study``, what ``jiwoa bench
  configs/bbob.toml`` runs) for each algorithm at its defaults: every function and instance of
  the dimension in ONE compiled program, the instance as data; the population is the
  algorithm's own rule (CMA-ES 4 + floor(3 ln D), the others 30) and the steps the most the
  budget allows (the initial population counts).
* ``cmaes``: the ``cmaes`` package (its own defaults, lambda = 4 + floor(3 ln D), sigma0 = 2),
  evaluating cocoex's problem one point at a time, restarted with a new uniform mean whenever
  its ``should_stop()`` says so, until the budget is spent (plain restarts, the same lambda:
  what jiwoa's CMA-ES does).
* ``scipy-de``: ``scipy.optimize.differential_evolution`` (its defaults: best1bin, popsize
  15 x D, no polishing) with ``tol=0`` (its default relative tolerance 0.01 on the spread of
  the population's values ends runs at errors of order 1 on BBOB, whose f_opt reach +-1000)
  and ``maxiter`` set so that the budget bounds its evaluations, on cocoex's problem.

Targets: jiwoa CMA-ES's fraction at 1e-2 >= the cmaes package's, jiwoa's SHADE (the adaptive
DE) >= SciPy's DE; the whole 5-D study (24 functions x 15 instances, every algorithm) <= 3 min
cold (timed with ``jiwoa bench``, see RESULTS.md); >= 50x faster per run than the cocoex +
cmaes loop.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

from jiwoa import algorithms  # noqa: E402
from jiwoa.experiments.bbob_config import BbobConfig  # noqa: E402
from jiwoa.experiments.bbob_study import sign_test, suite_job  # noqa: E402
from jiwoa.experiments.study import Arm  # noqa: E402
from jiwoa.problems import bbob  # noqa: E402

TARGETS = 10.0 ** np.linspace(2, -8, 51)       # COCO's 51 targets, f - f_opt


def _ids(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


def run_jiwoa(name, fids, iids, dim, budget_per_dim):
    """jiwoa's BBOB study program for one algorithm at its defaults (jiwoa.experiments.
    bbob_study: every function and instance in ONE compiled program): final gaps per
    (function, instance), the wall seconds (compile included) and the compile seconds."""
    arm = Arm(name, algorithms.canonical(name), {})
    config = BbobConfig(name="bench", arms=(arm,), dims=(dim,), functions=tuple(fids),
                        instances=tuple(iids), budget=budget_per_dim, dtype="float64")
    t0 = time.perf_counter()
    result = suite_job(config, arm, dim).run()
    seconds = time.perf_counter() - t0
    gaps = {(f, i): result.final_error[a, b, 0] for a, f in enumerate(fids)
            for b, i in enumerate(iids)}
    return gaps, seconds, result.compile_s


def run_package_cmaes(fids, iids, dim, budget):
    import cmaes
    import cocoex
    suite = cocoex.Suite("bbob", f"instances: {','.join(map(str, iids))}",
                         f"dimensions: {dim} function_indices: {','.join(map(str, fids))}")
    gaps = {}
    t0 = time.perf_counter()
    for prob in suite:
        f, i = prob.id_function, prob.id_instance
        rng = np.random.default_rng(1000 * f + i)
        used, best, evals, curve = 0, np.inf, [], []
        while used < budget:
            es = cmaes.CMA(mean=rng.uniform(-4, 4, dim), sigma=2.0,
                           bounds=np.array([[-5.0, 5.0]] * dim), seed=int(rng.integers(2**31)))
            while used < budget and not es.should_stop():
                told = []
                for _ in range(es.population_size):
                    x = es.ask()
                    v = prob(x)
                    used += 1
                    best = min(best, v)
                    told.append((x, v))
                es.tell(told)
                evals.append(used)
                curve.append(best)
        gaps[f, i] = best - _f_opt(f, i, dim)
        prob.free()
    return gaps, time.perf_counter() - t0


def run_scipy_de(fids, iids, dim, budget):
    import cocoex
    from scipy.optimize import differential_evolution
    suite = cocoex.Suite("bbob", f"instances: {','.join(map(str, iids))}",
                         f"dimensions: {dim} function_indices: {','.join(map(str, fids))}")
    gaps = {}
    t0 = time.perf_counter()
    popsize = 15
    n_pop = popsize * dim
    maxiter = max(budget // n_pop - 1, 1)
    for prob in suite:
        f, i = prob.id_function, prob.id_instance
        seen = []

        def fun(x):
            v = prob(x)
            seen.append(v)
            return v

        differential_evolution(fun, [(-5.0, 5.0)] * dim, maxiter=maxiter, popsize=popsize,
                               polish=False, seed=1000 * f + i, tol=0.0)
        gaps[f, i] = np.min(seen[:budget]) - _f_opt(f, i, dim)
        prob.free()
    return gaps, time.perf_counter() - t0


def _f_opt(f, i, dim):
    return float(bbob.instance(f, i, dim).f_opt)


def summary(gaps):
    """(fraction of runs at 1e-2, at 1e-8, fraction of (run, target) pairs reached by the end)."""
    best = np.array(list(gaps.values()), dtype=np.float64)
    return (float(np.mean(best <= 1e-2)), float(np.mean(best <= 1e-8)),
            float(np.mean(best[:, None] <= TARGETS[None, :])))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dim", type=int, default=5)
    ap.add_argument("--instances", default="1-5")
    ap.add_argument("--functions", default="1-24")
    ap.add_argument("--budget", type=int, default=2000, help="evaluations per dimension")
    ap.add_argument("--algorithms", default="cmaes,shade,de,iwoa,woa,pso,ga")
    ap.add_argument("--peers", default="cmaes,scipy-de")
    args = ap.parse_args()
    fids, iids, dim = _ids(args.functions), _ids(args.instances), args.dim
    budget = args.budget * dim
    print(f"BBOB, D = {dim}, functions {args.functions}, instances {args.instances}, budget "
          f"{args.budget} x D = {budget} evaluations, float64")
    print("| solver | runs at 1e-2 | runs at 1e-8 | (run, target) pairs | seconds | compile s |")
    print("|---|---|---|---|---|---|")
    rows = []
    for name in [a for a in args.algorithms.split(",") if a]:
        gaps, sec, comp = run_jiwoa(name, fids, iids, dim, args.budget)
        rows.append((f"jiwoa {name}", gaps, sec, comp))
        a, b, c = summary(gaps)
        print(f"| jiwoa {name} | {a:.2f} | {b:.2f} | {c:.2f} | {sec:.1f} | {comp:.1f} |",
              flush=True)
    for peer in [p for p in args.peers.split(",") if p]:
        runner = {"cmaes": run_package_cmaes, "scipy-de": run_scipy_de}[peer]
        gaps, sec = runner(fids, iids, dim, budget)
        a, b, c = summary(gaps)
        print(f"| {peer} (cocoex) | {a:.2f} | {b:.2f} | {c:.2f} | {sec:.1f} | - |", flush=True)
        rows.append((peer, gaps, sec, 0.0))
    runs = len(fids) * len(iids)
    print("\nms per run (jiwoa: compile included, then without): " + ", ".join(
        f"{r[0]} {1e3 * r[2] / runs:.1f}" + (f" / {1e3 * (r[2] - r[3]) / runs:.2f}"
                                             if r[3] else "") for r in rows))
    finals = {r[0]: r[1] for r in rows}
    for mine, peer in (("jiwoa cmaes", "cmaes"), ("jiwoa shade", "scipy-de"),
                       ("jiwoa de", "scipy-de")):
        if mine in finals and peer in finals:
            keys = sorted(finals[mine])
            a = np.array([finals[mine][k] for k in keys])
            b = np.array([finals[peer][k] for k in keys])
            wins, losses, p = sign_test(a, b)
            print(f"{mine} vs {peer}: lower final error in {wins} runs, higher in {losses} "
                  f"(ties {len(keys) - wins - losses}), sign test p = {p:.2g}")
    per = {r[0]: r[2] / runs for r in rows}
    if "cmaes" in per and "jiwoa cmaes" in per:
        print(f"cocoex + cmaes per run / jiwoa cmaes per run: {per['cmaes'] / per['jiwoa cmaes']:.0f}x"
              " (compile included)")


if __name__ == "__main__":
    t = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - t:.0f} s")
