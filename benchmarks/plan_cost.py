"""What the path cost costs: the jitted, vmapped cost of a [50, 16] population (IWOA's
population on a shipped 3-D scene: 8 waypoints x 2 perpendicular offsets, 128 samples), per
shipped 3-D scene, and on plan_terrain with and without its terrain term.

    python benchmarks/plan_cost.py [--repeats 15] [--calls 20] [--population 50]

The terrain term (the certified clearance to the ground: heights at the samples, slope bounds
over the segments and within reach, :func:`jiwoa.uav.path.terrain_clearance`) is switched off
by the scene's ``has_terrain`` flag, which is data: the same compiled program, the ground branch
of its ``lax.cond`` not taken (the spheres and the rest of the cost unchanged; run with
``PYTHONPATH`` at an older tree, where the flag is static, it is a second program). The variants
run interleaved, ``--calls`` calls per sample; the machine is shared, so the median of
``--repeats`` samples of process CPU time (all threads) and of wall time per call are printed.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa.experiments.plan import load_plan
from jiwoa.uav.path import path_problem
from jiwoa.uav.scene import parse_scene

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--calls", type=int, default=20)
    ap.add_argument("--population", type=int, default=50)
    args = ap.parse_args()
    cost = jax.jit(lambda X, p: p.evaluate(X))
    cases = []
    for name in ("plan_3d", "plan_terrain", "plan_warehouse"):
        study = load_plan(CONFIGS / f"{name}.toml")
        problem = path_problem(parse_scene(study.scene_raw), study.path_config,
                               study.cost_params)
        lo, hi = np.asarray(problem.lower), np.asarray(problem.upper)
        X = jnp.asarray(np.random.default_rng(0).uniform(lo, hi, (args.population, lo.size)),
                        jnp.float32)
        cases.append((name, X, problem))
        if name == "plan_terrain":
            scene = problem.data.scene   # (a tree before the flag was data: static False)
            data_flag = "agl" in {f.name for f in dataclasses.fields(scene)}
            flat = dataclasses.replace(scene, has_terrain=jnp.asarray(False) if data_flag
                                       else False)
            cases.append((name + " without the terrain term", X, dataclasses.replace(
                problem, data=problem.data._replace(scene=flat))))
    for label, X, problem in cases:           # compile (one program for all) and warm up
        jax.block_until_ready(cost(X, problem))
    cpu = {c[0]: [] for c in cases}
    wall = {c[0]: [] for c in cases}
    for _ in range(args.repeats):
        for label, X, problem in cases:
            c0, t0 = time.process_time(), time.perf_counter()
            for _ in range(args.calls):
                jax.block_until_ready(cost(X, problem))
            cpu[label].append((time.process_time() - c0) / args.calls)
            wall[label].append((time.perf_counter() - t0) / args.calls)
    print(f"cost of a [{args.population}, {cases[0][1].shape[1]}] population "
          f"({jax.devices()[0].platform}), median of {args.repeats} x {args.calls} calls")
    for label, *_ in cases:
        print(f"  {label:<42} {1e3 * statistics.median(cpu[label]):7.3f} ms CPU "
              f"{1e3 * statistics.median(wall[label]):7.3f} ms wall")
    with_t = statistics.median(cpu["plan_terrain"])
    without = statistics.median(cpu["plan_terrain without the terrain term"])
    print(f"  the certified terrain clearance: {1e3 * (with_t - without):.3f} ms CPU per call, "
          f"{100 * (with_t - without) / with_t:.0f}% of plan_terrain's cost")


if __name__ == "__main__":
    main()
