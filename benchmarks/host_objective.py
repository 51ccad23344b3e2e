"""Host objectives (NumPy batch and Python point functions) in jiwoa, against mealpy.

    python benchmarks/host_objective.py [--quick] [--trials 50] [--steps 500] [--repeats 3]
                                        [--mealpy-trials 3] [--skip-mealpy]
                                        [--sim-trials 1] [--sim-steps 50]

Two objectives, both 30-D, population 30, float32 in jiwoa (mealpy works in float64):

1. **NumPy Rosenbrock** on [-30, 30]^30 (F5 of Mirjalili and Lewis's set, the paper's F3):
   ``np.sum(100 * (X[:, 1:] - X[:, :-1] ** 2) ** 2 + (X[:, :-1] - 1) ** 2, axis=1)`` for a
   batch, the same expression on one point for the point-by-point runs. Timed with
   ``jiwoa.minimize`` (``algorithm="woa"``, like for like with mealpy's ``OriginalWOA``, and
   ``"iwoa"``), ``--trials`` trials x ``--steps`` steps in one call:

   * ``objective="numpy"``: one host call per step for all trials (``n = trials x 30``);
   * ``objective="python"``: one host call per point (the slow path);
   * ``objective="jax"``: the ``jax.numpy`` twin of the function, compiled into the run;
   * mealpy ``OriginalWOA`` on the point function, one trial at a time, ``--mealpy-trials``
     trials (median seconds per trial).

   Each jiwoa case is called twice or more in this process: the FIRST call (cold: it traces
   and compiles; a program with a host callback is not kept in jiwoa's persistent cache, so
   every new process pays this) and then ``--repeats`` identical calls (warm; median). The
   seconds spent tracing, lowering and compiling inside every call are read from JAX's
   monitoring events and printed beside the wall time. The warm calls of the jiwoa cases and
   the mealpy trials are interleaved round by round. The Python-mode case is timed once cold
   and once warm (it is the slow one). Seconds per trial = wall seconds / trials.
   Target (issue): jiwoa ``"numpy"`` at least 20x faster than mealpy per trial.

2. **A simulator**: ``time.sleep(0.001)`` per CALL, then the sphere. In numpy mode one call
   serves every trial of a step (about ``steps + 1`` calls per run, so ~0.5 s of sleep for
   all trials); point by point (jiwoa ``"python"``, mealpy) it is one call per point, 1 ms x
   30 x 501 = ~15 s per trial, so those run ``--sim-trials`` trials x ``--sim-steps`` steps
   and the seconds per trial of a full run are EXTRAPOLATED from the measured rate (seconds
   outside compilation x (steps + 1) / (sim-steps + 1): the initial population counts as
   one step of evaluations in both libraries). The sleep share is host calls x 1 ms over the
   wall time (and, in brackets, the sleeping time measured around each ``time.sleep``).

Host calls are counted by a wrapper around the function (they include jiwoa's one
validation call before compiling). Medians of trials are the final best values, so a faster
run that does less work shows up. ``--quick`` (10 trials, 100 steps, 1 mealpy trial, 1
repeat, simulator 20 steps) is what ``run_all.py --quick`` runs.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from importlib import metadata
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jiwoa  # noqa: E402
from jiwoa import report  # noqa: E402

POP, DIMS = 30, 30
LOW, HIGH = -30.0, 30.0
BOUNDS = [(LOW, HIGH)] * DIMS
SLEEP = 0.001
TARGET = 20.0

# --------------------------------------------------------------------------------------------
# Objectives


def rosenbrock_batch(X):
    return np.sum(100.0 * (X[:, 1:] - X[:, :-1] ** 2) ** 2 + (X[:, :-1] - 1.0) ** 2, axis=1)


def rosenbrock_point(x):
    return float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (x[:-1] - 1.0) ** 2))


def rosenbrock_jax(x):
    return jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (x[:-1] - 1.0) ** 2)


class Counted:
    """``fun`` with a count of its calls, the seconds spent inside them (``inside``) and, when
    ``sleep``, 1 ms of sleep per call (the simulator), the time measured around each sleep
    summed in ``slept``."""

    def __init__(self, fun, sleep: bool = False):
        self.fun, self.sleep = fun, sleep
        self.calls, self.slept, self.inside = 0, 0.0, 0.0
        self.__name__ = getattr(fun, "__name__", "fun")

    def reset(self):
        self.calls, self.slept, self.inside = 0, 0.0, 0.0

    def __call__(self, x):
        self.calls += 1
        start = time.perf_counter()
        if self.sleep:
            time.sleep(SLEEP)
            self.slept += time.perf_counter() - start
        out = self.fun(x)
        self.inside += time.perf_counter() - start
        return out


def sphere_batch(X):
    return np.sum(X * X, axis=1)


def sphere_point(x):
    return float(np.sum(x * x))


# --------------------------------------------------------------------------------------------
# Compile seconds from JAX's monitoring events (tracing, lowering, XLA compile)

_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration",
                   "/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")
_compile_seconds = [0.0]


def _on_duration(event: str, duration: float, **kwargs) -> None:
    if event in _COMPILE_EVENTS:
        _compile_seconds[0] += duration


jax.monitoring.register_event_duration_secs_listener(_on_duration)


# --------------------------------------------------------------------------------------------
# One timed call


def time_jiwoa(fun, objective: str, algorithm: str, trials: int, steps: int) -> dict:
    """One ``jiwoa.minimize`` call: wall, compile seconds inside it, host calls, finals."""
    counted = fun if isinstance(fun, Counted) else None
    if counted is not None:
        counted.reset()
    compile_before = _compile_seconds[0]
    start = time.perf_counter()
    res = jiwoa.minimize(fun, BOUNDS, algorithm=algorithm, population_size=POP,
                         num_steps=steps, num_trials=trials, seed=0, objective=objective)
    best = np.atleast_1d(np.asarray(res.best_fitness))
    wall = time.perf_counter() - start
    return {"wall": wall, "compile": _compile_seconds[0] - compile_before,
            "calls": None if counted is None else counted.calls,
            "slept": None if counted is None else counted.slept,
            "inside": None if counted is None else counted.inside,
            "median_final": float(np.median(best)), "nfev": int(np.sum(res.nfev))}


def mealpy_model():
    try:
        from mealpy import FloatVar
        from mealpy.swarm_based.WOA import OriginalWOA
    except ImportError:
        return None
    return FloatVar, OriginalWOA


def time_mealpy(fun: Counted, steps: int, seed: int) -> dict:
    """One mealpy ``OriginalWOA`` trial on the point function ``fun``."""
    FloatVar, OriginalWOA = mealpy_model()
    problem = {"obj_func": fun, "bounds": FloatVar(lb=[LOW] * DIMS, ub=[HIGH] * DIMS),
               "minmax": "min", "log_to": None}
    fun.reset()
    model = OriginalWOA(epoch=steps, pop_size=POP)
    start = time.perf_counter()
    best = model.solve(problem, seed=seed)
    wall = time.perf_counter() - start
    return {"wall": wall, "calls": fun.calls, "slept": fun.slept, "inside": fun.inside,
            "final": float(best.target.fitness)}


def med(values):
    return float(np.median(values))


# --------------------------------------------------------------------------------------------
# 1. NumPy Rosenbrock


def rosenbrock_section(args, have_mealpy: bool) -> list[str]:
    T, S = args.trials, args.steps
    cases = []   # (label, fun, objective, algorithm)
    for algo in ("woa", "iwoa"):
        cases.append((f"jiwoa {algo.upper()} numpy", Counted(rosenbrock_batch), "numpy", algo))
    for algo in ("woa", "iwoa"):
        cases.append((f"jiwoa {algo.upper()} jax", rosenbrock_jax, "jax", algo))
    python_case = ("jiwoa WOA python", Counted(rosenbrock_point), "python", "woa")

    cold, warm = {}, {label: [] for label, *_ in cases}
    for label, fun, objective, algo in cases:
        cold[label] = time_jiwoa(fun, objective, algo, T, S)
        print(f"  {label}: first call {cold[label]['wall']:.2f} s", flush=True)
    label, fun, objective, algo = python_case
    py_cold = time_jiwoa(fun, objective, algo, T, S)
    print(f"  {label}: first call {py_cold['wall']:.2f} s", flush=True)

    point = Counted(rosenbrock_point)
    mealpy_runs = []
    rounds = max(args.repeats, args.mealpy_trials if have_mealpy else 0)
    for r in range(rounds):   # interleaved: a warm call of every case, then a mealpy trial
        if r < args.repeats:
            for label, fun, objective, algo in cases:
                warm[label].append(time_jiwoa(fun, objective, algo, T, S))
        if have_mealpy and r < args.mealpy_trials:
            mealpy_runs.append(time_mealpy(point, S, seed=r))
            print(f"  mealpy trial {r}: {mealpy_runs[-1]['wall']:.2f} s", flush=True)
    label, fun, objective, algo = python_case
    py_warm = time_jiwoa(fun, objective, algo, T, S)
    print(f"  {label}: warm call {py_warm['wall']:.2f} s", flush=True)

    header = ["run", "trials x steps", "first call s (compile s)",
              f"warm call s (compile s), median of {args.repeats}", "s / trial warm",
              "s / trial cold", "s / trial warm, wall - compile", "host calls / call",
              "s inside fun / call (warm)", "median final"]
    rows = []
    summary = {}

    def add(label, c, ws, trials):
        w_wall, w_comp = med([w["wall"] for w in ws]), med([w["compile"] for w in ws])
        calls = ws[0]["calls"]
        rows.append([label, f"{trials} x {S}", f"{c['wall']:.3f} ({c['compile']:.2f})",
                     f"{w_wall:.3f} ({w_comp:.2f})", f"{w_wall / trials:.4f}",
                     f"{c['wall'] / trials:.4f}", f"{(w_wall - w_comp) / trials:.4f}",
                     "-" if calls is None else f"{calls:,}",
                     "-" if calls is None else f"{med([w['inside'] for w in ws]):.3f}",
                     report.fmt(med([w["median_final"] for w in ws]))])
        summary[label] = {"warm": w_wall / trials, "cold": c["wall"] / trials,
                          "warm_run": (w_wall - w_comp) / trials}

    for label, *_ in cases:
        add(label, cold[label], warm[label], T)
    add(python_case[0], py_cold, [py_warm], T)
    if mealpy_runs:
        m = med([r["wall"] for r in mealpy_runs])
        rows.append(["mealpy OriginalWOA (point, float64)",
                     f"1 x {S}, {len(mealpy_runs)} trial(s) one at a time", "-", "-",
                     f"{m:.4f}", f"{m:.4f}", f"{m:.4f}",
                     f"{mealpy_runs[0]['calls']:,} / trial",
                     f"{med([r['inside'] for r in mealpy_runs]):.3f} / trial",
                     report.fmt(med([r["final"] for r in mealpy_runs]))])

    lines = [f"### NumPy Rosenbrock, {DIMS}-D, [{LOW:g}, {HIGH:g}]^{DIMS}, population {POP}, "
             f"{S} steps, {T} trials per jiwoa call", "", report.markdown_table(header, rows), ""]
    lines.append("Compile s: tracing + lowering + XLA compile inside the call (JAX monitoring "
                 "events). s inside fun: the seconds spent in the objective itself (summed over "
                 "its calls). mealpy runs float64 NumPy, jiwoa float32.")
    if mealpy_runs:
        m = med([r["wall"] for r in mealpy_runs])
        for label in ("jiwoa WOA numpy", "jiwoa IWOA numpy"):
            s = summary[label]
            ratio_w, ratio_c = m / s["warm"], m / s["cold"]
            lines.append(f"mealpy s / trial over {label} s / trial: warm {ratio_w:.1f}x, cold "
                         f"(first call, incl. compile) {ratio_c:.1f}x; target >= {TARGET:g}x: "
                         f"{'met' if ratio_w >= TARGET else 'NOT met'} warm, "
                         f"{'met' if ratio_c >= TARGET else 'NOT met'} cold; without the "
                         f"compile inside the warm call {m / s['warm_run']:.0f}x.")
        py = summary["jiwoa WOA python"]
        lines.append(f"mealpy over jiwoa WOA python (warm): {m / py['warm']:.1f}x.")
    return lines


# --------------------------------------------------------------------------------------------
# 2. Simulator (1 ms per call)


def simulator_section(args, have_mealpy: bool) -> list[str]:
    T, S = args.trials, args.steps
    st, ss = args.sim_trials, args.sim_steps
    scale = (S + 1) / (ss + 1)
    batch = Counted(sphere_batch, sleep=True)
    point = Counted(sphere_point, sleep=True)
    header = ["run", "measured trials x steps", "wall s (compile s)", "host calls",
              "sleep share: calls x 1 ms / wall (measured sleep)", f"s / trial at {S} steps"]
    rows = []

    cold = time_jiwoa(batch, "numpy", "woa", T, S)
    warms = [time_jiwoa(batch, "numpy", "woa", T, S) for _ in range(args.repeats)]
    w = warms[int(np.argsort([x["wall"] for x in warms])[len(warms) // 2])]   # the median run
    for name, r in (("jiwoa WOA numpy, first call", cold),
                    (f"jiwoa WOA numpy, warm (median of {args.repeats})", w)):
        rows.append([name, f"{T} x {S}", f"{r['wall']:.3f} ({r['compile']:.2f})",
                     f"{r['calls']:,}", f"{r['calls'] * SLEEP / r['wall']:.0%} "
                     f"({r['slept'] / r['wall']:.0%})", f"{r['wall'] / T:.4f} (measured)"])
    print(f"  simulator numpy: warm {w['wall']:.2f} s", flush=True)

    py = time_jiwoa(point, "python", "woa", st, ss)
    run = py["wall"] - py["compile"]
    rows.append(["jiwoa WOA python (one call per point)", f"{st} x {ss}",
                 f"{py['wall']:.3f} ({py['compile']:.2f})", f"{py['calls']:,}",
                 f"{py['calls'] * SLEEP / py['wall']:.0%} ({py['slept'] / py['wall']:.0%})",
                 f"{run / st * scale:.2f} (extrapolated)"])
    print(f"  simulator python: {py['wall']:.2f} s", flush=True)
    per_trial = {"numpy": w["wall"] / T, "python": run / st * scale}
    if have_mealpy:
        ms = [time_mealpy(point, ss, seed=i) for i in range(st)]
        m_wall = sum(r["wall"] for r in ms)
        calls, slept = sum(r["calls"] for r in ms), sum(r["slept"] for r in ms)
        rows.append(["mealpy OriginalWOA (one call per point)", f"{st} x {ss}",
                     f"{m_wall:.3f}", f"{calls:,}",
                     f"{calls * SLEEP / m_wall:.0%} ({slept / m_wall:.0%})",
                     f"{m_wall / st * scale:.2f} (extrapolated)"])
        per_trial["mealpy"] = m_wall / st * scale
        print(f"  simulator mealpy: {m_wall:.2f} s", flush=True)

    lines = [f"### Simulator: 1 ms of sleep per call, then the sphere ({DIMS}-D, population "
             f"{POP}, WOA)", "", report.markdown_table(header, rows), "",
             f"Extrapolated = seconds outside compilation at {ss} steps x ({S} + 1) / ({ss} + 1), "
             f"from {st} measured trial(s); not a measured full run."]
    if "mealpy" in per_trial:
        lines.append(f"mealpy (extrapolated) over jiwoa numpy (measured, warm) per trial: "
                     f"{per_trial['mealpy'] / per_trial['numpy']:.0f}x; jiwoa python "
                     f"(extrapolated) over jiwoa numpy: "
                     f"{per_trial['python'] / per_trial['numpy']:.0f}x.")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--trials", type=int, default=None)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--mealpy-trials", type=int, default=None)
    ap.add_argument("--skip-mealpy", action="store_true")
    ap.add_argument("--sim-trials", type=int, default=1)
    ap.add_argument("--sim-steps", type=int, default=None)
    args = ap.parse_args()
    q = args.quick
    args.trials = args.trials or (10 if q else 50)
    args.steps = args.steps or (100 if q else 500)
    args.repeats = args.repeats or (1 if q else 3)
    args.mealpy_trials = args.mealpy_trials if args.mealpy_trials is not None else (1 if q else 3)
    args.sim_steps = args.sim_steps or (20 if q else 50)

    env = report.environment()
    have_mealpy = not args.skip_mealpy and mealpy_model() is not None
    try:
        mealpy_version = metadata.version("mealpy")
    except metadata.PackageNotFoundError:
        mealpy_version = None
    print(f"Host objectives: {args.trials} trials x {args.steps} steps per jiwoa call, "
          f"population {POP}, {DIMS}-D, float32{' (quick)' if q else ''}")
    print(f"jiwoa {env['jiwoa']}, jax {env['jax']}, jaxlib {env['jaxlib']}, numpy "
          f"{env['numpy']}, mealpy {mealpy_version or 'not installed'}; {env['device']}; "
          f"{os.cpu_count()} CPU cores; {env['platform']}")
    if args.skip_mealpy:
        print("mealpy skipped (--skip-mealpy)")
    elif not have_mealpy:
        print("mealpy is not installed (pip install -e '.[bench]'): jiwoa only")
    lines = rosenbrock_section(args, have_mealpy) + [""] + simulator_section(args, have_mealpy)
    print()
    print("\n".join(lines))


if __name__ == "__main__":
    main()
