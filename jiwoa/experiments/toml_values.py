"""Checks of TOML values, shared by the experiment files (:mod:`jiwoa.experiments.config`) and
the plan files (:mod:`jiwoa.experiments.plan_config`).

One rule for every file: an ``int`` key takes an integer (not a boolean), a ``float`` key takes
any FINITE real number (integers included; TOML's ``inf``, ``-inf`` and ``nan`` are rejected,
naming the key), any other kind is an ``isinstance`` check. Errors are raised as the caller's
error class (``ConfigError``, ``PlanConfigError``) and name the file, the key, the expected
type and the accepted range.
"""

from __future__ import annotations

import math
import numbers
import tomllib
from pathlib import Path
from typing import Any

__all__ = ["value_ok", "expected", "check_value", "read_toml"]


def value_ok(value: Any, kind: type) -> bool:
    """Whether ``value`` (as TOML parsed it) is a valid ``kind``: ``int``: an integer, not a
    bool; ``float``: a finite real number (int or float), not a bool; else ``isinstance``."""
    if kind is int:
        return isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if kind is float:
        if not isinstance(value, numbers.Real) or isinstance(value, bool):
            return False
        try:
            return math.isfinite(value)
        except OverflowError:   # an integer too large for a float
            return False
    return isinstance(value, kind)


def expected(kind: type, low: Any = None, high: Any = None) -> str:
    """What a key of ``kind`` (in ``[low, high]``, either end optional) accepts, in words:
    ``"a int in [1, 100000]"``, ``"a finite float >= 0"``."""
    text = "a finite float" if kind is float else f"a {kind.__name__}"
    if low is not None and high is not None:
        return f"{text} in [{low}, {high}]"
    if low is not None:
        return f"{text} >= {low}"
    if high is not None:
        return f"{text} <= {high}"
    return text


def check_value(value: Any, kind: type, key: str, *, where: str, error: type[Exception],
                low: Any = None, high: Any = None) -> Any:
    """``value`` as a ``kind`` (``float(3)`` for a float key), or raise ``error`` naming
    ``where`` (the file), ``key``, the expected type and the accepted range ``[low, high]``
    (either end optional) when ``value`` is of another type, not finite or out of range."""
    if not value_ok(value, kind):
        raise error(f"{where}: key {key!r} must be {expected(kind, low, high)}; got "
                    f"{type(value).__name__} {value!r}")
    value = kind(value)
    if (low is not None and value < low) or (high is not None and value > high):
        if high is None:
            accepted = f">= {low}"
        elif low is None:
            accepted = f"<= {high}"
        else:
            accepted = f"in [{low}, {high}]"
        raise error(f"{where}: key {key!r} must be {accepted}; got {value}")
    return value


def read_toml(path: str | Path, error: type[Exception]) -> dict:
    """The parsed TOML file ``path``; ``error`` naming the file when it is missing or not
    valid TOML."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as err:
        raise error(f"{path}: not valid TOML: {err}") from None
