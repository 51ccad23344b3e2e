"""Benchmark functions F1..F9, F1s..F6s: optima, lower bound f*, NumPy oracle, shifted variants.

The oracle (tests/reference/functions_np.py) is an independent float64 NumPy transcription of
the published definitions. Each problem's batched fitness is jitted once at module
scope and always called with batch sizes from ``BATCH_SIZES``, so each function compiles at most
once per (batch size, dtype). float64 runs use the ``jax.enable_x64(True)`` context manager, never
a global switch, since other test modules run in float32 in the same process.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jiwoa import problems

try:  # tests/ is on sys.path under pytest's default "prepend" import mode
    from reference import functions_np as ref
except ImportError:  # pragma: no cover - when tests/ is a package
    from tests.reference import functions_np as ref

BASE = tuple(f"F{i}" for i in range(1, 10))
SHIFTED = tuple(f"F{i}s" for i in range(1, 7))
ALL = BASE + SHIFTED
BATCH_SIZES = (1, 7, 64)
# Sampling radius, as a fraction of the half-width, around the known minimiser; 1.0: whole box.
RADII = (1.0, 1e-2, 1e-4)

# One jitted batched fitness per problem, built once: repeated calls reuse the compiled program.
EVAL = {name: jax.jit(jax.vmap(problems.get(name).fitness)) for name in ALL}

# |f(x*) - f*| allowed, relative to 1 + |f*|. F7's x* is given to 5 decimals, F9's to 5 (f(x*)
# is 3.8e-9 above f* in float64), F8's to 6; the others' minimisers are exact.
TOL32 = {"F7": 1e-4}
TOL64 = {"F7": 1e-8, "F8": 1e-10, "F9": 1e-8}
DEFAULT_TOL32 = 1e-5  # F5 gives ~9.5e-7 at x = 0 in float32 (20 + e - 20 - e rounding)
DEFAULT_TOL64 = 1e-12


def base_of(name: str) -> str:
    return name[:-1] if name.endswith("s") else name


def oracle(name: str):
    """The NumPy reference of ``name``; shifted variants use jiwoa's offset o = problem.argmin."""
    base = ref.FUNCTIONS[base_of(name)]
    if name in SHIFTED:
        return ref.shifted(base, problems.get(name).argmin, ref.TABLE[base_of(name)][5])
    return base


def evaluate(name: str, points: np.ndarray, dtype) -> np.ndarray:
    """jiwoa's fitness of ``points`` [n, d] in ``dtype`` (float64 needs the x64 context)."""
    assert points.shape[0] in BATCH_SIZES  # keep to the compiled shapes
    out = EVAL[name](jnp.asarray(points, dtype))
    assert out.shape == (points.shape[0],)
    assert out.dtype == np.dtype(dtype)
    return np.asarray(out)


def sample(name: str, n: int, seed: int, radius: float) -> np.ndarray:
    """``n`` float64 points uniform in the box, or in the box around x* of ``radius`` half-widths."""
    p = problems.get(name)
    lo = np.asarray(p.lower, np.float64)
    hi = np.asarray(p.upper, np.float64)
    rng = np.random.default_rng(seed)
    if radius >= 1.0:
        return rng.uniform(lo, hi, size=(n, p.num_dims))
    centre = np.asarray(p.argmin, np.float64)
    half = radius * (hi - lo) / 2.0
    return np.clip(rng.uniform(centre - half, centre + half, size=(n, p.num_dims)), lo, hi)


def argmin_batch(name: str) -> np.ndarray:
    return np.asarray(problems.get(name).argmin, np.float64)[None, :]  # batch size 1


# ----------------------------------------------------------------------------------------------
# f(x*) == f*


@pytest.mark.parametrize("name", ALL)
def test_value_at_argmin_float32(name):
    p = problems.get(name)
    value = evaluate(name, argmin_batch(name), jnp.float32)[0]
    tol = TOL32.get(base_of(name), DEFAULT_TOL32) * (1.0 + abs(p.optimum))
    assert abs(float(value) - p.optimum) <= tol, (name, float(value), p.optimum)


@pytest.mark.parametrize("name", ALL)
def test_value_at_argmin_float64(name):
    p = problems.get(name)
    with jax.enable_x64(True):
        value = evaluate(name, argmin_batch(name), jnp.float64)[0]
    tol = TOL64.get(base_of(name), DEFAULT_TOL64) * (1.0 + abs(p.optimum))
    assert abs(float(value) - p.optimum) <= tol, (name, float(value), p.optimum)


@pytest.mark.parametrize("name", BASE)
def test_oracle_value_at_table_argmin(name):
    """The oracle itself reproduces the table's f* at the table's x* (checks the transcription)."""
    f, _, _, _, fstar, xstar = ref.TABLE[name]
    tol = TOL64.get(name, DEFAULT_TOL64) * (1.0 + abs(fstar)) + 1e-12  # table f*: 12 decimals
    assert abs(float(f(np.asarray(xstar))) - fstar) <= tol


# ----------------------------------------------------------------------------------------------
# f(x) >= f* on the box


@pytest.mark.parametrize("name", ALL)
@settings(max_examples=20, deadline=None)
@given(n=st.sampled_from(BATCH_SIZES), seed=st.integers(0, 2**32 - 1),
       radius=st.sampled_from(RADII))
