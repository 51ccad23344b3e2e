"""The lattice search's step with dense comparisons against binary searches (same results).

    python benchmarks/lattice_merge.py [--trials-a 5000] [--rounds 5] [--steps 10]
    python benchmarks/lattice_merge.py --sweep [--rounds 5]

``expansion_slots`` and ``merge_open_list`` (``jiwoa.algorithms.lattice``) switch from dense
``[N, C]`` / ``[C, N] + [N, N]`` comparisons to binary searches above a number of entries
(``_DENSE_SLOTS_MAX_ENTRIES``, ``_DENSE_MERGE_MAX_ENTRIES``). This script times the whole
lattice step (float32, the algorithm from the ``jiwoa.algorithms`` registry) three ways:
both functions forced to the dense path ("old", the code before the switch), the thresholds
as they are ("new"), and both forced to the binary search ("search": what the merge's
threshold avoids at N = 30). Cases: (a) F1 30-D, population 30, 5,000 trials vmapped; (b)
one trial of population 4,096 x 100-D (F1's sphere on [-100, 100]^100), both as
``benchmarks/step_profile.py`` builds them. The paths' final states and infos are checked
equal bit for bit before timing.

How a time is taken: a ``jax.jit`` of a ``lax.scan`` of ``--steps`` vmapped steps from a
state after one real step, compiled ahead of time (compile excluded; the paths are chosen
while tracing, by patching the module's thresholds), run ``--rounds`` times with the paths
interleaved in each round (so load drifts hit all alike), median wall time / steps.

``--sweep``: one trial of populations 16 to 1,024 (30-D, capacity 4N) and 1,000 trials of
populations 16 to 64, each path forced for each function alone, to choose the thresholds.
Prints markdown tables (us per step) and the load (``uptime``) before and after.
"""

from __future__ import annotations

import argparse
import contextlib
import platform
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jiwoa  # noqa: E402
from jiwoa.algorithms import lattice as lat_mod  # noqa: E402
from step_profile import stepped_state  # noqa: E402 (benchmarks/, the script's folder)

DENSE, SEARCH = 1 << 62, -1  # thresholds that force the dense path / the binary search
# path -> (slots threshold, merge threshold); None keeps the module's value
PATHS = {"old": (DENSE, DENSE), "new": (None, None), "search": (SEARCH, SEARCH)}
SWEEP_PATHS = {"dense": (DENSE, DENSE), "slots search": (SEARCH, DENSE),
               "merge search": (DENSE, SEARCH), "both search": (SEARCH, SEARCH)}


@contextlib.contextmanager
def thresholds(slots, merge):
    saved = lat_mod._DENSE_SLOTS_MAX_ENTRIES, lat_mod._DENSE_MERGE_MAX_ENTRIES
    if slots is not None:
        lat_mod._DENSE_SLOTS_MAX_ENTRIES = slots
    if merge is not None:
        lat_mod._DENSE_MERGE_MAX_ENTRIES = merge
    try:
        yield
    finally:
        lat_mod._DENSE_SLOTS_MAX_ENTRIES, lat_mod._DENSE_MERGE_MAX_ENTRIES = saved


def uptime():
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?"


def setup(trials, pop, dims):
    """The lattice algorithm, its float32 problem and params, keys and a state after a step."""
    opt = jiwoa.algorithms.get("lattice").make(pop, 500)
    return (opt, *stepped_state(opt, trials, dims))


def compiled_steps(opt, problem, params, keys, state, steps, slots, merge):
    def loop(keys, state, problem, params):  # a fresh function: traced under these thresholds
        def body(s, i):
            ks = jax.vmap(lambda k: jax.random.fold_in(k, i))(keys)
            return jax.vmap(opt.step, in_axes=(0, 0, None, None))(ks, s, problem, params)

        return lax.scan(body, state, jnp.arange(steps, dtype=jnp.int32))

    with thresholds(slots, merge):
        prog = jax.jit(loop).lower(keys, state, problem, params).compile()
    return lambda: prog(keys, state, problem, params)


def time_paths(trials, pop, dims, paths, steps, rounds):
    """Median seconds per step of each path, rounds interleaved; checks the paths agree."""
    opt, problem, params, keys, state = setup(trials, pop, dims)
    runs = {name: compiled_steps(opt, problem, params, keys, state, steps, *th)
            for name, th in paths.items()}
    outs = {name: jax.block_until_ready(run()) for name, run in runs.items()}  # warm-up
    first = next(iter(outs.values()))
    for name, out in outs.items():  # the same final state and infos, bit for bit
        for a, b in zip(jax.tree_util.tree_leaves(first), jax.tree_util.tree_leaves(out)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)
    times = {name: [] for name in runs}
    for _ in range(rounds):
        for name, run in runs.items():
            t = time.perf_counter()
            jax.block_until_ready(run())
            times[name].append((time.perf_counter() - t) / steps)
    return {name: float(np.median(v)) for name, v in times.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials-a", type=int, default=5000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--sweep", action="store_true")
    args = ap.parse_args(argv)
    print(f"lattice_merge: jax {jax.__version__}, {platform.platform()}, "
          f"{jax.devices()[0].platform}, float32, {args.rounds} interleaved rounds of "
          f"{args.steps} steps, median; thresholds: slots {lat_mod._DENSE_SLOTS_MAX_ENTRIES}, "
          f"merge {lat_mod._DENSE_MERGE_MAX_ENTRIES} entries")
    print(f"uptime before: {uptime()}\n")
    if args.sweep:
        names = list(SWEEP_PATHS)
        print("| trials x N x D | C N + N^2 | " + " | ".join(f"{n} (us)" for n in names) + " |")
        print("|---" * (len(names) + 2) + "|")
        cases = [(1, n, 30) for n in (16, 32, 64, 128, 256, 512, 1024)]
        cases += [(1000, n, 30) for n in (16, 32, 64)]
        for trials, pop, dims in cases:
            med = time_paths(trials, pop, dims, SWEEP_PATHS, args.steps, args.rounds)
            print(f"| {trials} x {pop} x {dims} | {5 * pop * pop:,} | "
                  + " | ".join(f"{med[n] * 1e6:,.0f}" for n in names) + " |", flush=True)
    else:
        print("| case | old: dense (us / step) | new (us / step) | old / new "
              "| search forced (us / step) |")
        print("|---|---|---|---|---|")
        for label, (trials, pop, dims) in (
                (f"(a) {args.trials_a:,} trials x N = 30 x 30-D (F1)", (args.trials_a, 30, 30)),
                ("(b) 1 trial x N = 4,096 x 100-D (sphere)", (1, 4096, 100))):
            med = time_paths(trials, pop, dims, PATHS, args.steps, args.rounds)
            print(f"| {label} | {med['old'] * 1e6:,.0f} | {med['new'] * 1e6:,.0f} | "
                  f"{med['old'] / med['new']:.2f} | {med['search'] * 1e6:,.0f} |", flush=True)
    print(f"\nuptime after: {uptime()}")


if __name__ == "__main__":
    main()
