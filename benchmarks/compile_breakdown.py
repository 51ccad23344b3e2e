"""Where compile time goes: every compiled program of jiwoa, at the fast and the full level.

    python benchmarks/compile_breakdown.py [--trials 50]

For each program, in one process (after a warm-up compile, so LLVM's start-up is not charged
to the first row): seconds to trace and lower it to StableHLO, seconds for XLA to compile it at
``xla_backend_optimization_level`` 2 ("fast") and 3 ("full"), and the size of the optimised
program (HLO instructions, fusions, while loops: what XLA and LLVM have to work through).

Programs: every population algorithm on F1 (30-D, population 30, 500 steps, float32), IWOA
without diagnostics, IWOA's Table 4.2 arm (F1-F9 in one program: stacked same-dimension
functions under ``lax.switch``), the path planner on ``plan_2d`` (IWOA, population 50, 200
steps, 128 samples), and the flight check of 50 paths (rollout alone, and rollout + report).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jiwoa  # noqa: E402
from jiwoa import compilation, core, problems  # noqa: E402
from jiwoa.keys import sharded_trial_keys  # noqa: E402
from jiwoa.experiments import study  # noqa: E402


def measure(label, program, args):
    t = time.perf_counter()
    lowered = program.at(2).lower(*args)
    lower_s = time.perf_counter() - t
    row = {"program": label, "lower": lower_s}
    for name, level in (("fast", 2), ("full", 3)):
        _, info = program.compile(level, *args)
        row[name] = info.seconds - lower_s   # compile only (Program.compile lowers again)
    text = lowered.compile().as_text()
    row["instructions"] = sum(1 for ln in text.splitlines() if " = " in ln)
    row["fusions"] = text.count(" fusion(")
    row["whiles"] = text.count(" while(")
    print(f"{label:44s} lower {row['lower']:5.2f}  fast {row['fast']:5.2f}  full "
          f"{row['full']:5.2f}  instructions {row['instructions']:6d}  fusions "
          f"{row['fusions']:4d}  whiles {row['whiles']:3d}", flush=True)
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=50)
    args = ap.parse_args()
    jax.jit(lambda x: x + 1)(1.0)   # LLVM start-up
    rows = []
    keys = core.trial_keys(0, args.trials)
    for name in ("iwoa", "woa", "pso", "ga", "abc", "aco", "iabc", "iga", "lattice"):
        opt, params = jiwoa.algorithms.get(name).build(30, 500)
        problem, params = core.prepare(opt, problems.get("F1"), params, "float32")
        rows.append(measure(f"{name} on F1", core.run_batch_program,
                            (opt, keys, problem, params)))
    opt, params = jiwoa.algorithms.get("iwoa").build(30, 500, diagnostics=False)
    problem, params = core.prepare(opt, problems.get("F1"), params, "float32")
    rows.append(measure("iwoa on F1, diagnostics=False", core.run_batch_program,
                        (opt, keys, problem, params)))

    # one arm of Table 4.2: nine functions, same-dimension ones stacked
    names = problems.PAPER_FUNCTIONS
    opt, params = jiwoa.algorithms.get("iwoa").build(30, 500, diagnostics=False)
    _, params = core.prepare(opt, problems.get(names[0]), params, "float32")
    layout = study.layout_for(names)
    calls = study.family_calls(names, layout)
    stacks = study.family_stacks(calls[0], np.float32, layout)
    rows.append(measure("iwoa, Table 4.2 arm (F1-F9)", study.run_problems_program,
                        (opt, study.family_padding(calls, layout), keys, stacks, params)))

    # path planner
    from jiwoa.experiments.plan import load_plan
    from jiwoa.uav import planning
    from jiwoa.uav.path import path_problem
    from jiwoa.uav.scene import parse_scene
    plan = load_plan(ROOT / "configs" / "plan_2d.toml")
    scene = parse_scene(plan.scene_raw, "plan_2d", dtype=np.float32)
    opt, params = jiwoa.algorithms.get("iwoa").build(50, 200, diagnostics=False)
    problem, params = core.prepare(opt, path_problem(scene, plan.path_config, plan.cost_params),
                                   params, "float32")
    pkeys = sharded_trial_keys(0, args.trials)
    rows.append(measure("plan_2d: iwoa planner + scoring", planning.plan_program,
                        (opt, pkeys, problem, params, plan.path_config)))

    # flights
    from jiwoa.dynamics import feasibility
    from jiwoa.dynamics.rollout import rollout as run_rollout
    from jiwoa.dynamics import reference as reference_mod
    from jiwoa.dynamics.control import Gains
    settings = plan.flight.settings()
    rng = np.random.default_rng(0)
    samples = (np.linspace(np.asarray(scene.start[:2]), np.asarray(scene.goal[:2]), 128)[None]
               + rng.normal(0, 0.2, (args.trials, 128, 2))).astype(np.float32)
    n = feasibility.horizon(samples, settings)
    vehicle = settings.make_vehicle()
    s = jnp.asarray(samples)
    rows.append(measure(f"fly_batch: {args.trials} flights x {n} steps + report",
                        feasibility.fly_batch_program, (s, scene, vehicle, Gains(), settings, n)))

    def flights_only(samples, vehicle, gains, settings, num_steps):
        def one(p):
            ref = reference_mod.from_samples(p, speed=settings.speed, accel=settings.accel,
                                             dt=settings.dt, num_steps=num_steps,
                                             altitude=settings.altitude)
            return run_rollout(vehicle, gains, ref, dt=settings.dt).position[-1]
        return jax.vmap(one)(samples)

    rows.append(measure("  rollout alone (reference + rollout)",
                        compilation.Program(flights_only, static_argnums=(3, 4)),
                        (s, vehicle, Gains(), settings, n)))
    print()
    print("| program | lower s | compile fast s | compile full s | HLO instructions | "
          "fusions | while loops |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['program']} | {r['lower']:.2f} | {r['fast']:.2f} | {r['full']:.2f} | "
              f"{r['instructions']} | {r['fusions']} | {r['whiles']} |")


if __name__ == "__main__":
    main()
