"""jiwoa.numerics: the safe-math helpers against NumPy oracles (values, and finite gradients at
the guarded points) in float32 and float64, and the floating-dtype rule of ``float_dtype``.

Small fixed shapes; every check runs eagerly (no large programs to compile).
"""

import contextlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jiwoa import numerics as nm

DTYPES = (np.float32, np.float64)


@contextlib.contextmanager
def precision(dtype):
    """float64 checks run with JAX's 64-bit mode on."""
    with jax.enable_x64(dtype == np.float64):
        yield


def tol(dtype):
    return dict(rtol=1e-6 if dtype == np.float32 else 1e-14, atol=0.0)


def finite(tree):
    return all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(tree))


@pytest.mark.parametrize("dtype", DTYPES)
def test_safe_sqrt(dtype):
    with precision(dtype):
        x = np.asarray([0.0, 1e-30, 2.25, 4.0, -1.0], dtype)
        out = nm.safe_sqrt(jnp.asarray(x))
        assert out.dtype == dtype
        np.testing.assert_allclose(np.asarray(out), np.where(x > 0, np.sqrt(np.abs(x)), 0.0),
                                   **tol(dtype))
        # exactly the plain square root where unguarded
        pos = jnp.asarray(x[x > 0])
        np.testing.assert_array_equal(np.asarray(nm.safe_sqrt(pos)), np.asarray(jnp.sqrt(pos)))
        grad = jax.grad(lambda v: jnp.sum(nm.safe_sqrt(v)))(jnp.asarray(x))
        want = np.where(x > 0, 0.5 / np.sqrt(np.where(x > 0, x, 1.0)), 0.0)
        np.testing.assert_allclose(np.asarray(grad), want, **tol(dtype))
        assert float(grad[0]) == 0.0 and float(grad[-1]) == 0.0
        # a threshold: values at or below it count as zero
        small = nm.safe_sqrt(jnp.asarray(x), tiny=1e-20)
        assert float(small[1]) == 0.0 and float(small[2]) == 1.5
        # the same formula on the host
        np.testing.assert_allclose(nm.safe_sqrt(x, xp=np), np.where(x > 0, np.sqrt(np.abs(x)),
                                                                    0.0), **tol(dtype))


@pytest.mark.parametrize("dtype", DTYPES)
def test_safe_norm(dtype):
    with precision(dtype):
        v = np.asarray([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0], [1.0, 2.0, 2.0], [-1e-3, 0.0, 2e-3]],
                       dtype)
        out = nm.safe_norm(jnp.asarray(v))
        assert out.dtype == dtype and out.shape == (4,)
        np.testing.assert_allclose(np.asarray(out), np.linalg.norm(v, axis=-1), **tol(dtype))
        np.testing.assert_allclose(np.asarray(nm.safe_norm(jnp.asarray(v), axis=0)),
                                   np.linalg.norm(v, axis=0), **tol(dtype))
        grad = jax.grad(lambda a: jnp.sum(nm.safe_norm(a)))(jnp.asarray(v))
        norms = np.linalg.norm(v, axis=-1, keepdims=True)
        want = np.where(norms > 0, v / np.where(norms > 0, norms, 1.0), 0.0)
        np.testing.assert_allclose(np.asarray(grad), want, **tol(dtype))
        zero = jax.grad(nm.safe_norm)(jnp.zeros(3, dtype))
        assert finite(zero) and np.all(np.asarray(zero) == 0)
        # |v|^2 = 5e-6 is "zero" below a threshold of 1e-5
        assert float(nm.safe_norm(jnp.asarray(v), tiny=1e-5)[3]) == 0.0


@pytest.mark.parametrize("dtype", DTYPES)
def test_safe_norm_rows(dtype):
    with precision(dtype):
        v = np.asarray([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0], [1.0, 2.0, 2.0]], dtype)
        for k in (2, 3):
            rows = [jnp.asarray(v[:, i]) for i in range(k)]
            out = nm.safe_norm_rows(rows)
            assert out.dtype == dtype and out.shape == (3,)
            np.testing.assert_allclose(np.asarray(out), np.linalg.norm(v[:, :k], axis=-1),
                                       **tol(dtype))
        grads = jax.grad(lambda rows: jnp.sum(nm.safe_norm_rows(rows)))(
            [jnp.asarray(v[:, i]) for i in range(3)])
        want = v / np.where(np.linalg.norm(v, axis=-1, keepdims=True) > 0,
                            np.linalg.norm(v, axis=-1, keepdims=True), 1.0)
        np.testing.assert_allclose(np.stack([np.asarray(g) for g in grads], axis=-1), want,
                                   **tol(dtype))
        zero = jax.grad(lambda rows: nm.safe_norm_rows(rows))([jnp.zeros((), dtype)] * 3)
        assert finite(zero) and all(float(g) == 0.0 for g in zero)


