"""Cubic B-spline matrices (section 5.2) against scipy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.interpolate import BSpline, make_interp_spline

from jiwoa.uav import spline

SIZES = [4, 6, 10, 20]


@pytest.mark.parametrize("n", SIZES)
def test_basis_matches_scipy_and_sums_to_one(n):
    knots = spline.clamped_knots(n)
    u = np.concatenate([np.linspace(0, 1, 57), [0.0, 1.0]])
    ours = spline.basis(u, knots)
    theirs = BSpline.design_matrix(u, knots, 3).toarray()
    np.testing.assert_allclose(ours, theirs, atol=1e-14)
    np.testing.assert_allclose(ours.sum(axis=1), 1.0, atol=1e-14)
    assert np.all(ours >= -1e-15)


@pytest.mark.parametrize("n", SIZES)
@given(seed=st.integers(0, 2**31 - 1))
def test_interpolation_matrix_equals_scipy_interpolating_spline(n, seed):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-10, 10, (n, 3))
    S = spline.interpolation_matrix(n, 41)
    ours = S @ points
    ref = make_interp_spline(spline.node_parameters(n), points, k=3,
                             t=spline.clamped_knots(n))(np.linspace(0, 1, 41))
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("n", SIZES)
def test_curve_passes_through_every_point_and_rows_sum_to_one(n):
    samples = 3 * (n - 1) + 1  # node parameters i / (n - 1) are among the samples
    S = spline.interpolation_matrix(n, samples)
    rng = np.random.default_rng(n)
    points = rng.uniform(-1, 1, (n, 2))
    np.testing.assert_allclose((S @ points)[::3], points, atol=1e-10)
    np.testing.assert_allclose(S.sum(axis=1), 1.0, atol=1e-12)
    assert np.linalg.cond(spline.basis(spline.node_parameters(n), spline.clamped_knots(n))) < 1e3


def test_matrix_product_is_differentiable_and_vmappable():
    S = jnp.asarray(spline.interpolation_matrix(6, 30), jnp.float32)

    def length(points):
        seg = jnp.diff(S @ points, axis=0)
        return jnp.sum(jnp.sqrt(jnp.sum(seg * seg, axis=1) + 1e-12))

    pts = jax.random.uniform(jax.random.key(0), (5, 6, 3))
    lengths = jax.vmap(length)(pts)
    grads = jax.vmap(jax.grad(length))(pts)
    assert lengths.shape == (5,) and grads.shape == (5, 6, 3)
    assert np.all(np.isfinite(np.asarray(grads)))
    np.testing.assert_allclose(lengths[2], length(pts[2]), rtol=1e-6)


def test_bad_sizes():
    with pytest.raises(ValueError, match="num_points must be an integer >= 4"):
        spline.interpolation_matrix(3, 10)
    with pytest.raises(ValueError, match="num_samples must be an integer >= 2"):
        spline.interpolation_matrix(5, 1)
    assert not spline.interpolation_matrix(5, 10).flags.writeable


@pytest.mark.parametrize("n", [4, 6, 10])
def test_control_matrix_is_the_clamped_design_matrix(n):
    """Waypoints as control points (section 5.2's formula read literally): scipy's design matrix,
    rows summing to 1, the curve starting and ending at the first and last point."""
    u = np.linspace(0.0, 1.0, 33)
    N = spline.control_matrix(n, 33)
    ref = BSpline.design_matrix(u, spline.clamped_knots(n), 3).toarray()
    np.testing.assert_allclose(N, ref, atol=1e-12)
    np.testing.assert_allclose(N.sum(axis=1), 1.0, atol=1e-12)
    pts = np.random.default_rng(n).normal(size=(n, 3))
    curve = N @ pts
    np.testing.assert_allclose(curve[0], pts[0], atol=1e-12)
    np.testing.assert_allclose(curve[-1], pts[-1], atol=1e-12)
    assert np.all(N >= -1e-15)  # convex combinations: the curve stays in the hull
    with pytest.raises(ValueError, match="num_points"):
        spline.control_matrix(3, 10)
