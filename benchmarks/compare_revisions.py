"""Every algorithm's step before and after a change: this checkout against a git revision.

    python benchmarks/compare_revisions.py --base REV [--regime a|b|both] [--rounds 4]
        [--repeats 3] [--trials 1000] [--algorithms iwoa,pso,...]

The base revision is checked out into a temporary ``git worktree`` (removed at the end). Each
round runs one child process per tree (this checkout, then the base; the order alternates
between rounds, so a change of the machine's load falls on both alike); a child compiles every
algorithm's batched program (``core.run_batch_program`` at the XLA level jiwoa's
``compile="auto"`` picks, ``diagnostics=False`` where the algorithm has it), runs it once to
warm up, then times ``--repeats`` runs of every program round robin and keeps each program's
minimum (a single run of a program under a second moved by +-20% between processes). Reported
per algorithm: the median over rounds of each tree's minimum run seconds, ms per trial (regime
A), new / base speed-up, and whether the final states agree bit for bit (a sha256 of every
trial's final positions, fitness and best, computed by each child).

* Regime A: F1 (sphere) 30-D on [-100, 100]^30, population 30, 500 steps, ``--trials`` trials
  (1,000 by default; the issue's figures are at 5,000, which multiplies the run time by 5).
* Regime B: one trial, population 4,096, 100-D, ``--steps-b`` steps (20 by default: the base's
  ACO_R took over a second per step there).

float32 throughout. The child is this same file with ``--child``; it imports jiwoa from the
tree named by ``--root``.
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

HERE = Path(__file__).resolve().parent
ALGORITHMS = ("iwoa", "woa", "pso", "ga", "iga", "abc", "iabc", "aco", "lattice")
REGIMES = {"a": {"pop": 30, "dims": 30, "steps": 500},
           "b": {"pop": 4096, "dims": 100, "trials": 1}}


def child(root: str, regime: str, algorithms: list[str], trials: int, steps: int,
          repeats: int) -> None:
    sys.path.insert(0, root)
    import jax
    import numpy as np

    import jiwoa
    from jiwoa import compilation, core
    from jiwoa.problems.functions import sphere

    shape = dict(REGIMES[regime])
    shape.setdefault("trials", trials)
    shape.setdefault("steps", steps)
    pop, dims, steps, trials = (shape[k] for k in ("pop", "dims", "steps", "trials"))
    out = {"jiwoa": jiwoa.__file__, "rows": {}}
    programs = {}
    for name in algorithms:
        spec = jiwoa.algorithms.get(name)
        options = {"diagnostics": False} if "diagnostics" in spec.config_fields else {}
        opt = spec.make(pop, steps, **options)
        problem = jiwoa.Problem(sphere, np.full(dims, -100.0, np.float32),
                                np.full(dims, 100.0, np.float32), name="sphere")
        problem, params = core.prepare(opt, problem, None, "float32")
        keys = core.trial_keys(0, trials)
        level = compilation.choose_level("auto", "population",
                                         core.batch_work(opt, problem, trials))
        compiled, _ = core.run_batch_program.compile(level, opt, keys, problem, params)
        state, _ = jax.block_until_ready(compiled(keys, problem, params))  # warm-up
        digest = hashlib.sha256()
        for leaf in (state.positions, state.fitness, state.best_position, state.best_fitness):
            digest.update(np.asarray(leaf).tobytes())
        programs[name] = (compiled, keys, problem, params)
        out["rows"][name] = {"times": [], "sha": digest.hexdigest()[:16],
                             "median_best": float(np.median(np.asarray(state.best_fitness)))}
    for _ in range(repeats):  # round robin over the algorithms
        for name, (compiled, keys, problem, params) in programs.items():
            start = time.perf_counter()
            jax.block_until_ready(compiled(keys, problem, params))
            out["rows"][name]["times"].append(time.perf_counter() - start)
    for row in out["rows"].values():
        row["s"] = min(row["times"])
    print("RESULT " + json.dumps(out))


def run_child(root: Path, regime: str, algorithms, trials: int, steps: int,
              repeats: int) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--root", str(root),
           "--regime", regime, "--algorithms", ",".join(algorithms), "--trials", str(trials),
           "--steps-b", str(steps), "--repeats", str(repeats)]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=root)
    if done.returncode:
        sys.exit(f"child failed in {root}:\n{done.stderr[-3000:]}")
    line = [x for x in done.stdout.splitlines() if x.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", help="git revision to compare against (required)")
    ap.add_argument("--regime", choices=("a", "b", "both"), default="both")
    ap.add_argument("--rounds", type=int, default=4,
                    help="child processes per tree (even: each tree goes first equally often)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="timed runs of every program within a child (its minimum is kept)")
    ap.add_argument("--trials", type=int, default=1000, help="trials of regime A")
    ap.add_argument("--steps-b", type=int, default=20, help="steps of regime B")
    ap.add_argument("--algorithms", default=",".join(ALGORITHMS))
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--root", help=argparse.SUPPRESS)
    args = ap.parse_args()
    algorithms = args.algorithms.split(",")
    if args.child:
        child(args.root, args.regime, algorithms, args.trials, args.steps_b, args.repeats)
        return
    if not args.base:
        ap.error("--base REV is required")
    repo = HERE.parent
    rev = subprocess.run(["git", "rev-parse", "--short", args.base], cwd=repo, check=True,
                         capture_output=True, text=True).stdout.strip()
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repo, check=True,
                          capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                           capture_output=True, text=True).stdout.strip()
    print(f"compare_revisions: this checkout ({head}{' + uncommitted changes' if dirty else ''})"
          f" against {rev}; {os.cpu_count()} CPU cores; load: {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        base_root = Path(tmp) / "base"
        subprocess.run(["git", "worktree", "add", "--detach", "--quiet", str(base_root), rev],
                       cwd=repo, check=True)
        try:
            for regime in ("a", "b") if args.regime == "both" else (args.regime,):
                times = {"new": [], "base": []}
                results = {}
                for r in range(args.rounds):
                    order = (("new", repo), ("base", base_root))
                    for tree, root in order if r % 2 == 0 else order[::-1]:
                        res = run_child(root, regime, algorithms, args.trials, args.steps_b,
                                        args.repeats)
                        times[tree].append(res["rows"])
                        results[tree] = res["rows"]
                    print(f"  regime {regime.upper()} round {r + 1}/{args.rounds} done; load "
                          f"{os.getloadavg()[0]:.2f}", flush=True)
                report(regime, algorithms, times, results, args, rev)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base_root)], cwd=repo)


def report(regime, algorithms, times, results, args, rev) -> None:
    import numpy as np
    trials = args.trials if regime == "a" else 1
    steps = REGIMES["a"]["steps"] if regime == "a" else args.steps_b
    shape = REGIMES[regime]
    print(f"\n### Regime {regime.upper()}: population {shape['pop']}, {shape['dims']}-D, "
          f"{steps} steps, {trials} trial(s), float32; median over {args.rounds} rounds of the "
          f"minimum of {args.repeats} runs\n")
    unit = "ms / trial" if trials > 1 else "ms / step"  # B: the run (init included) / steps
    print(f"| algorithm | base s | new s | base {unit} | new {unit} | speed-up | "
          f"final states bit for bit | median final best, base / new |")
    print("|---|---|---|---|---|---|---|---|")
    for name in algorithms:
        base = float(np.median([t[name]["s"] for t in times["base"]]))
        new = float(np.median([t[name]["s"] for t in times["new"]]))
        per = (lambda s: 1e3 * s / trials) if trials > 1 else (lambda s: 1e3 * s / steps)
        same = results["new"][name]["sha"] == results["base"][name]["sha"]
        print(f"| {name} | {base:.3f} | {new:.3f} | {per(base):.3f} | {per(new):.3f} | "
              f"{base / new:.2f}x | {'yes' if same else 'NO'} | "
              f"{results['base'][name]['median_best']:.4g} / "
              f"{results['new'][name]['median_best']:.4g} |")
    print(f"\n(base = {rev}; speed-up = base s / new s)")


if __name__ == "__main__":
    main()