@pytest.mark.parametrize("dtype", DTYPES)
def test_safe_normalize(dtype):
    with precision(dtype):
        v = np.asarray([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0], [1.0, -2.0, 2.0]], dtype)
        out = nm.safe_normalize(jnp.asarray(v))
        assert out.dtype == dtype and out.shape == v.shape
        norms = np.linalg.norm(v, axis=-1, keepdims=True)
        want = np.where(norms > 0, v / np.where(norms > 0, norms, 1.0), 0.0)
        np.testing.assert_allclose(np.asarray(out), want, rtol=10 * tol(dtype)["rtol"])
        np.testing.assert_allclose(np.asarray(nm.safe_normalize(jnp.asarray(v.T), axis=0)),
                                   want.T, rtol=10 * tol(dtype)["rtol"])
        # the Jacobian of v / |v| contracted with w is (w - u (u . w)) / |v|
        w = np.asarray([1.0, 0.5, -0.25], dtype)
        grad = jax.grad(lambda a: jnp.sum(nm.safe_normalize(a) @ jnp.asarray(w)))(jnp.asarray(v))
        u = want
        expect = np.where(norms > 0, (w[None, :] - u * (u @ w)[:, None])
                          / np.where(norms > 0, norms, 1.0), 0.0)
        np.testing.assert_allclose(np.asarray(grad), expect, rtol=10 * tol(dtype)["rtol"],
                                   atol=10 * float(np.finfo(dtype).eps))
        zero = jax.grad(lambda a: jnp.sum(nm.safe_normalize(a)))(jnp.zeros(3, dtype))
        assert finite(zero) and np.all(np.asarray(zero) == 0)
        assert np.all(np.asarray(nm.safe_normalize(jnp.asarray(v), tiny=30.0))[0] == 0)


@pytest.mark.parametrize("dtype", DTYPES)
def test_safe_atan2(dtype):
    with precision(dtype):
        y = np.asarray([0.0, 0.0, 1.0, -2.0, 0.5], dtype)
        x = np.asarray([0.0, -1.0, 0.0, 3.0, -0.5], dtype)
        out = nm.safe_atan2(jnp.asarray(y), jnp.asarray(x))
        assert out.dtype == dtype
        np.testing.assert_allclose(np.asarray(out), np.arctan2(y, x), **tol(dtype))
        assert float(out[0]) == 0.0
        # exactly the plain atan2 where unguarded
        np.testing.assert_array_equal(np.asarray(out[1:]),
                                      np.asarray(jnp.arctan2(jnp.asarray(y[1:]),
                                                             jnp.asarray(x[1:]))))
        gy, gx = jax.grad(lambda a, b: jnp.sum(nm.safe_atan2(a, b)), argnums=(0, 1))(
            jnp.asarray(y), jnp.asarray(x))
        r2 = np.where(x * x + y * y > 0, x * x + y * y, 1.0)
        np.testing.assert_allclose(np.asarray(gy), np.where(r2 > 0, x / r2, 0.0), **tol(dtype))
        np.testing.assert_allclose(np.asarray(gx), np.where(r2 > 0, -y / r2, 0.0), **tol(dtype))
        assert float(gy[0]) == 0.0 and float(gx[0]) == 0.0


@pytest.mark.parametrize("dtype", DTYPES)
def test_dot3_and_cross3(dtype):
    with precision(dtype):
        rng = np.random.default_rng(3)
        a, b = rng.normal(size=(2, 4, 3)).astype(dtype)
        ra = tuple(jnp.asarray(a[:, i]) for i in range(3))
        rb = tuple(jnp.asarray(b[:, i]) for i in range(3))
        dot = nm.dot3(ra, rb)
        assert dot.dtype == dtype and dot.shape == (4,)
        np.testing.assert_allclose(np.asarray(dot), np.sum(a * b, axis=-1), rtol=1e-5
                                   if dtype == np.float32 else 1e-13)
        cross = nm.cross3(ra, rb)
        assert isinstance(cross, tuple) and len(cross) == 3
        np.testing.assert_allclose(np.stack([np.asarray(c) for c in cross], axis=-1),
                                   np.cross(a, b), rtol=1e-5 if dtype == np.float32 else 1e-13,
                                   atol=1e-6 if dtype == np.float32 else 1e-14)
        # scalars work too, and a x a = 0
        s = tuple(jnp.asarray(c, dtype) for c in (1.0, 2.0, 3.0))
        assert float(nm.dot3(s, s)) == 14.0
        assert all(float(c) == 0.0 for c in nm.cross3(s, s))
        # gradients: d(a . b)/da = b; at zero vectors finite (0 for the cross product's sum)
        g = jax.grad(lambda r: nm.dot3(r, rb).sum())(ra)
        np.testing.assert_array_equal(np.stack([np.asarray(x) for x in g], axis=-1), b)
        z = (jnp.zeros((), dtype),) * 3
        assert finite(jax.grad(lambda r: sum(nm.cross3(r, r)) + nm.dot3(r, r))(z))


def test_float_dtype_rule():
    with jax.enable_x64(False):
        assert nm.float_dtype(None) == np.float32
        assert nm.float_dtype("float16") == np.float16
        assert nm.float_dtype(jnp.bfloat16) == jnp.bfloat16
        assert nm.float_dtype(np.float32) == np.float32
        with pytest.raises(ValueError, match="dtype.*64-bit"):
            nm.float_dtype(np.float64)
        for bad in (np.int32, "int8", "nonsense", bool):
            with pytest.raises(ValueError, match="dtype must be a floating dtype"):
                nm.float_dtype(bad)
    with jax.enable_x64(True):
        assert nm.float_dtype(None) == np.float64 == nm.resolve_dtype(None)
        assert nm.float_dtype("float64") == np.float64
    # resolve_dtype: float32 / float64 only
    with pytest.raises(ValueError, match="'float32' or 'float64'"):
        nm.resolve_dtype("float16")
