"""What a person waits for: cold and warm wall time of jiwoa's first answers.

    python benchmarks/latency.py [--quick] [--repeats 2] [--skip-reproduce] [--skip-mealpy]
        [--skip-plans] [--root CHECKOUT] [--json FILE]

Every case runs in a new Python process, first with an empty persistent compilation cache
("cold": everything is compiled) and then again with the cache that run filled ("warm": a new
process that loads the programs). Each process records JAX's own timings
(``jax.monitoring``: tracing, lowering to StableHLO, and XLA compile-or-load), so each wall
time is split into import, compile (trace + lower + XLA compile or cache load) and the rest
(running the programs plus host work: statistics, figures, reports).

Cases:

(0) ``jiwoa --help``: median wall of 5 new processes (the CLI answers without importing jax);
(a) the README's ``jiwoa.minimize`` example (Rosenbrock 10-D, IWOA, 50 trials x 500 steps);
    "first call" is the call itself, without ``import jiwoa``. With mealpy installed
    (``pip install -e '.[bench]'``), its ``OriginalWOA`` on the same problem, population and
    epochs, in the same process after jiwoa: one trial, and 50 trials one after the other.
(b) ``jiwoa plan`` of each shipped scene (``configs/plan_*.toml``: six planners, flights,
    payload sweep; ``--quick``: 5 trials x 20 steps);
(c) ``jiwoa bench --config configs/table42.toml`` (7 algorithms x 9 functions x 50 trials x
    500 steps, float64);
(d) ``jiwoa reproduce --quick`` (every study), warm = a second run into a new ``--out``.

Each row also counts the XLA programs the process built (compiled or loaded): large ones
(jiwoa's compiled programs, :class:`jiwoa.compilation.Program`) and tiny ones (anything else:
eager ``jax.numpy`` work outside a compiled program), with the names of the tiny ones.
``--root CHECKOUT`` runs every case against another checkout's jiwoa (``PYTHONPATH``; e.g. a
``git worktree`` of the revision before a change), so that before and after are measured by
the same script on the same machine in one session.

``--quick`` runs (a) and (b) at small sizes only. Also printed: the crossover of the XLA
optimisation levels (IWOA on F1 30-D, population 30, 500 steps, 50 to 5,000 trials: compile
and run seconds at "fast" and "full" in one process), the figures behind ``compile="auto"``
(``jiwoa/compilation.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

MARK = "__jiwoa_latency__"

# Runs a case in a fresh process: installs the listeners before jiwoa is imported, then
# prints one JSON line with the timings.
PRELUDE = textwrap.dedent(f"""
    import time
    _t0 = time.perf_counter()
    import collections, json, sys
    import jax
    from jax import monitoring
    _dur = collections.defaultdict(float)
    _hits = collections.Counter()
    _built = []   # (program name, seconds) of every XLA compile or cache load
    def _on_duration(name, secs, **kw):
        _dur[name] += secs
        if name == "/jax/core/compile/backend_compile_duration":
            _built.append((str(kw.get("fun_name", "?")), secs))
    monitoring.register_event_duration_secs_listener(_on_duration)
    monitoring.register_event_listener(lambda name, **kw: _hits.update([name]))
    import jiwoa
    jiwoa.minimize   # `import jiwoa` loads its public API on first use: count it as import
    _t_import = time.perf_counter() - _t0
    def _report(extra):
        d = dict(_dur)
        compile_s = sum(d.get("/jax/core/compile/" + k, 0.0) for k in (
            "jaxpr_trace_duration", "jaxpr_to_mlir_module_duration", "backend_compile_duration"))
        now = time.perf_counter() - _t0
        # large = a program of jiwoa's (a compilation.Program's function, or the exported
        # wrapper of one); tiny = anything else (eager jax.numpy outside compiled programs)
        from jiwoa import compilation as _c
        _names = set()
        for _m in list(sys.modules.values()):
            if getattr(_m, "__name__", "").startswith("jiwoa"):
                for _v in list(vars(_m).values()):
                    if isinstance(_v, _c.Program):
                        _names |= {{_v.fun.__name__, "jiwoa_" + _v.name}}
        _large = [n for n, _ in _built if any(k in n for k in _names)]
        _tiny = collections.Counter(n for n, _ in _built if not any(k in n for k in _names))
        out = {{"wall": now, "wall_total": now, "import": _t_import, "compile": compile_s,
               "trace": d.get("/jax/core/compile/jaxpr_trace_duration", 0.0)
                        + d.get("/jax/core/compile/jaxpr_to_mlir_module_duration", 0.0),
               "programs_large": len(_large), "programs_tiny": sum(_tiny.values()),
               "tiny_names": dict(_tiny.most_common(12)),
               "xla": d.get("/jax/core/compile/backend_compile_duration", 0.0),
               "cache_hits": _hits["/jax/compilation_cache/cache_hits"],
               "cache_writes": _hits["/jax/compilation_cache/cache_misses"]}}
        out.update(extra)
        if "wall_before_mealpy" in extra:   # mealpy's own time is not jiwoa's latency
            out["wall"] = extra["wall_before_mealpy"]
        print("{MARK}" + json.dumps(out), flush=True)
