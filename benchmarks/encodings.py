"""The planners' decision vector on the shipped 3-D scenes: the default frame against the
spherical-vector encoding, at each plan file's own budget.

    python benchmarks/encodings.py [--configs plan_3d,plan_terrain,plan_dem] [--trials 20]
        [--algorithms iwoa,pso] [--frames perpendicular,spherical]

For every plan file, frame and algorithm: ``--trials`` trials with the file's population,
steps, waypoints, samples, cost parameters and seed (one compiled call each), and printed:
success (the spline meets every constraint), the median length and cost of the feasible
trials, the median cost of all trials, and the run and compile seconds. A first look at the
encodings on the paper's scenes; the real-map benchmark of many random elevation models is
issue 24's item 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import os

import numpy as np

from jiwoa.experiments.plan import load_plan
from jiwoa.experiments.reproduce import CONFIG_DIR
from jiwoa.uav import planning
from jiwoa.uav.scene import parse_scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--configs", default="plan_3d,plan_terrain,plan_dem")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--algorithms", default="iwoa,pso")
    ap.add_argument("--frames", default="perpendicular,spherical")
    args = ap.parse_args()
    print(f"load: {os.getloadavg()}")
    print("| scene | frame | algorithm | success | median length (feasible) | median cost "
          "(feasible) | median cost (all) | run s | compile s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.configs.split(","):
        study = load_plan(CONFIG_DIR / f"{name}.toml")
        dtype = np.float64 if study.dtype == "float64" else np.float32
        scene = parse_scene(study.scene_raw, dtype=dtype)
        for frame in args.frames.split(","):
            cfg = dataclasses.replace(study.path_config, frame=frame)
            for algo in args.algorithms.split(","):
                r = planning.plan(algo, scene, config=cfg, cost=study.cost_params,
                                  population_size=study.population_size,
                                  num_steps=study.num_steps, num_trials=args.trials,
                                  seed=study.seed, dtype=study.dtype)
                ok = np.asarray(r.success)
                cost = np.asarray(r.terms.cost, dtype=np.float64)
                length = np.asarray(r.terms.length, dtype=np.float64)
                med = (lambda v: f"{np.median(v):.2f}" if v.size else "-")
                print(f"| {name} | {frame} | {algo} | {ok.mean():.0%} | {med(length[ok])} | "
                      f"{med(cost[ok])} | {np.median(cost):.2f} | {r.run_s:.2f} | "
                      f"{r.compile_s:.1f} |", flush=True)


if __name__ == "__main__":
    main()
