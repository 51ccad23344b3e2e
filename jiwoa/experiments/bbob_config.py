"""BBOB study files (TOML, ``suite = "bbob"``): reading and validating them before anything is
compiled.

A BBOB study runs every arm on COCO's 24 noiseless functions (:mod:`jiwoa.problems.bbob`),
several instances each, in several dimensions, for a budget of ``budget x D`` evaluations per
run (COCO's conventions: the instances are the repeats, one run each by default)::

    suite = "bbob"
    name = "bbob"
    description = "..."
    dims = [2, 3, 5, 10, 20]
    functions = "1-24"           # or a list of numbers
    instances = "1-15"           # or a list of numbers
    budget = 2000                # evaluations per dimension: a run has budget x D of them
    runs_per_instance = 1
    seed = 0
    dtype = "float64"            # float32 cannot resolve COCO's 1e-8 targets at |f_opt| ~ 100
    reference = "iwoa"           # the arm the rank tests and the verdict are about
    compile = "auto"
    algorithms = ["iwoa", "woa", "pso", ...]   # arms labelled by name, at their defaults

    [[arms]]                     # or labelled arms with options; options may hold
    label = "cmaes-sep"          # population_size (else the algorithm's own rule)
    algorithm = "cmaes"
    options = { diagonal = true }

Each arm's population is its algorithm's own rule (``AlgorithmSpec.default_population``: CMA-ES
4 + floor(3 ln D), the others 30) unless its options give ``population_size``; its number of
steps is the most the budget allows (``steps = floor((budget D - initial) / per_step)`` with the
evaluations of ``init`` and of one step from the algorithm's evaluation sites).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from jiwoa import algorithms, compilation, stopping
from jiwoa.experiments import cells
from jiwoa.experiments.config import ConfigError, parse_arms
from jiwoa.experiments.study import Arm
from jiwoa.experiments.toml_values import check_value, read_toml
from jiwoa.objective import Problem
from jiwoa.problems import bbob

__all__ = ["BbobConfig", "parse_bbob_config", "load_bbob_config", "is_bbob", "parse_ids",
           "arm_shape"]

_SCALARS = {"name": str, "description": str, "dtype": str, "seed": int, "budget": int,
            "runs_per_instance": int, "reference": str, "compile": str, "suite": str}
_KEYS = tuple(_SCALARS) + ("dims", "functions", "instances", "algorithms", "arms")
MAX_DIM = 640


@dataclasses.dataclass(frozen=True)
class BbobConfig:
    name: str
    arms: tuple[Arm, ...]
    dims: tuple[int, ...] = (2, 3, 5, 10, 20)
    functions: tuple[int, ...] = tuple(range(1, 25))
    instances: tuple[int, ...] = tuple(range(1, 16))
    budget: int = 2000
    runs_per_instance: int = 1
    description: str = ""
    seed: int = 0
    dtype: str = "float64"
    reference: str = ""
    compile: str = "auto"
    source: str = ""

    def resolved(self) -> dict:
        """Everything that determines the numbers (for outputs and resume checks)."""
        d = dataclasses.asdict(self)
        d["arms"] = [{"label": a.label, "algorithm": a.algorithm, "options": dict(a.options)}
                     for a in self.arms]
        d.pop("source")
        d["suite"] = "bbob"
        return d

    def fingerprint(self) -> str:
        return cells.fingerprint(self.resolved())

    @property
    def num_runs(self) -> int:
        """Runs per function and dimension: instances x runs per instance."""
        return len(self.instances) * self.runs_per_instance


def is_bbob(raw: dict) -> bool:
    """True when a parsed TOML table is a BBOB study (``suite = "bbob"``)."""
    return isinstance(raw, dict) and "suite" in raw


def parse_ids(value: Any, key: str, low: int, high: int, where: str) -> tuple[int, ...]:
    """A list of integers or a string of ranges (``"1-5,8"``) as a sorted tuple, each in
    ``[low, high]``; ConfigError naming the key otherwise."""
    accepted = f"a list of integers in {low}..{high} or ranges such as \"{low}-{min(high, low + 4)}\""
    ids: list[int] = []
    if isinstance(value, str):
        try:
            for part in value.replace(" ", "").split(","):
                lo, sep, hi = part.partition("-")
                a, b = int(lo), int(hi) if sep else int(lo)
                if b < a:
                    raise ValueError
                ids.extend(range(a, b + 1))
        except ValueError:
            raise ConfigError(f"{where}: key {key!r} must be {accepted}; got {value!r}") from None
    elif isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool)
                                         for v in value):
        ids = list(value)
    else:
        raise ConfigError(f"{where}: key {key!r} must be {accepted}; got {value!r}")
    if not ids:
        raise ConfigError(f"{where}: key {key!r} is empty; accepted: {accepted}")
    bad = [v for v in ids if not low <= v <= high]
    if bad:
        raise ConfigError(f"{where}: key {key!r}: {bad[0]} is out of range; accepted: {accepted}")
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{where}: key {key!r} lists a value twice")
    return tuple(sorted(ids))


def load_bbob_config(path: str | Path) -> BbobConfig:
    """Read and validate a BBOB study file; raise ConfigError on any problem."""
    return parse_bbob_config(read_toml(path, ConfigError), str(Path(path)))


def parse_bbob_config(raw: dict, where: str = "<config>") -> BbobConfig:
    """Validate an already-parsed BBOB study table (see the module docstring)."""
    for key in raw:
        if key not in _KEYS:
            raise ConfigError(f"{where}: unknown key {key!r} in a BBOB study; accepted: "
                              f"{', '.join(_KEYS)}")
    values: dict[str, Any] = {}
    for key, kind in _SCALARS.items():
        if key in raw:
            values[key] = check_value(raw[key], kind, key, where=where, error=ConfigError)
    if values.pop("suite", "bbob") != "bbob":
        raise ConfigError(f"{where}: key 'suite' must be \"bbob\"; got {raw['suite']!r}")
    values.setdefault("name", Path(where).stem)
    if values.get("seed", 0) < 0:
        raise ConfigError(f"{where}: key 'seed' must be >= 0; got {values['seed']}")
    if not 1 <= values.get("budget", 2000) <= 10**7:
        raise ConfigError(f"{where}: key 'budget' (evaluations per dimension) must be in "
                          f"1..10000000; got {values['budget']}")
    if not 1 <= values.get("runs_per_instance", 1) <= 1000:
        raise ConfigError(f"{where}: key 'runs_per_instance' must be in 1..1000; got "
                          f"{values['runs_per_instance']}")
    if values.get("dtype", "float64") not in ("float32", "float64"):
        raise ConfigError(f"{where}: key 'dtype' must be one of float32, float64; got "
                          f"{values['dtype']!r}")
    if values.get("compile", "auto") not in compilation.MODES:
        raise ConfigError(f"{where}: key 'compile' must be one of "
                          f"{', '.join(compilation.MODES)}; got {values['compile']!r}")
    dims = raw.get("dims", [2, 3, 5, 10, 20])
    out: dict[str, Any] = {}
    out["dims"] = parse_ids(dims, "dims", 2, MAX_DIM, where)
    out["functions"] = parse_ids(raw.get("functions", "1-24"), "functions", 1, 24, where)
    out["instances"] = parse_ids(raw.get("instances", "1-15"), "instances", 1,
                                 bbob.MAX_INSTANCE, where)

    # the registry's name of each algorithm (an alias such as "astar" becomes "lattice")
    arms = [dataclasses.replace(a, algorithm=algorithms.canonical(a.algorithm))
            for a in parse_arms(raw, where)]
    labels = [a.label for a in arms]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"{where}: two arms share a label: {labels}")
    config = BbobConfig(arms=tuple(arms), source=where, **out, **values)
    for arm in config.arms:   # every arm built in every dimension now: bad options fail here
        for dim in config.dims:
            try:
                arm_shape(arm, dim, config.budget)
            except (ValueError, TypeError) as err:
                raise ConfigError(f"{where}: arm {arm.label!r} in {dim}-D: {err}") from None
    reference = config.reference
    if reference and reference not in labels:
        raise ConfigError(f"{where}: key 'reference' must be one of the arm labels {labels}; "
                          f"got {reference!r}")
    return config


def arm_shape(arm: Arm, dim: int, budget: int):
    """``(optimizer, params, initial, per_step)`` of ``arm`` in ``dim`` dimensions: its
    population (the ``population_size`` option, else the algorithm's rule) and the most steps
    ``budget x dim`` evaluations allow. ValueError when the budget does not cover the initial
    population and one step."""
    spec = algorithms.get(arm.algorithm)
    options = dict(arm.options)
    size = options.pop("population_size", None)
    size = spec.default_population(dim) if size is None else size
    if options.pop("num_steps", None) is not None:
        raise ValueError("num_steps is set by the budget in a BBOB study; leave it out")
    optimizer, params = spec.build(size, 1, **options)
    probe = Problem(fitness=bbob.fitness(1), lower=np.full(dim, -5.0), upper=np.full(dim, 5.0),
                    data=bbob.instance(1, 1, dim))
    initial, per_step = stopping.evals_per_step(optimizer, probe, params)
    total = budget * dim
    steps = (total - initial) // per_step
    if steps < 1:
        raise ValueError(f"the budget of {budget} x {dim} = {total} evaluations does not cover "
                         f"the {initial} of the initial population and {per_step} of one step "
                         f"(population_size {size}); accepted: budget >= "
                         f"{-(-(initial + per_step) // dim)}")
    optimizer, params = spec.build(size, int(steps), **options)
    return optimizer, params, int(initial), int(per_step)
