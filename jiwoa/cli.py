"""Command line: ``jiwoa reproduce --out DIR [--quick]``, ``jiwoa bench --config FILE --out DIR``,
``jiwoa plan --config FILE --out DIR [--export plan,wpl,geojson,csv]``, ``jiwoa cache [--clear]``,
``jiwoa --version``; ``python -m jiwoa`` is the same command.

Each command writes only into ``--out DIR`` (created if needed). Compiled programs are kept in
the persistent compilation cache (:mod:`jiwoa.compilation`; ``--no-cache`` or
``JIWOA_CACHE_DIR=off`` turns it off), and ``--compile auto|fast|full`` picks the XLA
optimisation level.

This module is plain Python: the parser, the argument checks (against :mod:`jiwoa.catalog`),
a missing ``--config`` file and ``jiwoa cache`` (:mod:`jiwoa.cache_folder`) answer without
importing jax, NumPy, matplotlib or tqdm (``jiwoa --help``: about 0.1 s instead of 2.4 s). The
commands that run work are in :mod:`jiwoa.cli_commands`, imported by :func:`main` when one
runs: the one deferred import of the command line (``tests/test_house.py``,
``DEFERRED_IMPORTS``). float64 is switched on there before any array exists when the run asks
for it.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from jiwoa import cache_folder, catalog
from jiwoa.version import __version__

__all__ = ["main"]


def _functions(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    for n in names:
        if n not in catalog.PROBLEM_NAMES:
            raise argparse.ArgumentTypeError(
                f"unknown function {n!r}; accepted: {', '.join(catalog.PROBLEM_NAMES)}")
    return names


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _formats(text: str) -> tuple[str, ...]:
    try:
        return catalog.parse_export_formats(text, "export")
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _metres(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of metres, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number of metres > 0, got {value}")
    return value


def _common(parser: argparse.ArgumentParser, *, file_key: bool = True) -> None:
    where = " (default: the file's `compile` key, else auto)" if file_key else " (default: auto)"
    parser.add_argument("--compile", choices=("auto", "fast", "full"), default=None,
                        help="XLA optimisation level: fast (2) compiles about 2.5x faster, full "
                             "(3) runs 8-20%% faster, auto picks full for batches expected to "
                             "run for 2 s or more" + where)
    parser.add_argument("--no-cache", action="store_true",
                        help="do not read or write the persistent compilation cache "
                             "(JIWOA_CACHE_DIR=off does the same; JIWOA_CACHE_DIR=PATH moves it)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jiwoa", description=(
        "Batched JAX whale optimisation: reproduce the IWOA paper's studies."))
    parser.add_argument("--version", action="version", version=f"jiwoa {__version__}")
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
    rep.add_argument("--no-bbob", action="store_true",
                     help="skip the BBOB study (configs/bbob.toml; --quick runs it in 5-D on "
                          "instances 1-5)")
    rep.add_argument("--plan-trials", type=_positive, help="trials per path planner")
    rep.add_argument("--float32", action="store_true", help="run in float32 instead of float64")
    rep.add_argument("--seed", type=int, default=0)
    rep.add_argument("--force", action="store_true",
                     help="recompute every group instead of resuming from an earlier run in "
                          "--out")
    _common(rep, file_key=False)

    for name, help_, file_help, unit in (
            ("bench", "run a benchmark experiment file (configs/*.toml)", "experiment TOML file",
             "group"),
            ("plan", "run a UAV path-planning study (configs/plan_*.toml)", "plan file (TOML)",
             "algorithm")):
        cmd = sub.add_parser(name, help=help_)
        cmd.add_argument("--config", required=True, help=file_help)
        cmd.add_argument("--out", required=True, help="output folder")
        cmd.add_argument("--force", action="store_true",
                         help=f"rerun every {unit} instead of resuming from DIR/cells")
        cmd.add_argument("--trials", type=_positive, help="override num_trials")
        cmd.add_argument("--steps", type=_positive, help="override num_steps")
        _common(cmd)
        if name == "plan":
            cmd.add_argument("--export", type=_formats, metavar="FORMAT[,FORMAT...]",
                             help="write each planner's chosen path to DIR/export as "
                                  f"{', '.join(catalog.EXPORT_FORMATS)} (all but csv need the "
                                  "scene's origin = [lat, lon, alt])")
            cmd.add_argument("--export-tolerance", type=_metres,
                             default=catalog.EXPORT_TOLERANCE, metavar="METRES",
                             help="cross-track tolerance of the exported waypoints (default "
                                  f"{catalog.EXPORT_TOLERANCE} m)")

    cache = sub.add_parser("cache", help="where the persistent compilation cache is, its size")
    cache.add_argument("--clear", action="store_true", help="delete every cached program")
    return parser


def _cache(args) -> int:
    path = cache_folder.default_cache_dir()
    if path is None:
        print(f"the compilation cache is off ({cache_folder.ENV_DIR}="
              f"{os.environ.get(cache_folder.ENV_DIR)!r})")
        return 0
    stats = cache_folder.clear_cache(path) if args.clear else cache_folder.cache_stats(path)
    verb = "deleted" if args.clear else "holds"
    print(f"{path}: {verb} {stats['entries']} programs, {stats['bytes'] / 2**20:.1f} MiB")
    return 0


def _config_missing(args) -> bool:
    """Say so (as the command would: ``jiwoa bench: error: FILE: no such file``) when the
    ``--config`` file of `bench` or `plan` cannot be opened, before jax is imported."""
    try:
        with open(args.config, "rb"):
            return False
    except FileNotFoundError:
        print(f"jiwoa {args.command}: error: {Path(args.config)}: no such file", file=sys.stderr)
    except OSError as err:
        print(f"jiwoa {args.command}: error: {args.config}: {err}", file=sys.stderr)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "cache":
        return _cache(args)
    if args.command in ("bench", "plan") and _config_missing(args):
        return 2
    # the command line's one deferred import (tests/test_house.py, DEFERRED_IMPORTS): the
    # commands that run work bring in jax, NumPy, matplotlib and tqdm
    from jiwoa import cli_commands
    run = {"reproduce": cli_commands.reproduce_command, "bench": cli_commands.bench_command,
           "plan": cli_commands.plan_command}.get(args.command)
    if run is None:  # pragma: no cover
        parser.error(f"unknown command {args.command!r}")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
