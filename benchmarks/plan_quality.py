"""Plan quality on held-out random 2-D scenes, with and without gradient refinement; with
``--mode dem``, on random rough elevation models (``benchmarks/plan_quality_dem.py``: every
planner, both encodings, budgets of 10k, 30k and 100k evaluations).

    python benchmarks/plan_quality.py [--scenes 7] [--trials 30] [--algorithm iwoa]
                                      [--steps 200] [--population 50] [--reference-steps 1000]
                                      [--method lbfgs] [--refine-steps 30] [--top-k 1]

Random 2-D scenes (100 x 100, start (5, 5), goal (95, 95), safety radius 1, circles of radius
4-10) in three obstacle densities (6, 12 and 20 circles), ``--scenes`` seeds per density. For
every scene the planner runs ``--trials`` trials, once as it is and once with
``refine=RefineConfig(method, steps, top_k)`` (the same seeds, so the refined run polishes exactly the paths of
the plain one; L-BFGS on the same cost inside the same compiled program). Printed per density
and overall:

* success: the fraction of trials whose spline meets every constraint;
* length / optimum: each feasible trial's length over the exact shortest path around the
  circles inflated by the safety radius (jiwoa.uav.optimum's tangent visibility graph), the
  median and the 90th percentile over every feasible trial of the density;
* cost / reference: each trial's cost over the best cost found for that scene by a long
  reference run (the same planner, ``--reference-steps`` steps, 100 whales, 10 trials, refined)
  and by every trial of both runs: the threat term moves the cost optimum away from the
  shortest path, so the length ratio alone cannot say how near the cost optimum a plan is;
* seconds per plan (run time of the compiled batch / trials; compilation apart, one compile
  per configuration: every scene has the same obstacle capacity) and the time refinement adds,
  finally measured apart: ``--repeats`` alternating runs of the plain and the refined batch on
  one scene, medians (the machine is shared: the per-scene times above are single runs).

Targets (issue 14): refined median length ratio <= 1.03, success >= 99%, at most +30% time.
"""

import argparse
import time

import numpy as np

from jiwoa.uav import optimum, planning
from jiwoa.uav.path import CostParams, PathConfig
from jiwoa.uav.refine import RefineConfig
from jiwoa.uav.scene import SceneError, parse_scene

DENSITIES = (6, 12, 20)
CONFIG = PathConfig(num_waypoints=8, num_samples=128)
COST = CostParams()


def scene_raw(count: int, seed: int) -> dict:
    return {"kind": "2d", "name": f"random {count} circles, seed {seed}",
            "lower": [0.0, 0.0], "upper": [100.0, 100.0], "start": [5.0, 5.0],
            "goal": [95.0, 95.0], "safety_radius": 1.0, "capacity": {"cylinders": max(DENSITIES)},
            "random": {"count": count, "radius": [4.0, 10.0], "seed": seed}}


