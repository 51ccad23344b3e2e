"""jiwoa against its JAX peer evosax (and mealpy, NumPy) on F1 (sphere), float32, in one process.

    python benchmarks/peers.py [--regime a|b|both] [--trials 5000] [--repeats 3] [--quick]
                               [--mealpy-steps-b 5] [--skip-mealpy]

Two regimes, both on the sphere sum_i x_i^2 over the box [-100, 100]^D (F1's box in
``jiwoa.problems``, used by both libraries for the initial population):

* A, "many trials": 30-D, population 30, 500 steps, ``--trials`` (5,000) independent trials.
  jiwoa: its batched program ``core.run_batch_program`` (jit(vmap(run)) as ``run_trials`` and
  ``throughput.py`` use it), compiled ahead of time at the XLA level jiwoa's default
  ``compile="auto"`` picks, ``diagnostics=False`` where the algorithm has it.
  evosax: jit(vmap over trials) of one full run written as a ``lax.scan`` over
  ask / evaluate / tell, the sphere evaluated inside the scan.
* B, "one big population": population 4,096, 100-D, 200 steps, 1 trial; the same two programs
  with one trial (jiwoa's Problem built as ``jiwoa.Problem(sphere, lower, upper)``).

Rows: jiwoa ``pso`` against evosax ``PSO``, and jiwoa ``pso`` with ``coefficients="scalar"``
(one r1, r2 per particle, evosax's draws; still with jiwoa's clamp and walls) against it too;
jiwoa ``ga`` against evosax ``SimpleGA``; evosax
``DE`` alone (jiwoa has no DE); jiwoa ``iwoa`` and ``woa`` alone for reference. Every program
is compiled first (compile seconds reported apart: jiwoa's ``lower().compile()`` at its level,
evosax's ``jax.jit(...).lower().compile()`` at JAX's default level), run once to warm up, then
timed in ``--repeats`` interleaved rounds (each round runs every row once), so a change in
the machine's load falls on every row alike. Reported per row: the median run seconds (and the
minimum), evaluations per second = trials x population x steps / median run s (the initial
population's evaluations are left out of the count on both sides), ms per trial (A) and the
median over trials of the final best-so-far value, so that a faster run which does less or
worse work shows. Per pair and regime: jiwoa evals/s over evosax evals/s, against the target of
issue 16 (>= 1.3x).

What differs in the work (read from evosax 0.3.2's source,
``evosax/algorithms/population_based/{pso,simple_ga,differential_evolution}.py``):

* Initialisation: evosax's population-based ``init(key, population, fitness, params)`` takes
  the initial population and its fitness from the caller; here it is uniform on
  [-100, 100]^D, like jiwoa's. Neither ``ask`` clips to the box: evosax searches the whole of
  R^D after the first step (harmless on the sphere, whose minimum is inside).
* PSO: evosax draws ONE r1 and ONE r2 per particle per step, shared over the dimensions
  (``r1, r2 = jax.random.uniform(key, (2,))``, "Sharing r1, r2 across dimensions seems more
  robust"), with a constant inertia 0.75, c1 = 1.5, c2 = 2.0, zero initial velocities, no
  velocity clamp and no box handling; the global best is taken from the personal bests in
  ``ask``. jiwoa's PSO is the canonical one: r1, r2 per particle AND per dimension, inertia
  0.9 -> 0.4, c1 = c2 = 2, velocity clamp 0.2 of the box width, positions clipped to the box
  with the clipped velocity components reset to 0. evosax's draws are N x 2 uniforms per step,
  jiwoa's 2 N D.
* GA: evosax's SimpleGA (Such et al. 2017) keeps the best half (elite_ratio 0.5), draws both
  parents uniformly from it (``jax.random.choice`` with a mask), crossover_rate 0.0 by default
  (the child is parent 1), then adds N(0, std^2) to every gene with std = 1.0 (constant
  schedule); the children replace the whole population (the best-so-far lives only in the
  archive). One argsort, two weighted choices and N D normals per step. jiwoa's GA is the
  customary real-coded one: binary tournaments, SBX (pc 0.9, eta 20), polynomial mutation
  (pm = 1/D, eta 20), clipping to the box and 2 elites: more work per child.
* DE (evosax only): best/1/bin by default (elitism True, F = 0.8, CR = 0.9, one difference
  vector). Each member draws its indices with ``jax.random.choice`` over the whole population
  with a probability vector (a Gumbel top-k for b, c without replacement, plus a cumulative
  sum for the base vector, which is computed and then discarded when elitism is on), so its cost
  per step grows as N^2: noticeable at population 4,096.
* Per step evosax also computes its metrics dictionary in ``tell`` (discarded here, so XLA
  removes it) and maps NaN fitness to +inf; jiwoa records a small per-step trace (best-so-far,
  mean fitness and a schedule value such as PSO's inertia; ``diagnostics=False`` where the
  algorithm has that option: IWOA, WOA).

mealpy (the NumPy library, ``pip install -e '.[bench]'``) runs its ``OriginalPSO`` and ``BaseGA``
beside them with their default coefficients, one trial per round on the point function
``sum(x * x)`` (mealpy evaluates one point per call); its rows are seconds per ONE trial. In
regime B it runs ``--mealpy-steps-b`` steps (5) of the 200, and its time per trial is
extrapolated to 200 steps from the measured rate (initialisation included in the rate, so the
extrapolation leans slow by the cost of one population's set-up); the row says so. Its final
values are those of the shorter run.

evosax's default hyperparameters are used throughout (they are sensible for the sphere; its
SimpleGA's mutation std 1.0 is small against a box of width 200, which the median final value
shows). evosax is optional (``pip install -e '.[peers]'``); without it the script prints jiwoa's
rows and says so.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jiwoa  # noqa: E402
from jiwoa import compilation, core, report  # noqa: E402
from jiwoa.problems.functions import sphere  # noqa: E402

LOWER, UPPER = -100.0, 100.0   # F1's box (jiwoa.problems.functions.SPECS["F1"])
TARGET = 1.3                   # issue 16: jiwoa evals/s >= 1.3x evosax's on the same work

REGIMES = {
    "a": {"title": "A, many trials", "pop": 30, "dims": 30, "steps": 500, "trials": 5000},
    "b": {"title": "B, one big population", "pop": 4096, "dims": 100, "steps": 200,
          "trials": 1},
}
QUICK = {
    "a": {"pop": 30, "dims": 30, "steps": 100, "trials": 200},
    "b": {"pop": 1024, "dims": 50, "steps": 100, "trials": 1},
}
# (label, library, algorithm, jiwoa config options, the evosax row a jiwoa row is compared with)
ROWS = [("jiwoa pso", "jiwoa", "pso", {}, "evosax PSO"),
        ("jiwoa pso, scalar r1 r2 (evosax's draws)", "jiwoa", "pso",
         {"coefficients": "scalar"}, "evosax PSO"),
        ("evosax PSO", "evosax", "PSO", {}, None),
        ("jiwoa ga", "jiwoa", "ga", {}, "evosax SimpleGA"),
        ("evosax SimpleGA", "evosax", "SimpleGA", {}, None),
        ("evosax DE (no jiwoa DE)", "evosax", "DifferentialEvolution", {}, None),
        ("mealpy OriginalPSO", "mealpy", "PSO", {}, None),
        ("mealpy BaseGA", "mealpy", "GA", {}, None),
        ("jiwoa iwoa (reference)", "jiwoa", "iwoa", {}, None),
        ("jiwoa woa (reference)", "jiwoa", "woa", {}, None)]


def evosax_version():
    try:
        from importlib.metadata import version
        import evosax  # noqa: F401
        return version("evosax")
    except Exception:   # not installed, or it fails to import with this jax
        return None


def build_jiwoa(name: str, pop: int, dims: int, steps: int, trials: int, **options):
    """jiwoa's compiled batch for ``trials`` trials: ``(run, compile_s, level)``; ``run()``
    returns the final best value of each trial."""
    spec = jiwoa.algorithms.get(name)
    if "diagnostics" in spec.config_fields:
        options = {"diagnostics": False, **options}
    opt = spec.make(pop, steps, **options)
    problem = jiwoa.Problem(sphere, np.full(dims, LOWER, np.float32),
                            np.full(dims, UPPER, np.float32), name="sphere")
    problem, params = core.prepare(opt, problem, None, "float32")
    keys = core.trial_keys(0, trials)
    # the level of jiwoa's default compile="auto" for this batch (jiwoa.compilation)
    level = compilation.choose_level("auto", "population", core.batch_work(opt, problem, trials))
    compiled, info = core.run_batch_program.compile(level, opt, keys, problem, params)

    def run():
        state, _ = compiled(keys, problem, params)
        return state.best_fitness

    return run, info.seconds, compilation.level_name(level)


def build_evosax(name: str, pop: int, dims: int, steps: int, trials: int):
    """evosax's ``name`` as jit(vmap over trials) of a ``lax.scan`` of ask / evaluate / tell:
    ``(run, compile_s, "jax default")``."""
    from evosax import algorithms as ea
    cls = getattr(ea, name)
    es = cls(population_size=pop, solution=jnp.zeros(dims, jnp.float32))
    params = es.default_params

    def one_trial(key):
        k_pop, k_init, k_run = jax.random.split(key, 3)
        x0 = jax.random.uniform(k_pop, (pop, dims), jnp.float32, LOWER, UPPER)
        state = es.init(k_init, x0, jnp.sum(x0 * x0, axis=-1), params)

        def body(state, key):
            k_ask, k_tell = jax.random.split(key)
            x, state = es.ask(k_ask, state, params)
            fitness = jnp.sum(x * x, axis=-1)   # the sphere, evaluated inside the scan
            state, _ = es.tell(k_tell, x, fitness, state, params)
            return state, None

        state, _ = jax.lax.scan(body, state, jax.random.split(k_run, steps))
        return state.best_fitness

    keys = jax.random.split(jax.random.key(0), trials)
    start = time.perf_counter()
    compiled = jax.jit(jax.vmap(one_trial)).lower(keys).compile()
    compile_s = time.perf_counter() - start
    return (lambda: compiled(keys)), compile_s, "jax default"


def build_mealpy(name: str, pop: int, dims: int, steps: int):
    """One mealpy trial per call (``OriginalPSO`` or ``BaseGA``, default coefficients) on the
    point function ``sum(x * x)``: ``(run, 0.0, "NumPy")``; ``run()`` returns ``[best]``."""
    from mealpy import FloatVar
    from mealpy.evolutionary_based.GA import BaseGA
    from mealpy.swarm_based.PSO import OriginalPSO
    model_type = {"PSO": OriginalPSO, "GA": BaseGA}[name]
    problem = {"obj_func": lambda x: float(np.sum(x * x)),
               "bounds": FloatVar(lb=[LOWER] * dims, ub=[UPPER] * dims), "minmax": "min",
               "log_to": None}
    seeds = iter(range(1_000_000))

    def run():
        best = model_type(epoch=steps, pop_size=pop).solve(problem, seed=next(seeds))
        return np.asarray([best.target.fitness])

    return run, 0.0, "NumPy"


def mealpy_version() -> str:
    try:
        from importlib.metadata import version
        return version("mealpy")
    except Exception:
        return "not installed"


def have_mealpy() -> bool:
    try:
        import mealpy  # noqa: F401
        return True
    except Exception:
        return False


def measure(regime: dict, repeats: int, have_evosax: bool, mealpy_steps: int | None) -> list[dict]:
    pop, dims, steps, trials = (regime[k] for k in ("pop", "dims", "steps", "trials"))
    rows = []
    for label, lib, name, options, versus in ROWS:
        if (lib == "evosax" and not have_evosax) or (lib == "mealpy" and mealpy_steps is None):
            continue
        run_steps, run_trials = steps, trials
        if lib == "jiwoa":
            run, compile_s, level = build_jiwoa(name, pop, dims, steps, trials, **options)
        elif lib == "evosax":
            run, compile_s, level = build_evosax(name, pop, dims, steps, trials)
        else:
            run_steps, run_trials = min(steps, mealpy_steps), 1
            run, compile_s, level = build_mealpy(name, pop, dims, run_steps)
            label += " (1 trial per run" + (
                f"; {run_steps} of {steps} steps, per-trial time extrapolated)"
                if run_steps < steps else ")")
        # warm-up (compiled programs); mealpy has nothing to warm, its finals come from the rounds
        best = np.asarray(jax.block_until_ready(run())) if lib != "mealpy" else None
        rows.append({"label": label, "lib": lib, "versus": versus, "run": run, "level": level,
                     "steps": run_steps, "trials": run_trials, "finals": [],
                     "compile_s": compile_s, "times": [],
                     "median_final": None if best is None else float(np.median(best))})
        print(f"  compiled {label}: {compile_s:.2f} s", flush=True)
    for r in range(repeats):   # interleaved rounds: every row once per round
        for row in rows:
            start = time.perf_counter()
            out = jax.block_until_ready(row["run"]())
            row["times"].append(time.perf_counter() - start)
            if row["lib"] == "mealpy":
                row["finals"].extend(np.asarray(out).tolist())
        print(f"  round {r + 1}/{repeats}: " + ", ".join(
            f"{row['label'].split(' (')[0]} {row['times'][-1]:.3f} s" for row in rows), flush=True)
    for row in rows:
        if row["median_final"] is None:
            row["median_final"] = float(np.median(row["finals"]))
        row["run_s"] = float(np.median(row["times"]))
        row["min_s"] = float(np.min(row["times"]))
        row["evals_per_s"] = row["trials"] * pop * row["steps"] / row["run_s"]
        row["ms_per_trial"] = 1e3 * row["run_s"] / row["trials"] * steps / row["steps"]
        del row["run"]
    return rows


def print_regime(key: str, regime: dict, rows: list[dict], repeats: int) -> None:
    pop, dims, steps, trials = (regime[k] for k in ("pop", "dims", "steps", "trials"))
    print(f"\n### Regime {regime['title']}: population {pop}, {dims}-D, {steps} steps, "
          f"{trials} trial(s), float32, median of {repeats} interleaved rounds\n")
    header = ["row", "XLA level", "compile s", "run s (median)", "run s (min)", "evals / s"]
    header += ["ms / trial (full run)"]
    header += ["median final best" if trials > 1 else "final best"]
    table = []
    for row in rows:
        cells = [row["label"], row["level"], f"{row['compile_s']:.2f}", f"{row['run_s']:.3f}",
                 f"{row['min_s']:.3f}", f"{row['evals_per_s']:.3g}"]
        cells += [f"{row['ms_per_trial']:.3f}"]
        cells += [report.fmt(row["median_final"])]
        table.append(cells)
    print(report.markdown_table(header, table))
    print()
    by_label = {row["label"]: row for row in rows}
    for ours in rows:
        theirs = by_label.get(ours["versus"])
        if theirs is not None:
            ratio = ours["evals_per_s"] / theirs["evals_per_s"]
            print(f"regime {key.upper()}, {ours['label']} / {theirs['label']} evals/s: "
                  f"{ratio:.2f}x (target >= {TARGET}x: {'met' if ratio >= TARGET else 'NOT met'})"
                  f"; median final {report.fmt(ours['median_final'])} against "
                  f"{report.fmt(theirs['median_final'])}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--regime", choices=("a", "b", "both"), default="both")
    ap.add_argument("--trials", type=int, default=None,
                    help="trials of regime A (default 5000; 200 with --quick)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--mealpy-steps-b", type=int, default=5,
                    help="steps of mealpy's runs in regime B (extrapolated to the regime's)")
    ap.add_argument("--skip-mealpy", action="store_true")
    ap.add_argument("--quick", action="store_true",
                    help="A: 200 trials x 100 steps; B: population 1024, 50-D, 100 steps")
    args = ap.parse_args()
    regimes = {k: dict(v, **(QUICK[k] if args.quick else {})) for k, v in REGIMES.items()}
    if args.trials is not None:
        regimes["a"]["trials"] = args.trials
    env = report.environment()
    version = evosax_version()
    print("jiwoa against evosax and mealpy: F1 (sphere) on [-100, 100]^D, float32"
          + (" (quick mode: smaller sizes)" if args.quick else ""))
    print(f"jiwoa {env['jiwoa']}, jax {env['jax']}, jaxlib {env['jaxlib']}, numpy "
          f"{env['numpy']}, evosax {version or 'not installed'}, mealpy {mealpy_version()}; "
          f"{env['device']} x {env['num_devices']}; {os.cpu_count()} CPU cores; "
          f"{env['platform']}")
    if version is None:
        print("evosax is not installed (pip install -e '.[peers]'): jiwoa's rows only, "
              "no comparison")
    for key in ("a", "b") if args.regime == "both" else (args.regime,):
        print(f"\nregime {key.upper()} ...", flush=True)
        mealpy_steps = None if args.skip_mealpy or not have_mealpy() else (
            regimes[key]["steps"] if key == "a" else args.mealpy_steps_b)
        rows = measure(regimes[key], args.repeats, version is not None, mealpy_steps)
        print_regime(key, regimes[key], rows, args.repeats)


if __name__ == "__main__":
    main()
