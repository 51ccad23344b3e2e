"""Every benchmark in one command; writes ``benchmarks/RESULTS.md``.

    python benchmarks/run_all.py [--out benchmarks/RESULTS.md] [--quick] [--skip-mealpy]
                                 [--trials 50,500,5000] [--mealpy-trials 3]

Sections (each measured in this run, on this machine):

1. **Algorithms** (in this process): every population algorithm on F1 (30-D sphere, population
   30, 500 steps, float32, ``diagnostics=False`` where the algorithm has it): compile seconds,
   then (after a warm-up) the median wall time of 3 executions at each ``--trials`` count (one
   at 5,000 trials and more), milliseconds per trial
   and trials per second, in the layout ``run_trials`` picks (blocks of trials from 2 blocks
   up, ``jiwoa.core.block_trials``). Wall time should grow linearly with the trial count once the batch
   fills the machine; the table prints the ratio of each step to the linear prediction.
2. **mealpy** (when installed: ``pip install -e '.[bench]'``): WOA, PSO, GA, ABC and ACO_R
   (``OriginalWOA``, ``OriginalPSO``, ``BaseGA``, ``OriginalABC``, ``OriginalACOR``) on the same
   work, one trial at a time, ``--mealpy-trials`` trials each; the ratio is mealpy's median
   seconds per trial over jiwoa's at the largest trial count.
3. **Scripts** (each in a subprocess, its peak resident memory read from its own ``VmHWM``):
   the full Table 4.2 (``table42.py``), warehouse path planning (``plan_warehouse.py``), the quadrotor
   rollouts and their gradient (``rollout.py``) and IWOA/WOA throughput in float32 and float64
   (``throughput.py``), cold and warm latency (``latency.py``: the README example,
   ``jiwoa plan`` of each scene, ``jiwoa bench`` Table 4.2, ``jiwoa reproduce --quick``), the
   compile time of every program (``compile_breakdown.py``) and host objectives against mealpy
   (``host_objective.py``: a NumPy Rosenbrock in ``objective="numpy"``, ``"python"`` and
   ``"jax"`` mode beside mealpy's ``OriginalWOA``, and a simulator that sleeps 1 ms per call)
   the scaling of time per trial and peak memory up to 500,000 trials (``scaling.py``), the
   batch layout study (``layout.py``), one big population (``big_population.py``) and jiwoa
   against its JAX peer evosax (``peers.py``: PSO, GA against SimpleGA, evosax's DE alone, on
   many small trials and on one population of 4,096; evosax from the ``[peers]`` extra, the
   script says so and times jiwoa alone without it); their output is quoted whole.

``--quick`` shrinks everything (trials 50,500; 1 mealpy trial; smaller script arguments) for a
smoke run; RESULTS.md says which mode produced it.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import jiwoa  # noqa: E402
from jiwoa import compilation, core, report  # noqa: E402
from throughput import MEALPY, POP, STEPS, time_mealpy_model  # noqa: E402  (same work)

ALGORITHMS = ("iwoa", "woa", "pso", "ga", "abc", "aco", "iabc", "iga")


def _build(name: str):
    spec = jiwoa.algorithms.get(name)
    options = {"diagnostics": False} if "diagnostics" in spec.config_fields else {}
    return spec.make(POP, STEPS, **options)


def time_algorithm(name: str, counts, repeats: int = 3) -> dict:
    opt = _build(name)
    problem, params = core.prepare(opt, jiwoa.problems.get("F1"), None, "float32")
    rows = {}
    compile_s = None
    for n in counts:
        # the level and the blocks of jiwoa's defaults (compile="auto", block="auto")
        level = compilation.choose_level("auto", "population", core.batch_work(opt, problem, n))
        block = core.block_trials(opt, problem, n)
        keys = core.trial_keys(0, -(-n // block) * block if block else n)
        if block:
            compiled, info = core.run_blocks_program.compile(level, opt, block, "full", keys,
                                                             problem, params)
        else:
            compiled, info = core.run_batch_program.compile(level, opt, keys, problem, params)
        if compile_s is None:
            compile_s = info.seconds
        state, _ = jax.block_until_ready(compiled(keys, problem, params))   # warm-up
        times = []
        for _ in range(repeats if n < 5000 else 1):   # one timed run of the largest batches
            start = time.perf_counter()
            jax.block_until_ready(compiled(keys, problem, params))
            times.append(time.perf_counter() - start)
        rows[n] = {"seconds": float(np.median(times)), "level": level,
                   "median_final": float(np.median(np.asarray(state.best_fitness)))}
    return {"compile_s": compile_s, "rows": rows}


PEAK = "__jiwoa_peak_kib__"
# Runs a benchmark script and, at its exit, prints the high-water mark of its resident set.
# VmHWM belongs to the process's own address space (new at exec), unlike ru_maxrss, which
# Linux carries over from the forking parent (every child would report this process's peak).
LAUNCHER = (
    "import atexit, runpy, sys\n"
    "def peak():\n"
    "    for line in open('/proc/self/status'):\n"
    "        if line.startswith('VmHWM:'):\n"
    f"            print('{PEAK}', line.split()[1], flush=True)\n"
    "atexit.register(peak)\n"
    "sys.argv = sys.argv[1:]\n"
    "runpy.run_path(sys.argv[0], run_name='__main__')\n")


def _self_peak_mib() -> float:
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_script(args, timeout: int = 1800) -> dict:
    """Run ``python ARGS`` to completion; its output, wall seconds and peak resident MiB."""
    start = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-c", LAUNCHER] + args, cwd=HERE.parent,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              timeout=timeout)
        out, code = proc.stdout, proc.returncode
    except subprocess.TimeoutExpired as err:
        out, code = (err.stdout or "") + f"\n(killed after {timeout} s)", "timeout"
        out = out if isinstance(out, str) else out.decode()
    peak = None
    kept = []
    for line in out.splitlines():
        if line.startswith(PEAK):
            peak = int(line.split()[1]) / 1024.0
        else:
            kept.append(line)
    return {"command": "python " + " ".join(args), "output": "\n".join(kept).rstrip(),
            "returncode": code, "seconds": time.perf_counter() - start, "peak_mib": peak}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(HERE / "RESULTS.md"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip-mealpy", action="store_true")
    ap.add_argument("--trials", default=None)
    ap.add_argument("--mealpy-trials", type=int, default=None)
    args = ap.parse_args()
    counts = [int(c) for c in (args.trials or ("50,500" if args.quick else "50,500,5000"))
              .split(",")]
    mealpy_trials = args.mealpy_trials or (1 if args.quick else 3)
    started = time.perf_counter()
    env = report.environment()
    command = "python benchmarks/run_all.py" + "".join(
        f" {a}" for a in sys.argv[1:])
    lines = ["# jiwoa benchmark results", "",
             f"Produced by `{command}` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
             f"{' (quick mode: smaller sizes)' if args.quick else ''}.", "",
             f"jiwoa {env['jiwoa']}, jax {env['jax']}, jaxlib {env['jaxlib']}, numpy "
             f"{env['numpy']}; {env['device']} x {env['num_devices']}; {os.cpu_count()} CPU "
             f"cores; {env['platform']}. The machine is shared: every time is a median, "
             "and ratios are taken between runs of the same process.", ""]

    # 1. algorithms
    print("algorithms ...", flush=True)
    algo = {}
    for name in ALGORITHMS:
        algo[name] = time_algorithm(name, counts)
        print(f"  {name}: compile {algo[name]['compile_s']:.1f} s, "
              + ", ".join(f"{n}: {r['seconds']:.3f} s" for n, r in algo[name]['rows'].items()),
              flush=True)
    big = counts[-1]
    lines += ["## 1. Every algorithm: F1 (30-D), population 30, 500 steps, float32", "",
              "Each batch is compiled at the XLA level jiwoa's default `compile=\"auto\"` "
              "picks for it (jiwoa.compilation: fast = 2 below an estimated 2 s of run, full = "
              "3 above; the level of each count is printed after its time). "
              "Compile: seconds to compile the batched program (first trial count). Per trial: "
              f"wall ms / trial at {big} trials. Scaling: wall time at each count divided by "
              f"(the {counts[0]}-trial time x count / {counts[0]}) (1.0 = linear; below 1: the "
              "smaller batch did not fill the machine).", ""]
    header = ["algorithm", "compile s"] + [f"{n} trials s" for n in counts] + [
        f"ms / trial @{big}", f"trials / s @{big}"] + [f"scaling {n}" for n in counts[1:]] + [
        f"median final @{big}"]
    rows = []
    for name, res in algo.items():
        r = res["rows"]
        base = r[counts[0]]["seconds"] / counts[0]
        rows.append([name.upper(), f"{res['compile_s']:.1f}"]
                    + [f"{r[n]['seconds']:.3f} ({compilation.level_name(r[n]['level'])})"
                       for n in counts]
                    + [f"{1e3 * r[big]['seconds'] / big:.3f}", f"{big / r[big]['seconds']:.0f}"]
                    + [f"{r[n]['seconds'] / (base * n):.2f}" for n in counts[1:]]
                    + [report.fmt(r[big]["median_final"])])
    lines += [report.markdown_table(header, rows), ""]

    # 2. mealpy
    if not args.skip_mealpy:
        print("mealpy ...", flush=True)
        mrows = []
        for name in MEALPY:
            m = time_mealpy_model(name, mealpy_trials)
            if m is None:
                mrows = None
                break
            ours = algo[name]["rows"][big]["seconds"] / big
            mrows.append([name.upper(), m["model"], f"{m['seconds_per_trial']:.3f}",
                          f"{1e3 * ours:.3f}", f"{m['seconds_per_trial'] / ours:.0f}x",
                          report.fmt(m["median_final"]),
                          report.fmt(algo[name]["rows"][big]["median_final"])])
            print(f"  {name}: {m['seconds_per_trial']:.3f} s / trial", flush=True)
        lines += ["## 2. Against mealpy on the same work", ""]
        if mrows is None:
            lines += ["mealpy is not installed (`pip install -e '.[bench]'`): not measured.", ""]
        else:
            lines += [f"mealpy runs one trial at a time ({mealpy_trials} trials, median s); jiwoa's "
                      f"time per trial is at {big} trials in one batch. Same function, "
                      "dimension, population and iterations; the algorithms' internals differ "
                      "(mealpy's GA and ACO_R are its own variants).", "",
                      report.markdown_table(["algorithm", "mealpy model", "mealpy s / trial",
                                             "jiwoa ms / trial", "jiwoa faster by",
                                             "mealpy median final", "jiwoa median final"],
                                            mrows), ""]

    # 3. scripts
    quick = args.quick
    scripts = [
        ("Full Table 4.2 (7 algorithms x 9 functions x 50 trials, float64)",
         ["benchmarks/table42.py"]),
        ("Warehouse path planning (50 plans per algorithm, pick tasks)",
         ["benchmarks/plan_warehouse.py", "--repeats", "2" if quick else "5",
          "--tasks", "20" if quick else "100"]),
        ("Quadrotor rollouts and their gradient (50 x 20 s at 500 Hz)",
         ["benchmarks/rollout.py", "--repeats", "3" if quick else "7"]
         + (["--seconds", "4"] if quick else [])),
        ("IWOA / WOA throughput, float32 and float64",
         ["benchmarks/throughput.py", "--trials", "50,450" if quick else "1,50,450,4500",
          "--repeats", "3", "--mealpy-trials", "1" if quick or args.skip_mealpy else "3"]),
        ("Latency: cold and warm first answers (README example, jiwoa plan, bench, reproduce)",
         ["benchmarks/latency.py"] + (["--quick"] if quick else [])
         + (["--skip-mealpy"] if args.skip_mealpy else [])),
        ("Compile time of every program at the fast and full levels",
         ["benchmarks/compile_breakdown.py"]),
        ("Host objectives (NumPy and Python functions) against mealpy",
         ["benchmarks/host_objective.py"] + (["--quick"] if quick else [])
         + (["--skip-mealpy"] if args.skip_mealpy else [])),
        ("Scaling in the number of trials: blocks against one vmap, peak memory",
         ["benchmarks/scaling.py"] + (["--quick"] if quick else [])),
        ("Batch layout: the trial axis leading against minor",
         ["benchmarks/layout.py"] + (["--trials", "500", "--steps", "100"] if quick else [])),
        ("One big population: vmap of one trial against the plain run",
         ["benchmarks/big_population.py"] + (["--shapes", "4096x100", "--steps", "50"]
                                             if quick else [])),
        ("Against evosax (JAX peer): PSO, GA / SimpleGA, DE; many trials and one big population",
         ["benchmarks/peers.py"] + (["--quick"] if quick else [])),
    ]
    if quick:
        scripts = scripts[1:]   # the full table takes about a minute even at its best
    lines += ["## 3. Benchmark scripts", "",
              "Each script runs in its own process; peak memory is that process's largest "
              "resident set (`VmHWM` of `/proc/<pid>/status`, read as it exits).", ""]
    summary, sections = [], []
    for title, cmd in scripts:
        print(f"{cmd[0]} ...", flush=True)
        res = run_script(cmd)
        summary.append([title, f"`{res['command']}`", f"{res['seconds']:.0f}",
                        "-" if res["peak_mib"] is None else f"{res['peak_mib']:.0f}",
                        "ok" if res["returncode"] == 0 else f"exit {res['returncode']}"])
        sections += [f"### {title}", "", f"`{res['command']}` ({res['seconds']:.0f} s wall "
                     f"including start-up and compilation):", "", "```", res["output"], "```",
                     ""]
    lines += [report.markdown_table(["benchmark", "command", "wall s", "peak MiB", "status"],
                                    summary), ""] + sections
    lines += [f"Total: {time.perf_counter() - started:.0f} s for this file. Peak resident "
              f"memory of this process (section 1 and 2): {_self_peak_mib():.0f} MiB.", ""]
    report.atomic_write_text(args.out, "\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
