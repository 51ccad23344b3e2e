"""Seeded plans of two trees, bit for bit: this checkout against a base (a folder or a git rev).

    python benchmarks/compare_plans.py --base /path/to/other/tree [--trials 10] [--tasks 3]
    python benchmarks/compare_plans.py --base 7e5ad97        # a revision of this repository
    python benchmarks/compare_plans.py --base 7e5ad97 --rounds 2   # base, this, this, base

Runs, in one child process per tree (``PYTHONPATH`` = the tree, no persistent compilation
cache), :func:`jiwoa.uav.planning.plan` for every planner of the four shipped plan files
(``configs/plan_2d.toml``, ``plan_3d``, ``plan_terrain``, ``plan_warehouse``: their seed,
population, steps, waypoints, samples and cost; ``--trials`` trials) and grid A*, and
:func:`jiwoa.uav.planning.plan_tasks` for ``--tasks`` of the warehouse's pick tasks (its
``[tasks]`` seed and algorithm, ``--task-trials`` trials). Each child reads its own tree's
``configs/``. Then, per (scene, planner): whether the waypoints, the dense samples and every
cost term (``PathTerms``) are bit for bit the same (SHA-256 of the arrays; else the largest
difference), each tree's compile and run seconds, and the XLA programs each built (JAX's
``/jax/core/compile/backend_compile_duration`` monitoring events: every jitted program and
every eager operation's first call; "build s" sums their durations). A base given as a rev
is extracted with ``git archive`` to a temporary folder (the working tree is not touched).

The trees run one after the other on a shared machine (``--rounds``: several child processes
per tree in alternating order, each row's fastest seconds): read the seconds as indications,
the bit-identity and the program counts as facts. Exit status 1 when anything differs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[1]
STUDIES = ("plan_2d", "plan_3d", "plan_terrain", "plan_warehouse")
BUILD_EVENT = "/jax/core/compile/backend_compile_duration"
TERM_FIELDS = ("cost", "threat", "length", "altitude", "penalty", "collision", "band", "bounds",
               "turn", "pitch", "feasible", "min_clearance", "max_turn", "mean_turn",
               "max_pitch")


# ------------------------------------------------------------------------------ child process

def _child(args) -> None:
    import jax

    builds: list[float] = []

    def on_duration(event, duration, **kwargs):
        if event == BUILD_EVENT:
            builds.append(float(duration))

    jax.monitoring.register_event_duration_secs_listener(on_duration)
    import jiwoa
    from jiwoa.experiments.plan import load_plan, random_tasks
    from jiwoa.uav import planning
    from jiwoa.uav.scene import parse_scene

    tree = Path(jiwoa.__file__).resolve().parents[1]
    configs = tree / "configs" if (tree / "configs").is_dir() else HERE / "configs"
    rows, arrays = [], {}
    started = time.perf_counter()

    def record(study, planner, res, t0, n0, best=None):
        key = f"{study}/{planner}"
        arrays[f"{key}/waypoints"] = np.asarray(res.waypoints)
        arrays[f"{key}/samples"] = np.asarray(res.samples)
        for f in TERM_FIELDS:
            arrays[f"{key}/terms.{f}"] = np.asarray(getattr(res.terms, f))
        if best is not None:
            arrays[f"{key}/best"] = np.asarray(best)
        rows.append({"study": study, "planner": planner, "compile_s": float(res.compile_s),
                     "run_s": float(res.run_s), "wall_s": time.perf_counter() - t0,
                     "builds": len(builds) - n0, "build_s": float(sum(builds[n0:])),
                     "plans": int(np.prod(np.shape(res.terms.cost)))})

    for study_name in args.studies:
        study = load_plan(configs / f"{study_name}.toml")
        scene = parse_scene(study.scene_raw, f"{study_name}: [scene]",
                            dtype=np.float64 if study.dtype == "float64" else np.float32,
                            base_dir=configs)
        for name in study.algorithms:
            if args.algorithms and name not in args.algorithms and not (
                    name in ("astar", "grid_astar") and "astar" in args.algorithms):
                continue
            t0, n0 = time.perf_counter(), len(builds)
            if name in ("astar", "grid_astar"):
                res = planning.plan_astar(scene, config=study.path_config,
                                          cost=study.cost_params, cell=study.astar_cell,
                                          margin=study.astar_margin, dtype=study.dtype,
                                          compile=study.compile)
            else:
                res = planning.plan(name, scene, config=study.path_config,
                                    cost=study.cost_params,
                                    population_size=study.population_size,
                                    num_steps=study.num_steps, num_trials=args.trials,
                                    seed=study.seed, dtype=study.dtype, compile=study.compile,
                                    refine=study.refine)
            record(study_name, name, res, t0, n0)
        if study.tasks is not None and args.tasks:
            ts = study.tasks
            starts, goals = random_tasks(scene, args.tasks, ts.seed)
            t0, n0 = time.perf_counter(), len(builds)
            res = planning.plan_tasks(ts.algorithm, scene, starts, goals,
                                      config=study.path_config, cost=study.cost_params,
                                      population_size=study.population_size,
                                      num_steps=study.num_steps, num_trials=args.task_trials,
                                      seed=study.seed, dtype=study.dtype,
                                      compile=study.compile)
            record(study_name, f"tasks:{ts.algorithm}", res, t0, n0, best=res.best)
    np.savez(Path(args.child) / "arrays.npz", **arrays)
    (Path(args.child) / "rows.json").write_text(json.dumps({
        "tree": str(tree), "rows": rows, "builds": len(builds), "build_s": float(sum(builds)),
        "total_s": time.perf_counter() - started}))


# ----------------------------------------------------------------------------- parent process

def _tree(base: str, tmp: Path) -> Path:
    path = Path(base).expanduser()
    if path.is_dir():
        return path.resolve()
    target = tmp / "base"
    target.mkdir()
    archive = subprocess.run(["git", "-C", str(HERE), "archive", base], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(target)], input=archive, check=True)
    return target


def _run(tree: Path, out: Path, args) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(tree), JIWOA_CACHE_DIR="off",
               JAX_ENABLE_COMPILATION_CACHE="false")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(out),
           "--trials", str(args.trials), "--tasks", str(args.tasks),
           "--task-trials", str(args.task_trials), "--studies", *args.studies]
    if args.algorithms:
        cmd += ["--algorithms", *args.algorithms]
    subprocess.run(cmd, env=env, check=True, cwd=str(out))
    data = json.loads((out / "rows.json").read_text())
    with np.load(out / "arrays.npz") as z:
        data["arrays"] = {k: z[k] for k in z.files}
    return data


def _fastest(rounds: list[dict]) -> dict:
    """The first round's arrays and totals, each row's seconds the smallest over the rounds."""
    out = dict(rounds[0])
    rows = []
    for i, row in enumerate(rounds[0]["rows"]):
        row = dict(row)
        for k in ("compile_s", "run_s", "wall_s"):
            row[k] = min(r["rows"][i][k] for r in rounds)
        rows.append(row)
    out["rows"] = rows
    return out


def _same_arrays(a: dict, b: dict) -> bool:
    x, y = a["arrays"], b["arrays"]
    return x.keys() == y.keys() and all(x[k].tobytes() == y[k].tobytes() for k in x)


def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:12]


def _compare(base: dict, new: dict, key: str) -> tuple[bool, bool, str, str]:
    """(waypoints identical, terms identical, note, digest of the new waypoints)."""
    a, b = base["arrays"], new["arrays"]
    notes = []

    def same(name):
        x, y = a.get(f"{key}/{name}"), b.get(f"{key}/{name}")
        if x is None or y is None:
            notes.append(f"{name} missing")
            return False
        ok = x.shape == y.shape and x.dtype == y.dtype and _digest(x) == _digest(y)
        if not ok and x.shape == y.shape:
            d = np.abs(x.astype(np.float64) - y.astype(np.float64))
            notes.append(f"{name}: {int(np.sum(x != y))} differ, max |d| {np.nanmax(d):.3g}")
        return ok

    way = same("waypoints") & same("samples") & (same("best") if f"{key}/best" in a else True)
    terms = all([same(f"terms.{f}") for f in TERM_FIELDS])
    return way, terms, "; ".join(notes), _digest(b.get(f"{key}/waypoints", np.zeros(0)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", default="HEAD", help="a tree's folder or a git revision")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--tasks", type=int, default=3, help="warehouse pick tasks (0: none)")
    ap.add_argument("--task-trials", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=1,
                    help="child processes per tree, in alternating order (seconds: fastest)")
    ap.add_argument("--studies", nargs="+", default=list(STUDIES))
    ap.add_argument("--algorithms", nargs="*", default=None,
                    help="only these planners (astar for grid A*)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(args)
        return 0
    with tempfile.TemporaryDirectory(prefix="compare-plans-") as tmp:
        tmp = Path(tmp)
        base_tree = _tree(args.base, tmp)
        print(f"base: {base_tree}\nthis: {HERE}\n{args.trials} trials per planner, "
              f"{args.tasks} warehouse tasks x {args.task_trials} trials", flush=True)
        runs = {"base": [], "this": []}
        for r in range(args.rounds):      # alternating order: base, this, this, base, ...
            order = ("base", "this") if r % 2 == 0 else ("this", "base")
            for label in order:
                tree = base_tree if label == "base" else HERE
                runs[label].append(_run(tree, tmp / f"run-{label}-{r}", args))
        base, new = _fastest(runs["base"]), _fastest(runs["this"])
        same_over_rounds = all(_same_arrays(runs[k][0], d) for k in runs for d in runs[k][1:])
    head = (f"{'scene/planner':<24} {'waypoints':>9} {'terms':>6} {'sha256':>12} "
            f"{'compile s':>13} {'run s':>13} {'XLA builds':>11}")
    print("\n" + head + "\n" + "-" * len(head))
    ok = True
    by_key = {(r["study"], r["planner"]): r for r in base["rows"]}
    for r in new["rows"]:
        key = f"{r['study']}/{r['planner']}"
        b = by_key.get((r["study"], r["planner"]))
        way, terms, note, digest = _compare(base, new, key)
        ok &= way and terms
        bc, br, bb = (b["compile_s"], b["run_s"], b["builds"]) if b else (np.nan,) * 3
        print(f"{key.replace('plan_', ''):<24} {'same' if way else 'DIFF':>9} "
              f"{'same' if terms else 'DIFF':>6} {digest:>12} {bc:6.2f} {r['compile_s']:6.2f} "
              f"{br:6.2f} {r['run_s']:6.2f} {bb:5d} {r['builds']:5d}" + (f"  {note}" if note
                                                                          else ""))
    print("\ncolumns: compile s, run s, XLA builds: base then this tree")
    for label, d in (("base", base), ("this", new)):
        rows = d["rows"]
        print(f"{label}: {d['builds']} XLA builds ({d['build_s']:.1f} s building), "
              f"compile {sum(r['compile_s'] for r in rows):.1f} s, run "
              f"{sum(r['run_s'] for r in rows):.1f} s, child process {d['total_s']:.1f} s")
    if args.rounds > 1:
        print(f"{args.rounds} rounds in alternating order: the seconds are each row's fastest "
              f"round; every round's arrays {'the same' if same_over_rounds else 'DIFFER'} "
              "within each tree")
        ok &= same_over_rounds
    print("every plan bit for bit the same" if ok else "SOME PLANS DIFFER")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