def test_no_value_below_optimum_float32(name, n, seed, radius):
    p = problems.get(name)
    values = evaluate(name, sample(name, n, seed, radius), jnp.float32)
    assert np.all(np.isfinite(values))
    eps = 1e-5 * (1.0 + abs(p.optimum))
    assert values.min() >= p.optimum - eps, (name, float(values.min()), p.optimum)


# ----------------------------------------------------------------------------------------------
# NumPy oracle agreement in float64


@pytest.mark.parametrize("name", ALL)
@settings(max_examples=20, deadline=None)
@given(n=st.sampled_from(BATCH_SIZES), seed=st.integers(0, 2**32 - 1),
       radius=st.sampled_from(RADII))
def test_matches_numpy_oracle_float64(name, n, seed, radius):
    points = sample(name, n, seed, radius)
    expected = oracle(name)(points)
    with jax.enable_x64(True):
        got = evaluate(name, points, jnp.float64)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_float64_context_does_not_leak():
    with jax.enable_x64(True):
        assert jnp.zeros(()).dtype == jnp.float64
    assert jnp.zeros(()).dtype == jnp.float32


# ----------------------------------------------------------------------------------------------
# shifted variants


@pytest.mark.parametrize("name", SHIFTED)
def test_shifted_argmin_off_centre_inside_box(name):
    p = problems.get(name)
    lo, hi = np.asarray(p.lower), np.asarray(p.upper)
    o = np.asarray(p.argmin, np.float64)
    assert o.shape == (p.num_dims,)
    assert np.all((o > lo) & (o < hi))
    half = (hi - lo) / 2.0
    distance = np.abs(o - (hi + lo) / 2.0) / half
    assert distance.min() >= 0.3, distance.min()
    assert distance.max() <= 0.8, distance.max()  # documented: 30% .. 80% of the half-width
    signs = np.sign(o - (hi + lo) / 2.0)
    assert (signs > 0).any() and (signs < 0).any()  # documented: random signs
    base_xstar = np.asarray(ref.TABLE[base_of(name)][5])
    assert np.all(np.abs(o - base_xstar) > 0.1 * half)  # the optimum really moved


@pytest.mark.parametrize("name", SHIFTED)
def test_shifted_same_problem_data_as_base(name):
    p, b = problems.get(name), problems.get(base_of(name))
    assert p.optimum == b.optimum
    assert p.num_dims == b.num_dims
    np.testing.assert_array_equal(np.asarray(p.lower), np.asarray(b.lower))
    np.testing.assert_array_equal(np.asarray(p.upper), np.asarray(b.upper))
    assert p.fitness is not b.fitness


@pytest.mark.parametrize("name", SHIFTED)
def test_shifted_value_at_argmin_equals_base_value(name):
    base = base_of(name)
    with jax.enable_x64(True):
        shifted_value = evaluate(name, argmin_batch(name), jnp.float64)[0]
        base_value = evaluate(base, argmin_batch(base), jnp.float64)[0]
        # ... and the shifted function is NOT minimal at the base minimiser
        off_value = evaluate(name, argmin_batch(base), jnp.float64)[0]
    assert abs(float(shifted_value) - float(base_value)) <= 1e-12
    assert off_value > problems.get(name).optimum + 1e-3


def test_shift_offsets_differ_between_functions():
    # F1s, F2s share dim and box with each other; their offsets must not coincide.
    o1 = np.asarray(problems.get("F1s").argmin)
    o2 = np.asarray(problems.get("F2s").argmin)
    assert not np.allclose(o1, o2)


# ----------------------------------------------------------------------------------------------
# registry and Problem attributes


def test_names():
    assert problems.names() == ALL
    assert problems.names(shifted=False) == BASE


@pytest.mark.parametrize("bad", ["F10", "F0", "f1", "F7s", "F1S", "", "sphere", 1, None])
def test_get_unknown_raises_naming_accepted(bad):
    with pytest.raises(ValueError) as info:
        problems.get(bad)
    message = str(info.value)
    for name in ALL:
        assert name in message, (name, message)


def test_get_is_cached():
    assert problems.get("F3") is problems.get("F3")
    assert problems.get("F3s").fitness is problems.get("F3s").fitness


@pytest.mark.parametrize("name", ALL)
def test_problem_attributes_match_table(name):
    _, dim, lo, hi, fstar, xstar = ref.TABLE[base_of(name)]
    p = problems.get(name)
    assert p.name == name
    assert p.dim == p.num_dims == dim
    assert np.shape(p.lower) == np.shape(p.upper) == (dim,)
    np.testing.assert_array_equal(np.asarray(p.lower), np.full(dim, lo))
    np.testing.assert_array_equal(np.asarray(p.upper), np.full(dim, hi))
    assert p.optimum == pytest.approx(fstar, abs=1e-11)  # the table gives 12 decimals
    assert len(p.argmin) == dim
    if name in BASE:
        assert p.argmin == tuple(xstar)


def test_dims_and_boxes_as_documented():
    """Spelled out once, independently of the oracle table."""
    dims = [problems.get(n).dim for n in BASE]
    assert dims == [30, 30, 30, 30, 30, 30, 2, 3, 4]
    boxes = [(float(problems.get(n).lower[0]), float(problems.get(n).upper[0])) for n in BASE]
    assert boxes == [(-100.0, 100.0), (-100.0, 100.0), (-30.0, 30.0), (-5.12, 5.12),
                     (-32.0, 32.0), (-600.0, 600.0), (-65.536, 65.536), (0.0, 1.0), (0.0, 10.0)]
