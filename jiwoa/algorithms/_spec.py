"""AlgorithmSpec: how an algorithm module describes itself to the registry.

Every algorithm module exports the same names: ``Config``, ``Params``, ``State``, ``StepInfo``,
``init``, ``step``, ``SPEC`` (and ``make = SPEC.make``). The spec declares the accepted range
of every parameter (:class:`Range`); one checker, :class:`ParamsCheck`, turns the declaration
into the ValueError a user sees, before anything is compiled.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Mapping

import jax
import numpy as np

from jiwoa.core import Optimizer, validate_counts

__all__ = ["AlgorithmSpec", "Range", "ParamsCheck"]


def _num(x: float) -> str:
    return "inf" if x == math.inf else "-inf" if x == -math.inf else f"{x:g}"


@dataclasses.dataclass(frozen=True)
class Range:
    """The accepted values of one parameter: a finite number in an interval.

    ``low``/``high`` are closed unless ``low_open``/``high_open`` (an infinite end is always
    open); ``note`` is a short explanation appended to the error message.
    """

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    note: str = ""

    def interval(self) -> str:
        left = "(" if self.low_open or self.low == -math.inf else "["
        right = ")" if self.high_open or self.high == math.inf else "]"
        return f"{left}{_num(self.low)}, {_num(self.high)}{right}"

    def holds(self, arr: np.ndarray) -> bool:
        above = arr > self.low if self.low_open else arr >= self.low
        below = arr < self.high if self.high_open else arr <= self.high
        return bool(np.all(np.isfinite(arr) & above & below))

    def message(self, name: str, value: Any) -> str:
        note = f" ({self.note})" if self.note else ""
        if self.low == -math.inf and self.high == math.inf:
            return f"{name} must be finite{note}; got {value!r}"
        return f"{name} must be in {self.interval()}{note}; got {value!r}"


@dataclasses.dataclass(frozen=True)
class ParamsCheck:
    """The parameter check of an algorithm, built from its declared ranges (hashable, so an
    :class:`Optimizer` holding it stays a static argument of ``jax.jit``).

    Raises TypeError for params of another type, ValueError naming the first parameter out
    of its range. Traced values (inside ``jit``/``vmap``) are skipped: they are checked where
    they enter, as host numbers.
    """

    params_type: type
    ranges: tuple[tuple[str, Range], ...]

    def __call__(self, params: Any) -> None:
        if not isinstance(params, self.params_type):
            where = self.params_type.__module__.rsplit(".", 1)[-1]
            raise TypeError(f"params must be {where}.{self.params_type.__name__}; got "
                            f"{type(params).__name__}")
        for name, rng in self.ranges:
            value = getattr(params, name)
            if isinstance(value, jax.core.Tracer):
                continue
            if not rng.holds(np.asarray(value, dtype=np.float64)):
                raise ValueError(rng.message(name, value))


@dataclasses.dataclass(frozen=True)
class AlgorithmSpec:
    """An algorithm: its Config and Params types, its pure ``init``/``step`` functions.

    Attributes:
      name: registry name.
      label: the name in reports and in the paper's tables (``IWOA``, ``A*``, ...).
      config_type: NamedTuple of static settings; has ``population_size`` and ``num_steps``.
      params_type: NamedTuple of dynamic numbers with defaults.
      init, step: ``init(config, key, problem, params)``, ``step(config, key, state, problem,
        params)``.
      choices: accepted values of the string-valued config fields.
      fixed: config fields the algorithm pins (WOA pins all four IWOA changes off).
      ranges: accepted range of each param (:class:`Range`); params not named are not checked.
      aliases: other registry names of the same algorithm (an old name kept working).
      description: one line for reports.
      defaults: where the default params come from (the literature, or jiwoa's own choice),
        one sentence for the report's "how each algorithm was tuned" section.
      tuned: the params whose defaults were chosen by measurements on jiwoa's own test
        functions (F1-F9), each with how; empty when every default is the literature's.
      population_rule: the algorithm's own rule for its population size from the dimension,
        ``rule(num_dims) -> int`` (CMA-ES: 4 + floor(3 ln D)); None: the library's default of
        30. Used where no size is given (:meth:`default_population`: the BBOB study,
        :func:`jiwoa.minimize`).
      family, shared: where several algorithms (or configs of one) can run as ONE compiled
        program with their differences as data: ``shared(config, params) -> (config,
        params)`` gives that program's config and params, and the program's Optimizer is
        named ``family`` (:meth:`shared_form`; WOA and IWOA: the whale family).
    """

    name: str
    label: str
    config_type: type
    params_type: type
    init: Callable
    step: Callable
    choices: Mapping[str, tuple] = dataclasses.field(default_factory=dict)
    fixed: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    ranges: Mapping[str, Range] = dataclasses.field(default_factory=dict)
    aliases: tuple[str, ...] = ()
    description: str = ""
    defaults: str = ""
    tuned: Mapping[str, str] = dataclasses.field(default_factory=dict)
    family: str = ""
    shared: Callable | None = None
    population_rule: Callable[[int], int] | None = None

    def __post_init__(self):
        for what, names in (("ranges", self.ranges), ("tuned", self.tuned)):
            unknown = [k for k in names if k not in self.params_type._fields]
            if unknown:
                raise ValueError(f"{what} of algorithm {self.name!r} name unknown params: "
                                 f"{unknown}")

    def default_population(self, num_dims: int) -> int:
        """The population size this algorithm takes in ``num_dims`` dimensions when none is
        given: :attr:`population_rule`'s, else 30."""
        return 30 if self.population_rule is None else int(self.population_rule(int(num_dims)))

    @property
    def check_params(self) -> ParamsCheck:
        """The check of this algorithm's params (from :attr:`ranges`)."""
        return ParamsCheck(self.params_type, tuple(self.ranges.items()))

    @property
    def config_fields(self) -> tuple[str, ...]:
        return tuple(f for f in self.config_type._fields if f not in self.fixed)

    @property
    def params_fields(self) -> tuple[str, ...]:
        return tuple(self.params_type._fields)

    def make(self, population_size: int = 30, num_steps: int = 500, **config: Any) -> Optimizer:
        """An Optimizer with this static configuration (validated; nothing compiled)."""
        validate_counts(population_size, num_steps)
        for key, value in config.items():
            if key not in self.config_fields:
                raise ValueError(
                    f"unknown config field {key!r} for algorithm {self.name!r}; accepted: "
                    f"{', '.join(self.config_fields) or 'none'}"
                )
            accepted = self.choices.get(key)
            if accepted is not None and value not in accepted:
                raise ValueError(
                    f"{key} of algorithm {self.name!r} must be one of {accepted}; got {value!r}"
                )
        cfg = self.config_type(population_size=int(population_size), num_steps=int(num_steps),
                               **{**config, **self.fixed})
        return Optimizer(name=self.name, config=cfg, init_fn=self.init, step_fn=self.step,
                         default_params=self.params_type(), check_params_fn=self.check_params)

    def shared_form(self, optimizer: Optimizer, params: Any) -> tuple[Optimizer, Any]:
        """``(optimizer, params)`` of the program that serves every variant of this
        algorithm's family (``shared``), the same numbers for this variant; unchanged where
        the algorithm has no shared form. ``params`` must already be validated (and cast):
        the shared Optimizer checks nothing."""
        if self.shared is None:
            return optimizer, params
        config, shared = self.shared(optimizer.config, params)
        if config == optimizer.config:
            return optimizer, params
        return Optimizer(name=self.family, config=config, init_fn=self.init, step_fn=self.step,
                         default_params=None, check_params_fn=None), shared

    def params(self, **values: Any):
        """Params with ``values`` replacing the defaults (validated)."""
        for key in values:
            if key not in self.params_fields:
                raise ValueError(
                    f"unknown parameter {key!r} for algorithm {self.name!r}; accepted: "
                    f"{', '.join(self.params_fields) or 'none'}"
                )
        params = self.params_type(**values)
        self.check_params(params)
        return params

    def build(self, population_size: int = 30, num_steps: int = 500, **options: Any):
        """Split ``options`` into config fields and params: ``(Optimizer, Params)``."""
        config = {k: v for k, v in options.items() if k in self.config_fields}
        values = {k: v for k, v in options.items() if k not in self.config_fields}
        unknown = [k for k in values if k not in self.params_fields]
        if unknown:
            raise ValueError(
                f"unknown option {unknown[0]!r} for algorithm {self.name!r}; accepted config "
                f"fields: {', '.join(self.config_fields) or 'none'}; params: "
                f"{', '.join(self.params_fields) or 'none'}"
            )
        return self.make(population_size, num_steps, **config), self.params(**values)