""")

MINIMIZE = PRELUDE + textwrap.dedent("""
    import jax.numpy as jnp
    jiwoa.enable_compilation_cache()
    def rosenbrock(x):
        return jnp.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (x[:-1] - 1) ** 2)
    t = time.perf_counter()
    res = jiwoa.minimize(rosenbrock, bounds=[(-5.0, 5.0)] * 10, algorithm="iwoa",
                         population_size=30, num_steps=500, num_trials=50, seed=0)
    first = time.perf_counter() - t
    compile_first = sum(_dur.get("/jax/core/compile/" + k, 0.0) for k in (
        "jaxpr_trace_duration", "jaxpr_to_mlir_module_duration", "backend_compile_duration"))
    t = time.perf_counter()
    res2 = jiwoa.minimize(rosenbrock, bounds=[(-5.0, 5.0)] * 10, algorithm="iwoa",
                          population_size=30, num_steps=500, num_trials=50, seed=0)
    second = time.perf_counter() - t
    extra = {"first_call": first, "first_compile": compile_first, "second_call": second,
             "best": float(res.best_fitness.min()),
             "best_sha": __import__("hashlib").sha256(res.best_fitness.tobytes()).hexdigest()}
    extra["wall_before_mealpy"] = time.perf_counter() - _t0
    if "--mealpy" in sys.argv:
        try:
            import numpy as np
            from mealpy import FloatVar
            from mealpy.swarm_based.WOA import OriginalWOA
            def f(x):
                return float(np.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (x[:-1] - 1) ** 2))
            prob = {"obj_func": f, "bounds": FloatVar(lb=[-5.0] * 10, ub=[5.0] * 10),
                    "minmax": "min", "log_to": None}
            times = []
            for i in range(3):
                t = time.perf_counter()
                OriginalWOA(epoch=500, pop_size=30).solve(prob, seed=i)
                times.append(time.perf_counter() - t)
            extra["mealpy_one_trial"] = float(np.median(times))
        except ImportError:
            extra["mealpy_one_trial"] = None
    _report(extra)
""")

CLI = PRELUDE + textwrap.dedent("""
    from jiwoa import cli
    code = cli.main(sys.argv[1:])
    _report({"returncode": code})
