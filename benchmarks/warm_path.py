"""The warm path: what a run costs with the store of exported programs, with the XLA cache alone,
and cold.

    python benchmarks/warm_path.py [--config configs/table41.toml] [--trials 5] [--steps N]

Four fresh processes share one temporary cache folder and one copy of the package (so that
edits of the checkout while they run change nothing), each running ``jiwoa bench`` on the
config (``--compile fast``, so that every arm compiles at the same level):

1. cold, store on: every program is traced, exported, compiled; both stores are written;
2. warm, store on: programs come from ``exported/`` (no tracing) and XLA's cache;
3. cold, store off (``JIWOA_PROGRAM_STORE=off``): today's traced path; its XLA programs are keyed
   by the traced module, so they are compiled and written anew;
4. warm, store off: traced and lowered again, then loaded from XLA's cache.

For each: the seconds of JAX's monitoring duration events, summed over the process
(``/jax/core/compile/jaxpr_trace_duration``: tracing Python to a jaxpr;
``jaxpr_to_mlir_module_duration``: lowering to StableHLO; ``backend_compile_duration``: XLA
compiling or loading from its cache), the persistent-cache hits and misses, the store's counts,
the programs' ``compile_seconds`` summed over the cells' arms, the wall time of ``main()`` and of
the whole process. The results of runs 1-4 are compared bit for bit (the cells' final errors and
curves).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import jax
events = {}
def on_duration(event, seconds, **kwargs):
    name = event.rsplit("/", 1)[-1]
    n, s = events.get(name, (0, 0.0))
    events[name] = (n + 1, s + seconds)
jax.monitoring.register_event_duration_secs_listener(on_duration)
from jiwoa import cli, compilation, program_store
t1 = time.perf_counter()
rc = cli.main(sys.argv[1:])
t2 = time.perf_counter()
print("@@" + json.dumps({"rc": rc, "events": events, "main_s": t2 - t1, "import_s": t1 - t0,
                         "cache": compilation.cache_counts(), "store": program_store.counts()}))
"""

PHASES = (("trace", "jaxpr_trace_duration"), ("lower", "jaxpr_to_mlir_module_duration"),
          ("compile", "backend_compile_duration"))


def run(label, src, cache, out, args, store):
    env = dict(os.environ, JIWOA_CACHE_DIR=str(cache), JAX_PLATFORMS="cpu", PYTHONPATH=str(src))
    env.pop("JIWOA_PROGRAM_STORE", None)
    if not store:
        env["JIWOA_PROGRAM_STORE"] = "off"
    config = str((ROOT / args.config).resolve())
    cmd = [sys.executable, "-c", CHILD, "bench", "--config", config, "--out", str(out),
           "--force", "--compile", "fast", "--trials", str(args.trials)]
    if args.steps:
        cmd += ["--steps", str(args.steps)]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=src)
    wall = time.perf_counter() - start
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("@@")]
    if proc.returncode != 0 or not lines:
        sys.exit(f"{label} failed:\n{proc.stderr[-3000:]}")
    row = json.loads(lines[-1][2:])
    row["label"], row["wall_s"] = label, wall
    results = json.loads((out / "results.json").read_text())
    row["compile_s"] = sum(c["compile_seconds"] for c in results["cells"])
    row["numbers"] = json.dumps([{k: v for k, v in c.items()
                                  if k not in ("compile_seconds", "run_seconds",
                                               "compile_source")}
                                 for c in results["cells"]], sort_keys=True)
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/table41.toml")
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--steps", type=int, default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="jiwoa-warm-path-") as tmp:
        tmp = Path(tmp)
        cache, src = tmp / "cache", tmp / "src"
        # the four processes run one copy of the package: an edit of the checkout while they
        # run must not change the code (and the store's key) between them
        shutil.copytree(ROOT / "jiwoa", src / "jiwoa",
                        ignore=shutil.ignore_patterns("__pycache__"))
        rows = [run("1 cold, store on", src, cache, tmp / "out1", args, store=True),
                run("2 warm, store on", src, cache, tmp / "out2", args, store=True),
                run("3 cold, store off", src, cache, tmp / "out3", args, store=False),
                run("4 warm, store off", src, cache, tmp / "out4", args, store=False)]
    print(f"jiwoa bench --config {args.config} --trials {args.trials}"
          + (f" --steps {args.steps}" if args.steps else "") + " --compile fast; seconds")
    head = (f"{'run':20s} {'trace':>6s} {'lower':>6s} {'compile':>8s} {'programs':>8s} "
            f"{'main':>6s} {'process':>7s}  XLA cache hits/misses  store")
    print(head)
    for r in rows:
        ev = {name: r["events"].get(event, (0, 0.0)) for name, event in PHASES}
        programs = r["compile_s"]
        store = r["store"]
        print(f"{r['label']:20s} {ev['trace'][1]:6.2f} {ev['lower'][1]:6.2f} "
              f"{ev['compile'][1]:8.2f} {programs:8.2f} {r['main_s']:6.2f} {r['wall_s']:7.2f}  "
              f"{r['cache']['hits']:4d}/{r['cache']['misses']:<4d}               "
              f"traced {store['traced']}, loaded {store['loaded']}, written {store['written']}")
    same = all(r["numbers"] == rows[0]["numbers"] for r in rows)
    print("programs: the cells' compile_s summed (each arm's program once); main: cli.main() "
          "in the process; process: the whole child, Python and JAX start-up included")
    print("numbers of the four runs bit for bit the same:", same)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
