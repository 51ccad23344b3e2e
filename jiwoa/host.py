"""Objectives that live outside JAX: NumPy batch functions and plain Python functions.

:func:`host_fitness` wraps a host function as the point fitness of a :class:`jiwoa.Problem`,
through ``jax.pure_callback`` with ``vmap_method="expand_dims"``: under the library's vmap over
the population and its vmap over the trials the callback receives every point of every trial
of one evaluation site at once, ``[num_trials, size, num_dims]``, so a step of 50 trials is ONE
host call, not 50 (or 1,500).

* ``"numpy"``: ``fun(X)`` takes a ``[n, num_dims]`` NumPy array and returns ``[n]`` values;
  jiwoa calls it once per evaluation site of a step (once per step for every algorithm but
  ABC and IABC, which evaluate twice: the employed and the onlooker phase), with ``n`` the
  site's size times the number of trials.
* ``"python"``: ``fun(x)`` takes one point ``[num_dims]`` and returns a number; jiwoa loops
  over the points on the host (the slow path: one Python call per point, for code that cannot
  take a batch).

The points arrive in the run dtype (float32 unless ``dtype="float64"``); the values are cast to
it, and NaN counts as +inf as for every objective. An exception raised by ``fun`` during a run
is kept (the remaining calls of the run return NaN without calling ``fun``) and re-raised by
:meth:`HostObjective.raise_if_failed`, which :func:`jiwoa.minimize` calls after the run: the
user sees their own exception, not one from inside XLA.

:func:`detect_objective` is the ``objective="auto"`` rule: a function JAX can trace on an
abstract point (``jax.eval_shape``, nothing compiled, nothing called on the host) is a JAX
objective; otherwise it is probed on the host with three points of the box, as a batch and
point by point (up to four calls, not counted as evaluations), and is ``"numpy"`` when the
batch call returns one value per point that agrees with the point calls (or the point calls
fail), ``"python"`` when only the point calls work. Pass ``objective=`` explicitly to skip the
probes (one validation call remains).

Above :mod:`jiwoa.core` in the house; imports nothing of jiwoa.
"""

from __future__ import annotations

import weakref
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["OBJECTIVES", "HostObjective", "detect_objective", "host_fitness", "check_host"]

OBJECTIVES = ("auto", "jax", "numpy", "python")


class HostObjective:
    """A host function as a JAX point fitness (:func:`host_fitness`), with call counters.

    Attributes:
      fun: the user's function; mode: ``"numpy"`` or ``"python"``.
      calls: host calls made so far (one per evaluation site of a batched step);
      points: points evaluated so far; error: the first exception ``fun`` raised, or None.
    """

    def __init__(self, fun: Callable, mode: str, num_dims: int, dtype: Any):
        self.fun = fun
        self.mode = mode
        self.num_dims = int(num_dims)
        self.dtype = np.dtype(dtype)
        self.calls = 0
        self.points = 0
        self.error: BaseException | None = None
        self.__name__ = getattr(fun, "__name__", "fun")

    # -- the host side
    def values(self, x: np.ndarray) -> np.ndarray:
        """Values of a batch ``[..., num_dims]`` as an array of shape ``[...]`` in the run dtype."""
        x = np.asarray(x)
        if self.dtype == np.float64:   # [..., num_dims, 2] uint32 halves (_wire)
            x = np.ascontiguousarray(x).view(np.float64).reshape(x.shape[:-1])
        lead = x.shape[:-1]
        flat = x.reshape(-1, self.num_dims)
        if self.error is not None:
            return self._wire(np.full(lead, np.nan, self.dtype))
        self.calls += 1
        self.points += flat.shape[0]
        try:
            out = self._call(flat)
        except Exception as err:  # kept and re-raised on the host after the run
            self.error = err
            return self._wire(np.full(lead, np.nan, self.dtype))
        return self._wire(out.astype(self.dtype).reshape(lead))

    def _wire(self, values: np.ndarray) -> np.ndarray:
        """float64 arrays travel both ways as their two uint32 halves: JAX canonicalises a
        callback's arguments and results in XLA's calling thread, where the caller's
        ``jax.enable_x64`` context is not in force, and would turn float64 into float32."""
        if self.dtype == np.float64:
            return np.ascontiguousarray(values).view(np.uint32).reshape(values.shape + (2,))
        return values

    def _call(self, flat: np.ndarray) -> np.ndarray:
        if self.mode == "numpy":
            out = np.asarray(self.fun(flat))
            if out.shape != (flat.shape[0],):
                raise ValueError(f"objective='numpy': fun(X) must return shape ({flat.shape[0]},) "
                                 f"for X of shape {flat.shape}; it returned shape {out.shape}")
        else:
            out = np.empty(flat.shape[0], np.float64)
            for i, row in enumerate(flat):
                value = np.asarray(self.fun(row))
                if value.shape != ():
                    raise ValueError("objective='python': fun(x) must return one number for a "
                                     f"point of shape {row.shape}; it returned shape {value.shape}")
                out[i] = value
        if not (np.issubdtype(out.dtype, np.floating) or np.issubdtype(out.dtype, np.integer)
                or out.dtype == np.bool_):
            raise ValueError(f"fun must return real numbers; got dtype {out.dtype}")
        return out

    # -- the JAX side
    def __call__(self, x: jax.Array) -> jax.Array:
        if self.dtype == np.float64:
            shape = jax.ShapeDtypeStruct(x.shape[:-1] + (2,), np.uint32)
            halves = jax.pure_callback(self.values, shape,
                                       jax.lax.bitcast_convert_type(x, jnp.uint32),
                                       vmap_method="expand_dims")
            return jax.lax.bitcast_convert_type(halves, jnp.float64)
        shape = jax.ShapeDtypeStruct(x.shape[:-1], self.dtype)
        return jax.pure_callback(self.values, shape, x, vmap_method="expand_dims")

    def raise_if_failed(self) -> None:
        """Re-raise the first exception ``fun`` raised during the run, if any."""
        if self.error is not None:
            err, self.error = self.error, None
            raise RuntimeError(f"the objective {self.__name__!r} raised "
                               f"{type(err).__name__}: {err}") from err


