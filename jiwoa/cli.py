"""Command line: ``jiwoa reproduce --out DIR [--quick]``, ``jiwoa bench --config FILE --out DIR``,
``jiwoa plan --config FILE --out DIR``.

Each command writes only into ``--out DIR`` (created if needed). float64 is switched on before
any array exists when the run asks for it.
"""

from __future__ import annotations

import argparse
import sys
import time

__all__ = ["main"]


def _functions(text: str) -> tuple[str, ...]:
    from jiwoa import problems

    names = tuple(t.strip() for t in text.split(",") if t.strip())
    for n in names:
        if n not in problems.names():
            raise argparse.ArgumentTypeError(
                f"unknown function {n!r}; accepted: {', '.join(problems.names())}")
    return names


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jiwoa", description=(
        "Batched JAX whale optimisation: reproduce the IWOA paper's studies."))
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser("reproduce", help="run every implemented study, write one REPORT.md")
    rep.add_argument("--out", default="results", help="output folder (default: results)")
    rep.add_argument("--quick", action="store_true",
                     help="20 trials instead of the files' 50 (10 instead of 30 in the P_alpha "
                          "sweep)")
    rep.add_argument("--trials", type=_positive, help="trials per (algorithm, function)")
    rep.add_argument("--steps", type=_positive, help="iterations per trial (default 500)")
    rep.add_argument("--functions", type=_functions,
                     help="comma-separated subset of F1..F9 for Tables 4.1 and 4.2 and the "
                          "sweep (default: all nine)")
    rep.add_argument("--shifted", type=_functions,
                     help="comma-separated subset of F1s..F6s (default: all six; 'none' is not "
                          "accepted, use --no-shifted)")
    rep.add_argument("--no-shifted", action="store_true", help="skip the shifted variants")
    rep.add_argument("--no-plans", action="store_true", help="skip the path-planning studies")
    rep.add_argument("--plan-trials", type=_positive, help="trials per path planner")
    rep.add_argument("--float32", action="store_true", help="run in float32 instead of float64")
    rep.add_argument("--seed", type=int, default=0)

    bench = sub.add_parser("bench", help="run a benchmark experiment file (configs/*.toml)")
    bench.add_argument("--config", required=True, help="experiment TOML file")
    bench.add_argument("--out", required=True, help="output folder")
    bench.add_argument("--force", action="store_true",
                       help="rerun every group instead of resuming from DIR/cells")
    bench.add_argument("--trials", type=_positive, help="override num_trials")
    bench.add_argument("--steps", type=_positive, help="override num_steps")

    plan = sub.add_parser("plan", help="run a UAV path-planning study (configs/plan_*.toml)")
    plan.add_argument("--config", required=True, help="plan file (TOML)")
    plan.add_argument("--out", required=True, help="output folder")
    plan.add_argument("--force", action="store_true",
                      help="rerun every algorithm instead of resuming from DIR/cells")
    plan.add_argument("--trials", type=_positive, help="override num_trials")
    plan.add_argument("--steps", type=_positive, help="override num_steps")
    return parser


def _count_overrides(args) -> dict:
    """``--trials`` / ``--steps`` of `bench` and `plan` as dataclass overrides."""
    out = {}
    if args.trials:
        out["num_trials"] = args.trials
    if args.steps:
        out["num_steps"] = args.steps
    return out


def _bench(args) -> int:
    import dataclasses
    import tomllib
    from pathlib import Path

    import jax

    try:
        raw = tomllib.loads(Path(args.config).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as err:
        print(f"jiwoa bench: error: {args.config}: {err}", file=sys.stderr)
        return 2
    if raw.get("dtype", "float64") == "float64":
        jax.config.update("jax_enable_x64", True)  # before any array is created
    from jiwoa.experiments.bench import run_experiment
    from jiwoa.experiments.config import ConfigError, parse_config

    try:
        config = parse_config(raw, args.config)
    except ConfigError as err:
        print(f"jiwoa bench: error: {err}", file=sys.stderr)
        return 2
    config = dataclasses.replace(config, **_count_overrides(args))
    from tqdm import tqdm

    bar = tqdm(total=len(config.arms), desc=config.name, unit="algorithm", file=sys.stderr)

    def progress(label: str, done: bool) -> None:
        bar.set_postfix_str(label)
        bar.update(1)

    started = time.perf_counter()
    path = run_experiment(config, args.out, force=args.force, progress=progress)
    bar.close()
    print(f"wrote {path} ({time.perf_counter() - started:.1f} s)")
    return 0


def _plan(args) -> int:
    import dataclasses

    from jiwoa.experiments.plan import PlanConfigError, load_plan, run_plan

    try:
        study = load_plan(args.config)
    except PlanConfigError as err:
        print(f"jiwoa plan: error: {err}", file=sys.stderr)
        return 2
    study = dataclasses.replace(study, **_count_overrides(args))
    if study.dtype == "float64":
        import jax
        jax.config.update("jax_enable_x64", True)
    started = time.perf_counter()
    path = run_plan(study, args.out, force=args.force,
                    progress=lambda label: print(f"{study.name}: {label}", file=sys.stderr))
    print(f"wrote {path} ({time.perf_counter() - started:.1f} s)")
    return 0


def _reproduce(args) -> int:
    import dataclasses

    import jax

    if not args.float32:
        jax.config.update("jax_enable_x64", True)  # before any array is created
    from tqdm import tqdm

    from jiwoa.experiments.reproduce import Settings, reproduce

    base = Settings.quick() if args.quick else Settings()
    overrides = {"seed": args.seed, "dtype": "float32" if args.float32 else "float64"}
    if args.trials:
        overrides["num_trials"] = args.trials
        overrides["sweep_trials"] = min(base.sweep_trials, args.trials)
    if args.steps:
        overrides["num_steps"] = args.steps
    if args.functions:
        overrides["functions"] = args.functions
    if args.shifted:
        overrides["shifted"] = args.shifted
    if args.no_shifted:
        overrides["shifted"] = ()
    if args.no_plans:
        overrides["plans"] = ()
    if args.plan_trials:
        overrides["plan_trials"] = args.plan_trials
    settings = dataclasses.replace(base, **overrides)
    started = time.perf_counter()
    bar = tqdm(desc="reproduce", unit="batch", file=sys.stderr)

    def progress(label: str) -> None:
        bar.set_postfix_str(label)
        bar.update(1)

    path = reproduce(args.out, settings, progress)
    bar.close()
    print(f"wrote {path} ({time.perf_counter() - started:.1f} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "reproduce":
        return _reproduce(args)
    if args.command == "bench":
        return _bench(args)
    if args.command == "plan":
        return _plan(args)
    parser.error(f"unknown command {args.command!r}")  # pragma: no cover
    return 2


if __name__ == "__main__":
    sys.exit(main())
