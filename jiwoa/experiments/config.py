"""Experiment files (TOML): reading and validating them before anything is compiled.

A benchmark experiment file looks like this (every key but ``functions`` and the arms has a
default)::

    name = "table42"
    description = "Table 4.2: seven algorithms on F1-F9"
    dtype = "float64"            # or "float32"
    seed = 0
    num_trials = 50
    num_steps = 500
    population_size = 30
    functions = ["F1", "F2", ...]
    algorithms = ["pso", "ga", "astar", "woa", "abc", "aco", "iwoa"]   # arms labelled by name
    reference = "iwoa"           # the arm every other arm is tested against
    paper = "table_4_2"          # or "table_4_1" or "" (no side-by-side)
    success_threshold = 1e-8     # error f - f* counted as a success
    diagnostics = false          # record diversity / EDBI statistics (whale arms)
    compile = "auto"             # XLA optimisation level: "auto", "fast" or "full"

    [stop]                       # optional per-trial stopping rules (jiwoa.stopping)
    target_error = 1e-8          # stop a trial once f - f* <= 1e-8: evaluations to target
    max_evals = 15030            # a hard evaluation budget
    stall = [100, 0.0]           # stop after 100 steps without an improvement > 0.0

    [[arms]]                     # instead of (or besides) `algorithms`: labelled arms
    label = "fixed"
    algorithm = "iwoa"
    options = { weight = "fixed" }

Errors name the file, the key and the accepted values. A number must be finite: TOML's
``inf`` and ``nan`` are rejected (:mod:`jiwoa.experiments.toml_values`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from jiwoa import algorithms, compilation, problems
from jiwoa.stopping import StopRules, check_budget
from jiwoa.experiments import cells
from jiwoa.experiments.study import Arm
from jiwoa.experiments.toml_values import check_value, read_toml

__all__ = ["ExperimentConfig", "load_config", "parse_arms", "ConfigError"]

PAPER_TABLES = ("", "table_4_1", "table_4_2")


class ConfigError(ValueError):
    """A bad experiment file: names the file, the key and what is accepted."""


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    name: str
    arms: tuple[Arm, ...]
    functions: tuple[str, ...]
    description: str = ""
    dtype: str = "float64"
    seed: int = 0
    num_trials: int = 50
    num_steps: int = 500
    population_size: int = 30
    reference: str = ""
    paper: str = ""
    success_threshold: float = 1e-8
    diagnostics: bool = False
    compile: str = "auto"
    source: str = ""
    stop: tuple = ()     # (key, value) pairs of the [stop] table

    def resolved(self) -> dict:
        """Everything that determines the numbers (for outputs and resume checks)."""
        d = dataclasses.asdict(self)
        d["arms"] = [{"label": a.label, "algorithm": a.algorithm, "options": dict(a.options)}
                     for a in self.arms]
        d.pop("source")
        if self.stop:   # no [stop]: the key is left out, so older result folders still resume
            d["stop"] = {k: list(v) if isinstance(v, tuple) else v for k, v in self.stop}
        else:
            d.pop("stop")
        return d

    def stop_rules(self) -> StopRules | None:
        """The [stop] table as :class:`jiwoa.stopping.StopRules` (``target``: the error f - f*),
        or None without one."""
        if not self.stop:
            return None
        d = dict(self.stop)
        return StopRules(target=d.get("target_error"), max_evals=d.get("max_evals"),
                         stall=d.get("stall"))

    def fingerprint(self) -> str:
        """Hash of the resolved config: the key of its result cells (resume checks)."""
        return cells.fingerprint(self.resolved())


_SCALARS = {
    "name": str, "description": str, "dtype": str, "seed": int, "num_trials": int,
    "num_steps": int, "population_size": int, "reference": str, "paper": str,
    "success_threshold": float, "diagnostics": bool, "compile": str,
}
_KEYS = tuple(_SCALARS) + ("functions", "algorithms", "arms", "stop")
_STOP_KEYS = ("target_error", "max_evals", "stall")


def _parse_stop(raw: Any, where: str) -> tuple:
    """The [stop] table, checked: (key, value) pairs."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: key 'stop' must be a table ([stop])")
    for key in raw:
        if key == "max_time":
            raise ConfigError(f"{where}: [stop] does not accept 'max_time': a study's numbers "
                              "must not depend on the machine's speed")
        if key not in _STOP_KEYS:
            raise ConfigError(f"{where}: [stop]: unknown key {key!r}; accepted: "
                              f"{', '.join(_STOP_KEYS)}")
    out = []
    for key, kind, low in (("target_error", float, 0.0), ("max_evals", int, 1)):
        if key in raw:
            out.append((key, check_value(raw[key], kind, f"stop.{key}", where=where,
                                         error=ConfigError, low=low)))
    if "stall" in raw:   # the rule's own check (jiwoa.stopping.StopRules), named for the file
        value = raw["stall"]
        try:
            if not isinstance(value, list):
                raise ValueError(f"a list; got {value!r}")
            rules = StopRules(stall=value)
        except ValueError as err:
            raise ConfigError(f"{where}: [stop] key 'stall' must be [steps, tol]: {err}") from None
        out.append(("stall", rules.stall))
    return tuple(out)


