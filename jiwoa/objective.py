"""The problem type: an objective over a box (:class:`Problem`), and its checks.

Below :mod:`jiwoa.core` in the house (core re-exports every name): it imports only
:mod:`jiwoa.numerics`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa.numerics import default_float_dtype, resolve_dtype

__all__ = ["Problem", "box_problem", "validate_bounds", "validate_problem"]

# ----------------------------------------------------------------------------------------------
# Problem


def validate_bounds(lower: Any, upper: Any) -> tuple[np.ndarray, np.ndarray]:
    """Check a box and return it as float64 numpy arrays of shape [num_dims].

    Raises ValueError naming the offending dimension when a bound is not finite or
    ``lower >= upper``.
    """
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    if lo.ndim != 1 or hi.ndim != 1 or lo.shape != hi.shape or lo.shape[0] < 1:
        raise ValueError(
            "lower and upper must be 1-D arrays of the same length >= 1; "
            f"got shapes {lo.shape} and {hi.shape}"
        )
    for name, arr in (("lower", lo), ("upper", hi)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise ValueError(
                f"bounds must be finite: {name}[{bad[0]}] = {arr[bad[0]]} "
                "(accepted: finite numbers with lower < upper)"
            )
    bad = np.flatnonzero(lo >= hi)
    if bad.size:
        i = bad[0]
        raise ValueError(
            f"bounds must satisfy lower < upper: dimension {i} has lower = {lo[i]} >= "
            f"upper = {hi[i]}"
        )
    return lo, hi


def box_problem(bounds: Any, fitness: Callable | None = None, name: str = "fun") -> "Problem":
    """A :class:`Problem` from a sequence of ``(low, high)`` pairs, one per dimension.

    ``fitness`` None gives a box whose fitness is never meant to be called (ask/tell).
    Raises ValueError for anything but a non-empty sequence of finite, ordered pairs.
    """
    try:
        pairs = [tuple(b) for b in bounds]
    except TypeError as err:
        raise ValueError("bounds must be a sequence of (low, high) pairs") from err
    if not pairs or any(len(p) != 2 for p in pairs):
        raise ValueError("bounds must be a non-empty sequence of (low, high) pairs")
    try:
        arr = np.asarray(pairs, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"bounds must hold numbers; got {bounds!r}") from err
    lower, upper = validate_bounds(arr[:, 0], arr[:, 1])
    return Problem(fitness=_no_fitness if fitness is None else fitness, lower=lower,
                   upper=upper, name=name)


def _no_fitness(x: jax.Array) -> jax.Array:
    """The fitness of a box-only problem (ask/tell): values come from the caller."""
    return jnp.sum(x) * jnp.nan


@dataclasses.dataclass(frozen=True)
class Problem:
    """A minimisation problem over a box.

    Attributes:
      fitness: function of ONE point ``x: [num_dims] -> scalar`` written with ``jax.numpy``.
      lower, upper: the box, arrays of shape ``[num_dims]``.
      name: a label for reports.
      optimum: the known minimum value f*, where known.
      argmin: a known minimiser x* as a tuple of floats, where known.
      data: optional pytree of arrays passed to the fitness as ``fitness(x, data)`` (a scene, a
        shift vector, the index of a function in a batch of functions). ``None``: the fitness
        is called as ``fitness(x)``.

    A Problem is a pytree whose leaves are ``lower``, ``upper`` and ``data``; the fitness
    function and the metadata are static, so problems of the same function and shape share
    one compiled program whatever their bounds and data, and a stack of problems can be
    vmapped.
    """

    fitness: Callable[[jax.Array], jax.Array]
    lower: Any
    upper: Any
    name: str = "problem"
    optimum: float | None = None
    argmin: tuple[float, ...] | None = None
    data: Any = None

    @property
    def num_dims(self) -> int:
        return int(np.shape(self.lower)[0])

    @property
    def dim(self) -> int:  # a short alias of num_dims
        return self.num_dims

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(jnp.asarray(self.lower).dtype)

    def with_dtype(self, dtype: Any) -> "Problem":
        """The same problem with bounds cast to ``dtype`` (a jax array each)."""
        dt = resolve_dtype(dtype)

        def cast(leaf):
            if not isinstance(leaf, jax.Array):   # host values: cast on the host, no program
                arr = np.asarray(leaf)
                return jax.device_put(arr.astype(dt) if np.issubdtype(arr.dtype, np.floating)
                                      else arr)
            return leaf.astype(dt) if jnp.issubdtype(leaf.dtype, jnp.floating) else leaf

        return dataclasses.replace(self, lower=cast(self.lower).astype(dt),
                                   upper=cast(self.upper).astype(dt),
                                   data=jax.tree_util.tree_map(cast, self.data))

    def point_fitness(self, x: jax.Array) -> jax.Array:
        """The fitness of one point, with ``data`` passed when the problem has any."""
        return self.fitness(x) if self.data is None else self.fitness(x, self.data)

    def evaluate(self, positions: jax.Array) -> jax.Array:
        """Fitness of a population ``[population_size, num_dims] -> [population_size]``.

        NaN becomes +inf, so a NaN never compares as better than a number.
        """
        values = jax.vmap(self.point_fitness)(positions).astype(positions.dtype)
        return jnp.where(jnp.isnan(values), jnp.inf, values)


def _problem_flatten(p: Problem):
    return (p.lower, p.upper, p.data), (p.fitness, p.name, p.optimum, p.argmin)


def _problem_unflatten(aux, children):
    obj = object.__new__(Problem)
    fitness, name, optimum, argmin = aux
    for field, value in zip(
        ("fitness", "lower", "upper", "data", "name", "optimum", "argmin"),
        (fitness, children[0], children[1], children[2], name, optimum, argmin),
    ):
        object.__setattr__(obj, field, value)
    return obj


jax.tree_util.register_pytree_node(Problem, _problem_flatten, _problem_unflatten)


def validate_problem(problem: Problem) -> None:
    """Check a problem before compiling: finite ordered bounds and a scalar fitness.

    The fitness is traced abstractly (``jax.eval_shape``: no compilation, no FLOPs) on a
    ``[num_dims]`` point of the problem's dtype; it must return a scalar of a real dtype.
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a jiwoa.Problem; got {type(problem).__name__}")
    if not callable(problem.fitness):
        raise TypeError(f"problem.fitness must be callable; got {type(problem.fitness).__name__}")
    validate_bounds(problem.lower, problem.upper)
    dt = problem.dtype if problem.dtype in (np.float32, np.float64) else default_float_dtype()
    point = jax.ShapeDtypeStruct((problem.num_dims,), dt)
    try:
        out = jax.eval_shape(problem.point_fitness, point)
    except Exception as err:  # the user's function failed to trace: say so plainly
        raise TypeError(
            f"fitness of problem {problem.name!r} could not be traced by JAX on a point of shape "
            f"({problem.num_dims},): {type(err).__name__}: {err}. The fitness must take one point "
            "[num_dims] and be written with jax.numpy."
        ) from err
    if not isinstance(out, jax.ShapeDtypeStruct) or out.shape != ():
        shape = getattr(out, "shape", type(out).__name__)
        raise ValueError(
            f"fitness of problem {problem.name!r} must return a scalar for one point of shape "
            f"({problem.num_dims},); it returned shape {shape}"
        )
    if not (jnp.issubdtype(out.dtype, jnp.floating) or jnp.issubdtype(out.dtype, jnp.integer)
            or out.dtype == jnp.bool_):
        raise ValueError(
            f"fitness of problem {problem.name!r} must return a real number; got dtype {out.dtype}"
        )
