"""WOA and IWOA with both readings of the coefficients A and C, beside the paper's Table 4.2.

    python benchmarks/coefficients.py [--trials 50] [--steps 500] [--population 30]

``coefficients="scalar"`` draws one r1, r2 per whale (Mirjalili's code), ``"vector"`` one per
whale and dimension (the paper's "coefficient vectors"; see jiwoa.ops.whale.WhaleConfig).
Runs both readings of both algorithms on F1-F9 and on the shifted F1s-F6s (optimum off the
centre of the box), float64, and prints the median final best value per cell with the paper's
Table 4.2 means (F1-F9 only: the paper has no shifted functions). "closer" names the reading
whose median is nearer the paper's mean: in orders of magnitude where the optimum is 0
(values below 1e-30 count as 1e-30: every such run has solved the function, and the paper's
1e-72 or 0 are not comparable digit by digit), as a plain difference on F7-F9; "solved"
counts F1-F6 with a median below 1e-8 (the paper's IWOA: 5 of 6). The last table puts the
centred and shifted medians side by side.
"""

import argparse
import math
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from jiwoa import problems, report  # noqa: E402
from jiwoa.experiments.study import Arm, run_arm  # noqa: E402

READINGS = ("scalar", "vector")
ALGORITHMS = (("woa", "WOA"), ("iwoa", "IWOA"))
_FLOOR = 1e-30
_SOLVED = 1e-8


def _distance(value: float, paper: float, optimum: float) -> float:
    if optimum == 0.0:
        return abs(math.log10(max(abs(value), _FLOOR)) - math.log10(max(abs(paper), _FLOOR)))
    return abs(value - paper)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--population", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    names = list(problems.names())
    paper = report.load_paper_tables()["table_4_2_algorithms"]
    env = report.environment()
    print(f"WOA / IWOA coefficient readings: {args.trials} trials x {args.steps} steps, "
          f"population {args.population}, float64, seed {args.seed}")
    print("  " + ", ".join(f"{k} {v}" for k, v in env.items()))
    medians = {}
    start = time.perf_counter()
    for algorithm, label in ALGORITHMS:
        for reading in READINGS:
            cells = run_arm(Arm(f"{label} {reading}", algorithm, {"coefficients": reading}),
                            names, num_trials=args.trials, num_steps=args.steps,
                            population_size=args.population, seed=args.seed, dtype="float64")
            for cell in cells:
                medians[label, reading, cell.problem] = float(np.median(cell.final))
    wall = time.perf_counter() - start
    print()
    print("median final best value f (paper: Table 4.2 mean)")
    head = f"{'func':5s} {'optimum':>10s}"
    for _, label in ALGORITHMS:
        head += f" | {label + ' scalar':>12s} {label + ' vector':>12s} {'paper':>10s} {'closer':>7s}"
    print(head)
    wins = {(label, r): 0 for _, label in ALGORITHMS for r in READINGS}
    for name in names:
        optimum = float(problems.get(name).optimum)
        line = f"{name:5s} {optimum:10.4g}"
        for _, label in ALGORITHMS:
            s, v = medians[label, "scalar", name], medians[label, "vector", name]
            line += f" | {s:12.4e} {v:12.4e}"
            ref = paper.get(name, {}).get(label)
            if ref is None:
                line += f" {'-':>10s} {'-':>7s}"
                continue
            ds, dv = (_distance(x, ref["mean"], optimum) for x in (s, v))
            closer = "scalar" if ds < dv else "vector" if dv < ds else "tie"
            if closer != "tie":
                wins[label, closer] += 1
            line += f" {ref['mean']:10.3e} {closer:>7s}"
        print(line)
    print()
    centred = ("F1", "F2", "F3", "F4", "F5", "F6")
    for _, label in ALGORITHMS:
        solved = {r: sum(medians[label, r, f] < _SOLVED for f in centred) for r in READINGS}
        in_paper = sum(abs(paper[f][label]["mean"]) < _SOLVED for f in centred)
        print(f"{label}: closer to Table 4.2 on " + ", ".join(
            f"{wins[label, r]} functions ({r})" for r in READINGS)
            + "; solved F1-F6: " + ", ".join(f"{solved[r]} ({r})" for r in READINGS)
            + f", {in_paper} (paper)")
    print()
    print("shifted / centred median error (f - f*), F1-F6: how much each reading relies on the "
          "optimum being at the centre")
    print(f"{'func':5s}" + "".join(f" | {label + ' ' + r + ' c/s':>19s}"
                                   for _, label in ALGORITHMS for r in READINGS))
    for base in centred:
        line = f"{base:5s}"
        for _, label in ALGORITHMS:
            for r in READINGS:
                line += (f" | {medians[label, r, base]:8.2e} / "
                         f"{medians[label, r, base + 's']:8.2e}")
        print(line)
    print(f"\n({wall:.1f} s, compilation included)")


if __name__ == "__main__":
    main()