def parse_arms(raw: dict, where: str) -> list[Arm]:
    """The arms of a study file: its ``algorithms`` (each an arm labelled by its name) then its
    ``[[arms]]`` tables (label, algorithm, options), checked; ConfigError naming the file and
    the key otherwise. An algorithm keeps the name the file gives it, lower-cased (an alias
    stays an alias: result folders keyed by it still resume)."""
    arms: list[Arm] = []
    names = raw.get("algorithms", [])
    if not isinstance(names, list) or not all(isinstance(a, str) for a in names):
        raise ConfigError(f"{where}: key 'algorithms' must be a list of names from "
                          f"{', '.join(algorithms.names())}")
    for a in names:
        if not algorithms.is_known(a):
            raise ConfigError(f"{where}: key 'algorithms': unknown algorithm {a!r}; accepted: "
                              f"{', '.join(algorithms.names())}")
        arms.append(Arm(a.lower(), a.lower(), {}))
    tables = raw.get("arms", [])
    if not isinstance(tables, list):
        raise ConfigError(f"{where}: key 'arms' must be an array of tables ([[arms]])")
    for i, table in enumerate(tables):
        at = f"{where}: arms[{i}]"
        if not isinstance(table, dict):
            raise ConfigError(f"{at} must be a table with label, algorithm, options")
        for key in table:
            if key not in ("label", "algorithm", "options"):
                raise ConfigError(f"{at}: unknown key {key!r}; accepted: label, algorithm, "
                                  "options")
        algo = table.get("algorithm")
        if not isinstance(algo, str) or not algorithms.is_known(algo):
            raise ConfigError(f"{at}: key 'algorithm' must be one of "
                              f"{', '.join(algorithms.names())}; got {algo!r}")
        label = table.get("label", algo)
        if not isinstance(label, str) or not label:
            raise ConfigError(f"{at}: key 'label' must be a non-empty string")
        options = table.get("options", {})
        if not isinstance(options, dict):
            raise ConfigError(f"{at}: key 'options' must be a table")
        arms.append(Arm(label, algo.lower(), dict(options)))
    if not arms:
        raise ConfigError(f"{where}: no arms: give 'algorithms' or [[arms]]")
    return arms


def load_config(path: str | Path) -> ExperimentConfig:
    """Read and validate an experiment file; raise :class:`ConfigError` on any problem."""
    return parse_config(read_toml(path, ConfigError), str(Path(path)))


