"""optax on the flight model: (a) PID gains tuned by Adam on training trajectories, measured on
held-out ones; (b) IWOA paths polished by Adam on path cost + flown tracking error.

    python benchmarks/flight_tuning.py [--steps 30] [--paths 4]

(a) trains on 4 figure-eight references of the outdoor preset and reports the RMS tracking
error on 4 held-out ones before and after. (b) plans the 2-D scene of configs/plan_2d.toml with
IWOA and polishes its first ``--paths`` feasible paths; prints length, cost, feasibility and the
flown RMS error before and after.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa.dynamics import Gains, outdoor, tuning
from jiwoa.dynamics.rollout import figure_eight_reference
from jiwoa.experiments.plan import load_plan
from jiwoa.experiments.reproduce import CONFIG_DIR
from jiwoa.uav import planning
from jiwoa.uav.path import encode
from jiwoa.uav.scene import parse_scene


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--paths", type=int, default=4)
    args = ap.parse_args()
    dt = 1.0 / 500.0
    vehicle = outdoor()
    shapes = [(4.0, 6.0), (6.0, 7.0), (5.0, 5.5), (7.0, 8.0), (8.0, 8.0), (5.5, 6.5),
              (4.5, 5.0), (6.5, 7.5)]
    refs = [figure_eight_reference(jnp.zeros(3), s, p, 2500, dt) for s, p in shapes]
    stack = lambda rs: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *rs)  # noqa: E731
    train, held = stack(refs[:4]), stack(refs[4:])
    b_train = tuning.mean_rms_error(vehicle, Gains(), train, dt)
    b_held = tuning.mean_rms_error(vehicle, Gains(), held, dt)
    t0 = time.perf_counter()
    gains, hist = tuning.tune_gains(vehicle, train, dt=dt, steps=args.steps)
    secs = time.perf_counter() - t0
    a_train = tuning.mean_rms_error(vehicle, gains, train, dt)
    a_held = tuning.mean_rms_error(vehicle, gains, held, dt)
    print(f"(a) gain tuning, {args.steps} Adam steps on 4 x 5 s figure-eights ({secs:.1f} s): "
          f"train RMS {b_train:.4f} -> {a_train:.4f} m, held-out {b_held:.4f} -> {a_held:.4f} m "
          f"({100 * (1 - a_held / b_held):.1f}% lower)")
    print("    tuned:", {k: round(float(getattr(gains, k)), 3) for k in tuning.TUNED_FIELDS})

    study = load_plan(CONFIG_DIR / "plan_2d.toml")
    scene = parse_scene(study.scene_raw)
    res = planning.plan("iwoa", scene, config=study.path_config, cost=study.cost_params,
                        num_trials=max(8, 2 * args.paths), seed=0)
    idx = np.nonzero(res.success)[0][: args.paths]
    rows = []
    for i in idx:
        x0 = encode(res.waypoints[i], scene, study.path_config)
        t0 = time.perf_counter()
        out = tuning.polish_path(x0, scene, study.cost_params, study.path_config, vehicle,
                                 speed=5.0, accel=3.0, dt=1.0 / 250.0, num_steps=9000,
                                 steps=args.steps)
        b, a = out["before"], out["after"]
        rows.append((b, a))
        print(f"(b) path {i}: length {b['length']:.2f} -> {a['length']:.2f}, cost "
              f"{b['cost']:.3f} -> {a['cost']:.3f}, feasible {b['feasible']} -> {a['feasible']},"
              f" flown RMS {b['flown_rms_error']:.4f} -> {a['flown_rms_error']:.4f} m "
              f"({time.perf_counter() - t0:.1f} s)")
    if rows:
        dc = np.mean([100 * (1 - a["cost"] / b["cost"]) for b, a in rows])
        dl = np.mean([100 * (1 - a["length"] / b["length"]) for b, a in rows])
        de = np.mean([100 * (1 - a["flown_rms_error"] / b["flown_rms_error"]) for b, a in rows])
        print(f"(b) mean over {len(rows)} paths: cost {dc:+.2f}% lower, length {dl:+.2f}% "
              f"shorter, flown RMS {de:+.2f}% lower")


if __name__ == "__main__":
    main()