""")


ROOT_OVERRIDE: str | None = None   # --root: run the cases against another checkout


def _env(**extra) -> dict:
    env = dict(os.environ, **extra)
    if ROOT_OVERRIDE is not None:
        env["PYTHONPATH"] = ROOT_OVERRIDE + os.pathsep + env.get("PYTHONPATH", "")
    return env


def run_case(code: str, args, cache: Path, cwd: Path, timeout: int = 1800) -> dict:
    env = _env(JIWOA_CACHE_DIR=str(cache))
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          timeout=timeout)
    wall = time.perf_counter() - start
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(MARK)]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"case {args} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    out = json.loads(lines[-1][len(MARK):])
    # including Python start-up (and, for the minimize case, without mealpy's time)
    out["process_wall"] = wall - (out["wall_total"] - out["wall"])
    out["other"] = out["wall"] - out["import"] - out["compile"]
    return out


def help_seconds(cwd: Path, runs: int = 5) -> float:
    """Median wall seconds of ``jiwoa --help`` in a new process (Python start-up included)."""
    code = "import sys; from jiwoa.cli import main; sys.exit(main(['--help']))"
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], cwd=cwd, env=_env(), check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def cold_warm(code, make_args, repeats: int, cwd: Path) -> dict:
    """Median over ``repeats`` of (cold: empty cache, warm: the cache the cold run filled)."""
    colds, warms = [], []
    for r in range(repeats):
        cache = Path(tempfile.mkdtemp(prefix="jiwoa-latency-cache-"))
        try:
            colds.append(run_case(code, make_args(r, "cold"), cache, cwd))
            warms.append(run_case(code, make_args(r, "warm"), cache, cwd))
        finally:
            shutil.rmtree(cache, ignore_errors=True)
    med = lambda runs, k: float(np.median([x[k] for x in runs if x.get(k) is not None])) \
        if any(x.get(k) is not None for x in runs) else None  # noqa: E731
    keys = set().union(*(x.keys() for x in colds + warms)) - {"best_sha", "tiny_names"}
    return {"cold": {k: med(colds, k) for k in keys} | {"tiny_names": colds[0]["tiny_names"]},
            "warm": {k: med(warms, k) for k in keys} | {"tiny_names": warms[0]["tiny_names"]},
            "same_result": len({x.get("best_sha") for x in colds + warms}) == 1,
            "runs": repeats}


def crossover(counts=(50, 500, 2000, 5000), repeats: int = 3) -> list[dict]:
    """Compile and run seconds of IWOA on F1 at the fast and full levels, in this process."""
    import jax

    import jiwoa
    from jiwoa import compilation, core
    opt = jiwoa.algorithms.get("iwoa").make(30, 500)
    problem, params = core.prepare(opt, jiwoa.problems.get("F1"), None, "float32")
    jax.jit(lambda x: x + 1)(1.0)  # LLVM start-up outside the timings
    rows = []
    for n in counts:
        keys = core.trial_keys(0, n)
        row = {"trials": n, "auto": compilation.choose_level(
            "auto", "population", core.batch_work(opt, problem, n))}
        compiled = {}
        for name, level in (("fast", compilation.FAST_LEVEL), ("full", compilation.FULL_LEVEL)):
            compiled[name], info = core.run_batch_program.compile(level, opt, keys, problem,
                                                                  params)
            row[f"{name}_compile"] = info.seconds
            jax.block_until_ready(compiled[name](keys, problem, params))
        times = {"fast": [], "full": []}
        for _ in range(repeats):   # interleaved rounds: a change of load hits both
            for name in times:
                t = time.perf_counter()
                jax.block_until_ready(compiled[name](keys, problem, params))
                times[name].append(time.perf_counter() - t)
        for name in times:
            row[f"{name}_run"] = float(np.median(times[name]))
        row["run_ratio"] = float(np.median(np.array(times["fast"]) / np.array(times["full"])))
        rows.append(row)
        print(f"  {n} trials: fast compile {row['fast_compile']:.2f} s run {row['fast_run']:.3f} s;"
              f" full compile {row['full_compile']:.2f} s run {row['full_run']:.3f} s; "
              f"fast/full run {row['run_ratio']:.3f}; auto -> level {row['auto']}", flush=True)
    return rows


def _fmt(x, digits=2):
    return "-" if x is None else f"{x:.{digits}f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=None,
                    help="cold/warm pairs per case (default 2; --quick 1)")
    ap.add_argument("--skip-reproduce", action="store_true")
    ap.add_argument("--skip-mealpy", action="store_true")
    ap.add_argument("--skip-plans", action="store_true", help="no (b) rows")
    ap.add_argument("--skip-crossover", action="store_true",
                    help="no crossover of the XLA levels (measured in this process)")
    ap.add_argument("--root", default=None,
                    help="run every case against the jiwoa of this checkout (PYTHONPATH), e.g. "
                         "a git worktree of the revision to compare with")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args()
    global ROOT_OVERRIDE
    ROOT_OVERRIDE = None if args.root is None else str(Path(args.root).resolve())
    repeats = args.repeats or (1 if args.quick else 2)
    work = Path(tempfile.mkdtemp(prefix="jiwoa-latency-"))
    results = {}
    try:
        print("(0) jiwoa --help ...", flush=True)
        results["help"] = help_seconds(work)
        print(f"  median {results['help']:.3f} s", flush=True)
        print("(a) README minimize example ...", flush=True)
        mealpy = [] if args.skip_mealpy else ["--mealpy"]
        results["minimize"] = cold_warm(MINIMIZE, lambda r, phase: mealpy if phase == "cold"
                                        else [], repeats, work)
        a = results["minimize"]
        print(f"  cold first call {a['cold']['first_call']:.2f} s (compile "
              f"{a['cold']['first_compile']:.2f}), warm first call {a['warm']['first_call']:.2f} s"
              f", second call {a['cold']['second_call']:.3f} s; mealpy one trial "
              f"{_fmt(a['cold'].get('mealpy_one_trial'), 3)} s", flush=True)
        small = ["--trials", "5", "--steps", "20"] if args.quick else []
        for name in () if args.skip_plans else ("plan_2d", "plan_3d", "plan_terrain",
                                                   "plan_warehouse"):
            print(f"(b) jiwoa plan {name} ...", flush=True)
            results[name] = cold_warm(
                CLI, lambda r, phase, n=name: ["plan", "--config", str(ROOT / "configs" / f"{n}.toml"),
                                               "--out", str(work / f"{n}-{r}-{phase}"), *small],
                repeats, work)
            print(f"  cold {results[name]['cold']['process_wall']:.1f} s, warm "
                  f"{results[name]['warm']['process_wall']:.1f} s", flush=True)
        if not args.quick:
            print("(c) jiwoa bench table42 ...", flush=True)
            results["table42"] = cold_warm(
                CLI, lambda r, phase: ["bench", "--config", str(ROOT / "configs" / "table42.toml"),
                                       "--out", str(work / f"t42-{r}-{phase}")], repeats, work)
            print(f"  cold {results['table42']['cold']['process_wall']:.1f} s, warm "
                  f"{results['table42']['warm']['process_wall']:.1f} s", flush=True)
            if not args.skip_reproduce:
                print("(d) jiwoa reproduce --quick ...", flush=True)
                results["reproduce"] = cold_warm(
                    CLI, lambda r, phase: ["reproduce", "--quick", "--out",
                                           str(work / f"rep-{r}-{phase}")], 1, work)
                print(f"  cold {results['reproduce']['cold']['process_wall']:.1f} s, warm "
                      f"{results['reproduce']['warm']['process_wall']:.1f} s", flush=True)
            if not args.skip_crossover:
                print("crossover of the levels (IWOA, F1 30-D x 30 x 500 steps) ...", flush=True)
                results["crossover"] = crossover()
    finally:
        shutil.rmtree(work, ignore_errors=True)

    # ---- table
    print()
    print(f"Latency, median of {repeats} cold/warm pair(s) per case (reproduce: 1); seconds. "
          "wall = the whole process including Python start-up; compile = trace + lower + XLA "
          "compile or cache load; other = running + host work.")
    print()
    print("| case | cold wall | cold import | cold trace+lower | cold XLA | cold other | "
          "programs (large / tiny) | warm wall | warm trace+lower | warm XLA | warm other | "
          "loaded warm |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, r in results.items():
        if name in ("crossover", "help"):
            continue
        c, w = r["cold"], r["warm"]
        print(f"| {name} | {c['process_wall']:.1f} | {c['import']:.1f} | {c['trace']:.1f} | "
              f"{c['xla']:.1f} | {c['other']:.1f} | {c['programs_large']:.0f} / "
              f"{c['programs_tiny']:.0f} | {w['process_wall']:.1f} | {w['trace']:.1f} | "
              f"{w['xla']:.1f} | {w['other']:.1f} | {w['cache_hits']:.0f} |")
    print()
    print(f"jiwoa --help: {results['help']:.3f} s (median of 5 new processes).")
    for name, r in results.items():
        if name not in ("crossover", "help") and r["cold"].get("tiny_names"):
            print(f"tiny programs of {name} (cold): {r['cold']['tiny_names']}")
    print("trace+lower and XLA are summed over threads: with compile-ahead "
          "(jiwoa.pipeline) they overlap the runs, so 'other' (wall - import - trace+lower "
          "- XLA) is a lower bound of run + host time.")
    a = results["minimize"]
    print()
    print(f"README example, the call itself: cold {a['cold']['first_call']:.2f} s (of which "
          f"compile {a['cold']['first_compile']:.2f} s), warm (new process, cache) "
          f"{a['warm']['first_call']:.2f} s, a second call in the same process "
          f"{a['cold']['second_call']:.3f} s; same 50 results in every run: {a['same_result']}."
          + (f" mealpy OriginalWOA, same problem: {a['cold']['mealpy_one_trial']:.2f} s for one "
             f"trial, {50 * a['cold']['mealpy_one_trial']:.1f} s for 50 one after the other."
             if a["cold"].get("mealpy_one_trial") else ""))
    if "crossover" in results:
        print()
        print("| trials | fast compile | fast run | full compile | full run | fast/full run | "
              "auto picks |")
        print("|---|---|---|---|---|---|---|")
        for row in results["crossover"]:
            print(f"| {row['trials']} | {row['fast_compile']:.2f} | {row['fast_run']:.3f} | "
                  f"{row['full_compile']:.2f} | {row['full_run']:.3f} | {row['run_ratio']:.3f} | "
                  f"{'full' if row['auto'] == 3 else 'fast'} |")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