# one HostObjective per (function, mode, dimension, dtype), so that a second minimize of the
# same function reuses the compiled program: the wrapper is part of the program's identity
# (JAX keeps programs with host callbacks in memory only, never in the persistent cache)
_WRAPPERS: "weakref.WeakKeyDictionary[Callable, dict]" = weakref.WeakKeyDictionary()


def host_fitness(fun: Callable, mode: str, num_dims: int, dtype: Any) -> HostObjective:
    """``fun`` as a point fitness ``x: [num_dims] -> scalar`` of a Problem (module docstring).

    The same function in the same mode, dimension and dtype gets the same wrapper back (its
    counters keep counting; an error kept from an earlier run is cleared), so that its compiled
    programs are reused within the process."""
    if mode not in ("numpy", "python"):
        raise ValueError(f"mode must be 'numpy' or 'python'; got {mode!r}")
    key = (mode, int(num_dims), np.dtype(dtype).str)
    try:
        table = _WRAPPERS.setdefault(fun, {})
    except TypeError:   # not weakly referenceable (a builtin, a callable without __weakref__)
        return HostObjective(fun, mode, num_dims, dtype)
    wrapper = table.get(key)
    if wrapper is None:
        wrapper = table[key] = HostObjective(fun, mode, num_dims, dtype)
    wrapper.error = None
    return wrapper


def _probe_points(lower: np.ndarray, upper: np.ndarray, dtype: Any) -> np.ndarray:
    """Three points of the box (its centre and two interior points), deterministic."""
    frac = np.asarray([[0.5], [0.3], [0.7]])
    shift = np.linspace(0.0, 0.1, lower.shape[0])[None, :]
    return (lower + (frac + shift * np.asarray([[0.0], [1.0], [-1.0]])) * (upper - lower)).astype(
        dtype)


def _describe(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}"


def check_host(fun: Callable, mode: str, lower: np.ndarray, upper: np.ndarray,
               dtype: Any) -> None:
    """One validation call of ``fun`` in ``mode`` on the box's centre (before compiling)."""
    probe = HostObjective(fun, mode, lower.shape[0], dtype)
    points = _probe_points(lower, upper, dtype)[:1]
    try:
        probe._call(points)
    except Exception as err:
        what = ("fun(X) on X of shape (1, {d})" if mode == "numpy"
                else "fun(x) on x of shape ({d},)").format(d=lower.shape[0])
        raise ValueError(f"objective={mode!r}: {what} failed: {_describe(err)}") from err


def _traces(fun: Callable, num_dims: int, dtype: Any) -> BaseException | None:
    """None when JAX can trace ``fun`` on one abstract point (whatever it returns: a JAX
    function with a wrong output is reported by the problem's own check), else the error."""
    try:
        jax.eval_shape(fun, jax.ShapeDtypeStruct((num_dims,), dtype))
    except Exception as err:
        return err
    return None


def detect_objective(fun: Callable, lower: np.ndarray, upper: np.ndarray, dtype: Any) -> str:
    """``"jax"``, ``"numpy"`` or ``"python"`` for ``fun`` (module docstring); raises ValueError
    when none of the three works, with each attempt's error."""
    num_dims = lower.shape[0]
    jax_error = _traces(fun, num_dims, dtype)
    if jax_error is None:
        return "jax"
    points = _probe_points(lower, upper, dtype)
    batch = point = None
    batch_error = point_error = None
    try:
        batch = HostObjective(fun, "numpy", num_dims, dtype)._call(points)
    except Exception as err:
        batch_error = err
    try:
        point = HostObjective(fun, "python", num_dims, dtype)._call(points)
    except Exception as err:
        point_error = err
    if batch is not None and (point is None or np.allclose(batch, point, rtol=1e-5, atol=1e-8,
                                                           equal_nan=True)):
        return "numpy"
    if point is not None:
        return "python"
    raise ValueError(
        "fun is neither a JAX function of one point, nor a NumPy function of a batch, nor a "
        f"Python function of one point: traced by JAX: {_describe(jax_error)}; "
        f"fun(X) on X [3, {num_dims}]: {_describe(batch_error)}; "
        f"fun(x) on x [{num_dims}]: {_describe(point_error)}. Pass objective='jax', 'numpy' "
        "or 'python' to say which it is.")