def parse_config(raw: dict, where: str = "<config>") -> ExperimentConfig:
    """Validate an already-parsed TOML table (see :func:`load_config`)."""
    for key in raw:
        if key not in _KEYS:
            raise ConfigError(f"{where}: unknown key {key!r}; accepted: {', '.join(_KEYS)}")
    values: dict[str, Any] = {}
    for key, kind in _SCALARS.items():
        if key in raw:   # a float must be finite: TOML's inf and nan are rejected
            values[key] = check_value(raw[key], kind, key, where=where, error=ConfigError)
    if "name" not in values:
        values["name"] = Path(where).stem
    for key in ("seed",):
        if key in values and values[key] < 0:
            raise ConfigError(f"{where}: key {key!r} must be >= 0; got {values[key]}")
    for key in ("num_trials", "num_steps", "population_size"):
        if key in values and values[key] < 1:
            raise ConfigError(f"{where}: key {key!r} must be a positive integer; got "
                              f"{values[key]}")
    if values.get("population_size", 30) < 2:
        raise ConfigError(f"{where}: key 'population_size' must be >= 2")
    if values.get("dtype", "float64") not in ("float32", "float64"):
        raise ConfigError(f"{where}: key 'dtype' must be one of float32, float64; got "
                          f"{values['dtype']!r}")
    if values.get("paper", "") not in PAPER_TABLES:
        raise ConfigError(f"{where}: key 'paper' must be one of {PAPER_TABLES}; got "
                          f"{values['paper']!r}")
    if values.get("compile", "auto") not in compilation.MODES:
        raise ConfigError(f"{where}: key 'compile' must be one of "
                          f"{', '.join(compilation.MODES)}; got {values['compile']!r}")
    if values.get("success_threshold", 1.0) <= 0:
        raise ConfigError(f"{where}: key 'success_threshold' must be > 0")

    functions = raw.get("functions")
    if not isinstance(functions, list) or not functions or not all(
            isinstance(f, str) for f in functions):
        raise ConfigError(f"{where}: key 'functions' must be a non-empty list of names from "
                          f"{', '.join(problems.names(rotated=True))}")
    for f in functions:
        if f not in problems.names(rotated=True):
            raise ConfigError(f"{where}: key 'functions': unknown function {f!r}; accepted: "
                              f"{', '.join(problems.names(rotated=True))}")
    if len(set(functions)) != len(functions):
        raise ConfigError(f"{where}: key 'functions' lists a function twice")

    arms = parse_arms(raw, where)
    labels = [a.label for a in arms]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"{where}: two arms share a label: {labels}")
    diagnostics = values.get("diagnostics", False)
    checked = []
    for arm in arms:  # build every optimizer now: unknown options fail before compiling
        options = dict(arm.options)
        spec = algorithms.get(arm.algorithm)
        if "diagnostics" in spec.config_fields and "diagnostics" not in options:
            options["diagnostics"] = diagnostics
        arm = Arm(arm.label, arm.algorithm, options)
        try:
            arm.build(values.get("population_size", 30), values.get("num_steps", 500))
        except (ValueError, TypeError) as err:
            raise ConfigError(f"{where}: arm {arm.label!r}: {err}") from None
        checked.append(arm)
    reference = values.get("reference", "")
    if reference and reference not in labels:
        raise ConfigError(f"{where}: key 'reference' must be one of the arm labels {labels}; "
                          f"got {reference!r}")
    stop = _parse_stop(raw["stop"], where) if "stop" in raw else ()
    if stop:
        rules = StopRules(max_evals=dict(stop).get("max_evals"))
        for arm in checked:
            optimizer, _ = arm.build(values.get("population_size", 30),
                                     values.get("num_steps", 500))
            try:   # every algorithm evaluates its whole initial population once
                check_budget(rules, optimizer.population_size, arm.label)
            except ValueError as err:
                raise ConfigError(f"{where}: [stop] key {err}") from None
    return ExperimentConfig(arms=tuple(checked), functions=tuple(functions), source=where,
                            stop=stop, **values)
