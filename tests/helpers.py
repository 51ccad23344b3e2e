"""Small things several test files share: a TOML writer for plan files, the tiny 2-D scene,
and the sums by which a seeded run is pinned."""

from __future__ import annotations

import json

import numpy as np

# three circles in a 20 x 20 box: every planner test's scene (one shape: one compile)
TINY_SCENE_RAW = {
    "kind": "2d", "lower": [0.0, 0.0], "upper": [20.0, 20.0], "start": [1.0, 1.0],
    "goal": [19.0, 19.0], "safety_radius": 0.5,
    "obstacles": [{"shape": "circle", "center": [10.0, 10.0], "radius": 3.0},
                  {"shape": "circle", "center": [5.0, 14.0], "radius": 2.0},
                  {"shape": "circle", "center": [15.0, 5.0], "radius": 2.0}],
}


def toml_text(d: dict, prefix: str = "") -> str:
    """``d`` as TOML: scalars and lists as keys, dicts as tables, lists of dicts as arrays of
    tables (nested names carry the prefix)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict) or (isinstance(v, list) and v and isinstance(v[0], dict)):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {json.dumps(v)}")
    out = "\n".join(lines) + "\n"
    for k, v in tables:
        name = f"{prefix}{k}"
        if isinstance(v, list):
            for item in v:
                out += f"\n[[{name}]]\n" + toml_text(item, name + ".")
        else:
            out += f"\n[{name}]\n" + toml_text(v, name + ".")
    return out


# Pinned seeded runs. XLA's CPU code depends on the host's instruction set (FMA contraction,
# vector width), so the bits of a run are a property of the code, the jax/jaxlib versions, the
# XLA level AND the machine: a sha256 of a run taken on one machine fails on another. A run
# pinned in a test file is pinned by four sums (run_sums), compared to a relative tolerance
# (PINNED_RTOL) that rounding passes and any change of what the run does fails. Measured on the
# pinned runs (GA, IGA, ABC, IABC on F4, WOA and IWOA on F1 and F8), AVX2 with FMA against AVX
# and SSE4.2 without it (XLA_FLAGS=--xla_cpu_max_isa=AVX or SSE4_2): at most 4.1e-6 in float32
# (IGA, whose adaptive probabilities follow the fitness) and 2.7e-15 in float64. A run whose
# greedy or selection comparisons meet two values within rounding of each other takes another
# path on another machine, which no tolerance covers: such a run (in practice a float32 one) is
# not pinned.
PINNED_RTOL = {"float32": 2e-5, "float64": 1e-12}


def run_sums(state, trace) -> list[float]:
    """Four float64 sums over a run: the trials' best fitness, |best-so-far| over every step of
    every trial, |fitness| of the final populations and the squares of their positions."""
    def f64(a):
        return np.asarray(a, np.float64)
    return [float(np.sum(f64(state.best_fitness))), float(np.sum(np.abs(f64(trace.curve)))),
            float(np.sum(np.abs(f64(state.fitness)))),
            float(np.sum(np.square(f64(state.positions))))]


def assert_pinned_run(state, trace, want, dtype: str) -> None:
    """The run's :func:`run_sums` equal the pinned ``want`` to ``PINNED_RTOL[dtype]``."""
    np.testing.assert_allclose(run_sums(state, trace), want, rtol=PINNED_RTOL[dtype], atol=0)
