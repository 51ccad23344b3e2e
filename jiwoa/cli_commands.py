"""The commands of :mod:`jiwoa.cli` that run work: ``reproduce``, ``bench`` and ``plan``.

:mod:`jiwoa.cli` parses the arguments and answers ``--help``, ``--version``, ``jiwoa cache``
and argument errors in plain Python; it imports this module (and with it jax, NumPy,
matplotlib and tqdm) only when one of these commands runs (the one deferred import of the
package's command line, declared in ``tests/test_house.py``). float64 is switched on here
before any array exists when the run asks for it: no jiwoa module creates an array on import.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import jax
from tqdm import tqdm

from jiwoa import compilation
from jiwoa.experiments.bbob_config import is_bbob, parse_bbob_config
from jiwoa.experiments.bbob_report import run_bbob
from jiwoa.experiments.bench import run_experiment
from jiwoa.experiments.config import ConfigError, parse_config
from jiwoa.experiments.plan import PlanConfigError, check_plan_export, load_plan, run_plan
from jiwoa.experiments.plan import count_steps as plan_steps
from jiwoa.experiments.reproduce import Settings, reproduce
from jiwoa.experiments.reproduce import count_steps as reproduce_steps
from jiwoa.experiments.toml_values import read_toml

__all__ = ["bench_command", "plan_command", "reproduce_command"]


class _Progress:
    """A progress bar with a total and an ETA over the steps of a run; its postfix says what
    the step is doing: compiling, loaded from the cache, running."""

    def __init__(self, desc: str, total: int):
        self.bar = tqdm(total=total, desc=desc, unit="step", file=sys.stderr,
                        dynamic_ncols=True)
        self.label = ""
        self.started = False

    def step(self, label: str) -> None:
        """A new step begins (the previous one is done)."""
        if self.started:
            self.bar.update(1)
        self.started = True
        self.label = label
        self.bar.set_postfix_str(label)

    def compile_hook(self, what: str, info) -> None:
        if info is None:
            text = f"{self.label}: compiling {what}"
        elif info.source == "cache":
            text = f"{self.label}: loaded from cache in {info.seconds:.1f} s, running"
        else:
            text = (f"{self.label}: compiled in {info.seconds:.1f} s "
                    f"({compilation.level_name(info.level)}), running")
        self.bar.set_postfix_str(text)

    def close(self) -> None:
        if self.started:
            self.bar.update(max(self.bar.total - self.bar.n, 0) if self.bar.total else 1)
        self.bar.close()


def _cache_setup(args) -> None:
    """Turn on the persistent compilation cache unless --no-cache (or JIWOA_CACHE_DIR=off)."""
    if getattr(args, "no_cache", False):
        return
    try:
        compilation.enable_compilation_cache()
    except ValueError as err:  # an unusable folder: run without the cache, say so
        print(f"jiwoa: warning: {err}; running without the compilation cache", file=sys.stderr)


def _count_overrides(args) -> dict:
    """``--trials`` / ``--steps`` of `bench` and `plan` as dataclass overrides."""
    out = {}
    if args.trials:
        out["num_trials"] = args.trials
    if args.steps:
        out["num_steps"] = args.steps
    return out


def bench_command(args) -> int:
    """``jiwoa bench``: run an experiment file."""
    try:
        raw = read_toml(args.config, ConfigError)
        if raw.get("dtype", "float64") == "float64":
            jax.config.update("jax_enable_x64", True)  # before any array is created
        bbob_study = is_bbob(raw)
        if bbob_study and (args.trials or args.steps):
            raise ConfigError(f"{args.config}: --trials and --steps do not apply to a BBOB "
                              "study (its runs are the instances; its steps come from the "
                              "budget): edit 'instances', 'runs_per_instance' or 'budget'")
        config = (parse_bbob_config if bbob_study else parse_config)(raw, args.config)
    except OSError as err:
        print(f"jiwoa bench: error: {args.config}: {err}", file=sys.stderr)
        return 2
    except ConfigError as err:
        print(f"jiwoa bench: error: {err}", file=sys.stderr)
        return 2
    if not bbob_study:
        config = dataclasses.replace(config, **_count_overrides(args))
    if args.compile:
        config = dataclasses.replace(config, compile=args.compile)
    _cache_setup(args)
    steps = len(config.arms) * (len(config.dims) if bbob_study else 1)
    bar = _Progress(config.name, steps)
    run = run_bbob if bbob_study else run_experiment
    started = time.perf_counter()
    try:
        with compilation.reporter(bar.compile_hook):
            path = run(config, args.out, force=args.force,
                       progress=lambda label, _resumed: bar.step(label))
    finally:
        bar.close()
    print(f"wrote {path} ({time.perf_counter() - started:.1f} s)")
    return 0


def plan_command(args) -> int:
    """``jiwoa plan``: run a path-planning study."""
    try:
        study = load_plan(args.config)
    except PlanConfigError as err:
        print(f"jiwoa plan: error: {err}", file=sys.stderr)
        return 2
    study = dataclasses.replace(study, **_count_overrides(args))
    if args.compile:
        study = dataclasses.replace(study, compile=args.compile)
    if args.export:
        try:
            check_plan_export(study, args.export, args.export_tolerance)
        except PlanConfigError as err:
            print(f"jiwoa plan: error: --export: {err}", file=sys.stderr)
            return 2
    if study.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    _cache_setup(args)
    bar = _Progress(study.name, plan_steps(study))
    started = time.perf_counter()
    try:
        with compilation.reporter(bar.compile_hook):
            path = run_plan(study, args.out, force=args.force, progress=bar.step,
                            export=args.export, export_tolerance=args.export_tolerance)
    finally:
        bar.close()
    print(f"wrote {path} ({time.perf_counter() - started:.1f} s)")
    return 0


def reproduce_command(args) -> int:
    """``jiwoa reproduce``: every implemented study, one REPORT.md."""
    if not args.float32:
        jax.config.update("jax_enable_x64", True)  # before any array is created
    base = Settings.quick() if args.quick else Settings()
    overrides = {"seed": args.seed, "dtype": "float32" if args.float32 else "float64",
                 "compile": args.compile or "auto"}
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
    if args.no_bbob:
        overrides["bbob"] = False
    if args.plan_trials:
        overrides["plan_trials"] = args.plan_trials
    settings = dataclasses.replace(base, **overrides)
    _cache_setup(args)
    started = time.perf_counter()
    bar = _Progress("reproduce", reproduce_steps(settings))
    try:
        with compilation.reporter(bar.compile_hook):
            path = reproduce(args.out, settings, bar.step, force=args.force)
    finally:
        bar.close()
    print(f"wrote {path} ({time.perf_counter() - started:.1f} s)")
    return 0