def exact_length(scene) -> float:
    cyl = np.asarray(scene.cylinders, dtype=np.float64)[np.asarray(scene.cylinder_mask)]
    opt = optimum.shortest_path_circles(cyl[:, :2], cyl[:, 4] + float(scene.safety_radius),
                                        np.asarray(scene.start)[:2], np.asarray(scene.goal)[:2],
                                        np.asarray(scene.lower)[:2], np.asarray(scene.upper)[:2])
    return opt.length if opt.found else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=7, help="seeds per density")
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--algorithm", default="iwoa")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--population", type=int, default=50)
    ap.add_argument("--reference-steps", type=int, default=1000)
    ap.add_argument("--method", default=RefineConfig().method, help="ladder, lbfgs or adam")
    ap.add_argument("--refine-steps", type=int, default=RefineConfig().steps)
    ap.add_argument("--top-k", type=int, default=RefineConfig().top_k)
    ap.add_argument("--restarts", type=int, default=RefineConfig().restarts)
    ap.add_argument("--restart-scale", type=float, default=RefineConfig().restart_scale)
    ap.add_argument("--densities", default=",".join(map(str, DENSITIES)),
                    help="comma-separated circle counts (default 6,12,20)")
    ap.add_argument("--save", help="write the per-trial figures to this .npz")
    ap.add_argument("--summary", nargs="+", metavar="NPZ",
                    help="print the table of earlier --save files (one per density) and stop")
    ap.add_argument("--repeats", type=int, default=5,
                    help="interleaved timing runs of plain and refined on one scene")
    ap.add_argument("--timing-scene", default="12:0", metavar="CIRCLES:SEED",
                    help="the scene of the interleaved timing (default 12:0)")
    ap.add_argument("--timing-only", action="store_true",
                    help="run the interleaved timing alone (no scenes)")
    ap.add_argument("--mode", choices=("2d", "dem"), default="2d")
    ap.add_argument("--budgets", default="10000,30000,100000", help="dem mode: evaluations")
    ap.add_argument("--frames", default="perpendicular,spherical", help="dem mode")
    ap.add_argument("--algorithms", default="iwoa,pso,woa,iabc,iga", help="dem mode")
    ap.add_argument("--full", default="iwoa,pso",
                    help="dem mode: planners run at every budget (the others: the first)")
    args = ap.parse_args()
    if args.mode == "dem":
        import plan_quality_dem
        if args.scenes == 7:       # the 2-D default; the DEM mode's is 20
            args.scenes = 20
        if args.trials == 30:
            args.trials = 1
        plan_quality_dem.run(args)
        return
    if args.summary:
        rows = {}
        for path in args.summary:
            with np.load(path, allow_pickle=False) as z:
                for count in z["counts"]:
                    rows[int(count)] = {k: list(z[f"{count}_{k}"]) for k in _KEYS}
        _table(rows, {})
        return
    refine = RefineConfig(method=args.method, steps=args.refine_steps, top_k=args.top_k,
                          restarts=args.restarts, restart_scale=args.restart_scale)
    print(f"{args.algorithm}, {args.trials} trials x {args.steps} steps x {args.population}, "
          f"refine = {refine}")
    rows = {}
    compile_s = {}
    for count in ([] if args.timing_only else (int(c) for c in args.densities.split(","))):
        acc = {k: [] for k in _KEYS}
        for seed in range(args.scenes):
            try:
                scene = parse_scene(scene_raw(count, seed))
            except SceneError as err:              # a start or goal inside a circle: skip, say
                print(f"  density {count} seed {seed}: skipped ({err})")
                continue
            opt_len = exact_length(scene)
            common = dict(config=CONFIG, cost=COST, population_size=args.population,
                          num_steps=args.steps, num_trials=args.trials, seed=seed)
            plain = planning.plan(args.algorithm, scene, **common)
            polished = planning.plan(args.algorithm, scene, refine=refine, **common)
            ref = planning.plan(args.algorithm, scene, config=CONFIG, cost=COST,
                                population_size=100, num_steps=args.reference_steps,
                                num_trials=10, seed=1000 + seed, refine=refine)
            best = np.inf
            for r in (plain, polished, ref):
                ok = r.success
                if ok.any():
                    best = min(best, float(np.min(np.asarray(r.terms.cost)[ok])))
            for tag, r in (("0", plain), ("1", polished)):
                ok = r.success
                acc["succ" + tag].append(ok)
                acc["ratio" + tag].extend(np.asarray(r.terms.length)[ok] / opt_len)
                acc["cost" + tag].extend(np.asarray(r.terms.cost)[ok] / best)
                acc["t" + tag].append(r.seconds_per_plan)
                compile_s[tag] = max(compile_s.get(tag, 0.0), r.compile_s)
            acc["kept"].append(polished.refined)
            print(f"  density {count:2d} seed {seed}: optimum {opt_len:7.2f}; success "
                  f"{plain.success.mean():.0%} -> {polished.success.mean():.0%}; median ratio "
                  f"{np.median(np.asarray(plain.terms.length)[plain.success] / opt_len):.4f} -> "
                  f"{np.median(np.asarray(polished.terms.length)[polished.success] / opt_len):.4f}"
                  f"; s/plan {plain.seconds_per_plan * 1e3:.1f} -> "
                  f"{polished.seconds_per_plan * 1e3:.1f} ms", flush=True)
        rows[count] = acc
    if args.save:
        np.savez(args.save, counts=np.asarray(list(rows)), **{
            f"{c}_{k}": np.asarray([np.asarray(v).ravel() for v in acc[k]] if k in _STACKED
                                   else acc[k]).reshape(-1 if k not in _STACKED else
                                                        (len(acc[k]), -1))
            for c, acc in rows.items() for k in _KEYS})
    if rows:
        _table(rows, compile_s)
    # the time refinement adds, measured apart: plain and refined alternately on one scene
    if args.repeats < 1:
        return
    t_count, t_seed = (int(v) for v in args.timing_scene.split(":"))
    scene = parse_scene(scene_raw(t_count, t_seed))
    common = dict(config=CONFIG, cost=COST, population_size=args.population,
                  num_steps=args.steps, num_trials=args.trials, seed=t_seed)
    runs = {"plain": [], "refined": []}
    for _ in range(args.repeats):
        runs["plain"].append(planning.plan(args.algorithm, scene, **common).run_s)
        runs["refined"].append(planning.plan(args.algorithm, scene, refine=refine,
                                             **common).run_s)
    t0, t1 = np.median(runs["plain"]), np.median(runs["refined"])
    print(f"interleaved timing ({args.repeats} runs each, {t_count} circles, seed {t_seed}, "
          f"{args.trials} trials): plain {t0:.3f} s, refined {t1:.3f} s per batch "
          f"(median), refinement adds {t1 / t0 - 1:+.1%} (target <= +30%)")


_KEYS = ("succ0", "succ1", "ratio0", "ratio1", "cost0", "cost1", "t0", "t1", "kept")
_STACKED = ("succ0", "succ1", "kept")   # one [trials] row per scene


def _table(rows, compile_s):
    print()
    print("| circles | success | median length / optimum | p90 | median cost / reference "
          "| ms per plan | refined kept |")
    print("|---|---|---|---|---|---|---|")
    every = {k: [] for k in _KEYS}
    for count, acc in list(rows.items()) + [("all", None)]:
        if acc is None:
            acc = every
        else:
            for k in every:
                every[k].extend(acc[k])
        s0, s1 = np.concatenate(acc["succ0"]), np.concatenate(acc["succ1"])
        r0, r1 = np.asarray(acc["ratio0"]), np.asarray(acc["ratio1"])
        c0, c1 = np.asarray(acc["cost0"]), np.asarray(acc["cost1"])
        t0, t1 = np.median(acc["t0"]), np.median(acc["t1"])
        kept = np.concatenate(acc["kept"]).mean()
        print(f"| {count} | {s0.mean():.1%} -> {s1.mean():.1%} | {np.median(r0):.4f} -> "
              f"{np.median(r1):.4f} | {np.percentile(r0, 90):.4f} -> {np.percentile(r1, 90):.4f}"
              f" | {np.median(c0):.4f} -> {np.median(c1):.4f} | {t0 * 1e3:.1f} -> {t1 * 1e3:.1f}"
              f" ({(t1 / t0 - 1):+.0%}) | {kept:.0%} |")
    if compile_s:
        print(f"\ncompile seconds (largest of the scenes): plain {compile_s.get('0', 0):.1f}, "
              f"refined {compile_s.get('1', 0):.1f}")


if __name__ == "__main__":
    t = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - t:.0f} s")
