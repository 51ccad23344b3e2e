"""The names the command line accepts, in plain Python (no jax, no NumPy).

``jiwoa`` checks its arguments (``--functions``, ``--shifted``, ``--export``) against these
before it imports anything heavy, so that an argument error answers at once. They are copies:
the sources are :func:`jiwoa.problems.names` and :mod:`jiwoa.uav.export`, which build the
problems and write the files, and ``tests/test_cli_start.py`` checks that each copy equals
its source.
"""

from __future__ import annotations

from typing import Sequence

__all__ = ["PAPER_FUNCTIONS", "SHIFTED_FUNCTIONS", "ROTATED_FUNCTIONS", "PROBLEM_NAMES",
           "EXPORT_FORMATS", "EXPORT_TOLERANCE", "parse_export_formats"]

PAPER_FUNCTIONS = tuple(f"F{i}" for i in range(1, 10))
SHIFTED_FUNCTIONS = tuple(f"F{i}s" for i in range(1, 7))
ROTATED_FUNCTIONS = tuple(f"F{i}r" for i in range(1, 7))
# jiwoa.problems.names(rotated=True), in its order
PROBLEM_NAMES = PAPER_FUNCTIONS + SHIFTED_FUNCTIONS + ROTATED_FUNCTIONS

EXPORT_FORMATS = ("plan", "wpl", "geojson", "csv")   # jiwoa.uav.export.FORMATS
EXPORT_TOLERANCE = 0.5                               # jiwoa.uav.export.DEFAULT_TOLERANCE, metres


def parse_export_formats(value: str | Sequence[str], name: str = "export") -> tuple[str, ...]:
    """:func:`jiwoa.uav.export.parse_formats`, same results and messages: ``"plan,wpl"`` or
    ``["plan", "wpl"]`` -> the format names, each once, in order; a ValueError naming ``name``
    and the accepted values otherwise."""
    names = ([t.strip() for t in value.split(",")] if isinstance(value, str)
             else [str(t) for t in value])
    names = [n for n in names if n]
    if not names:
        raise ValueError(f"no {name} format given; accepted: {', '.join(EXPORT_FORMATS)}")
    for n in names:
        if n not in EXPORT_FORMATS:
            raise ValueError(f"unknown {name} format {n!r}; accepted: "
                             f"{', '.join(EXPORT_FORMATS)}")
    return tuple(dict.fromkeys(names))
