"""Core types and runners: Problem, Optimizer, run, run_trials, minimize.

Conventions:

* A :class:`Problem` holds a fitness function of ONE point ``x: [num_dims] -> scalar`` and the
  box ``lower``/``upper``. The library vmaps the fitness over the population. Minimisation
  everywhere; a NaN fitness is treated as ``+inf`` before any comparison.
* An :class:`Optimizer` is a pair of pure functions ``init(key, problem, params) -> state`` and
  ``step(key, state, problem, params) -> (state, info)`` plus a static, hashable ``config``
  (population size, number of steps, variant flags). ``params`` are dynamic numbers: changing
  them never recompiles, and ``jax.vmap`` over them is a parameter sweep.
* :func:`run` is a ``lax.scan`` over the steps; :func:`run_trials` is ``jit(vmap(run))`` over
  trial keys, trial ``i`` keyed by ``fold_in(key, i)`` so that its result does not depend on
  how many trials run. The trial axis is always the leading axis of every output.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, Callable, Hashable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jiwoa import compilation
from jiwoa.ops.random import threefry2x32

__all__ = [
    "Problem",
    "Optimizer",
    "MinimizeResult",
    "Trace",
    "run",
    "run_trials",
    "trial_keys",
    "minimize",
    "default_float_dtype",
    "resolve_dtype",
    "validate_bounds",
    "validate_problem",
]

# Populations larger than this are rejected: whale indices are drawn with 16-bit-half
# multiply-shift arithmetic in uint32 (ops/random.py), exact for up to 2**16 members.
MAX_POPULATION_SIZE = 65536
MAX_STEPS = 10_000_000      # iterations per run (int32 step indices; far beyond any study)
MAX_TRIALS = 1_000_000      # trials per batched call (as the planners)


# ----------------------------------------------------------------------------------------------
# dtype handling


def default_float_dtype() -> np.dtype:
    """The float dtype JAX uses now: float64 when x64 is enabled, else float32."""
    return np.dtype(jax.dtypes.canonicalize_dtype(np.float64))


def resolve_dtype(dtype: Any = None) -> np.dtype:
    """Turn ``None``/"float32"/"float64"/a dtype into a numpy dtype JAX can honour.

    Raises ValueError when float64 is asked for but JAX runs without x64, instead of letting
    JAX silently truncate to float32.
    """
    if dtype is None:
        return default_float_dtype()
    try:
        dt = np.dtype(dtype)
    except TypeError as err:
        raise ValueError(f"dtype must be 'float32' or 'float64'; got {dtype!r}") from err
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"dtype must be 'float32' or 'float64'; got {dtype!r}")
    if dt == np.float64 and not jax.config.jax_enable_x64:
        raise ValueError(
            "dtype='float64' needs JAX's 64-bit mode: set JAX_ENABLE_X64=1 in the environment "
            "before starting Python, or call jax.config.update('jax_enable_x64', True) before "
            "creating any array."
        )
    return dt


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


# ----------------------------------------------------------------------------------------------
# Optimizer


@dataclasses.dataclass(frozen=True)
class Optimizer:
    """An algorithm bound to its static configuration.

    ``init_fn(config, key, problem, params)`` and ``step_fn(config, key, state, problem,
    params)`` are module-level pure functions, so two Optimizers with equal configs are equal
    and hash alike: ``jax.jit`` reuses one compiled program for both.
    """

    name: str
    config: Hashable
    init_fn: Callable = dataclasses.field(repr=False)
    step_fn: Callable = dataclasses.field(repr=False)
    default_params: Any = dataclasses.field(repr=False, default=None)
    check_params_fn: Callable | None = dataclasses.field(repr=False, default=None)

    @property
    def num_steps(self) -> int:
        return int(self.config.num_steps)

    @property
    def population_size(self) -> int:
        return int(self.config.population_size)

    def init(self, key, problem, params):
        return self.init_fn(self.config, key, problem, params)

    def step(self, key, state, problem, params):
        return self.step_fn(self.config, key, state, problem, params)


def validate_counts(population_size: Any, num_steps: Any) -> None:
    """Raise ValueError unless 2 <= population_size <= 65536 and 1 <= num_steps <= 10^7
    (integers; step indices are int32, and a longer run is a mistake, not a study)."""
    if not _is_int(population_size) or not 2 <= int(population_size) <= MAX_POPULATION_SIZE:
        raise ValueError(
            f"population_size must be an integer in [2, {MAX_POPULATION_SIZE}]; "
            f"got {population_size!r}"
        )
    if not _is_int(num_steps) or not 1 <= int(num_steps) <= MAX_STEPS:
        raise ValueError(f"num_steps must be an integer in [1, {MAX_STEPS}] (>= 1); got "
                         f"{num_steps!r}")


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _cast_params(params: Any, dtype: np.dtype) -> Any:
    """Floating leaves of ``params`` as arrays of the run dtype (ints and bools untouched)."""

    def cast(leaf):
        if not isinstance(leaf, jax.Array):   # host values: cast on the host, no program
            arr = np.asarray(leaf)
            if np.issubdtype(arr.dtype, np.floating) or isinstance(leaf, float):
                arr = arr.astype(dtype)
            return jax.device_put(arr)
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            return leaf.astype(dtype)
        return leaf

    return jax.tree_util.tree_map(cast, params)


# ----------------------------------------------------------------------------------------------
# Runners


class Trace(NamedTuple):
    """What a run records.

    Attributes:
      curve: best-so-far fitness after initialisation and after each step, ``[num_steps + 1]``.
      info: each step's ``info`` (the algorithm's StepInfo) stacked along ``[num_steps]``.
    """

    curve: jax.Array
    info: Any


def run(optimizer: Optimizer, key: jax.Array, problem: Problem, params: Any = None):
    """One trial: ``init`` then ``num_steps`` calls of ``step`` in a ``lax.scan``.

    The key is split once: the first half initialises the population, the second is folded
    with the step index ``t`` for step ``t`` (so every algorithm draws its initial population
    from the same key in the same trial).

    Returns ``(final_state, trace)`` with ``trace`` a :class:`Trace`. Not jitted: call it
    inside ``jax.jit`` or use :func:`run_trials`.
    """
    params = optimizer.default_params if params is None else params
    init_key, steps_key = jax.random.split(key)
    state = optimizer.init(init_key, problem, params)

    def body(state, t):
        return optimizer.step(jax.random.fold_in(steps_key, t), state, problem, params)

    initial_best = state.best_fitness
    state, info = lax.scan(body, state, jnp.arange(optimizer.num_steps, dtype=jnp.int32))
    curve = jnp.concatenate([initial_best[None], info.best_fitness])
    return state, Trace(curve=curve, info=info)


def _run_batch(optimizer: Optimizer, keys: jax.Array, problem: Problem, params: Any):
    return jax.vmap(run, in_axes=(None, 0, None, None))(optimizer, keys, problem, params)


# jit(vmap(run)) once per XLA optimisation level (jiwoa.compilation)
run_batch_program = compilation.Program(_run_batch, static_argnums=0, name="run_trials")


def batch_work(optimizer: Optimizer, problem: Problem, num_trials: int,
               dtype: Any = None) -> float:
    """Units of work of a batch for ``compilation.choose_level``: trials x steps x population
    x dimension, times the algorithm's cost relative to IWOA and the float64 factor
    (``dtype``, default the problem's)."""
    dt = np.dtype(problem.dtype if dtype is None else resolve_dtype(dtype))
    return (float(num_trials) * optimizer.num_steps * optimizer.population_size
            * problem.num_dims * compilation.RELATIVE_COST.get(optimizer.name, 1.0)
            * (compilation.FLOAT64_COST if dt == np.float64 else 1.0))


def as_key(key_or_seed: Any) -> jax.Array:
    """A typed threefry key from an int seed, a typed key, or a legacy uint32[2] key."""
    if isinstance(key_or_seed, jax.Array) and jnp.issubdtype(key_or_seed.dtype,
                                                             jax.dtypes.prng_key):
        return key_or_seed
    if _is_int(key_or_seed) or isinstance(key_or_seed, np.integer):
        seed = int(key_or_seed)
        if not -(2**63) <= seed < 2**64:
            raise ValueError(f"seed must fit in 64 bits; got {seed}")
        if jax.config.jax_default_prng_impl != "threefry2x32" or not 0 <= seed < 2**31:
            return jax.random.key(seed)
        # jax.random.key(seed) for threefry and a seed in [0, 2**31): key data (0, seed) in
        # either precision mode (tested equal), built on the host instead of by a program
        return jax.random.wrap_key_data(jax.device_put(
            np.asarray([0, seed], dtype=np.uint32)))
    if isinstance(key_or_seed, (jax.Array, np.ndarray)) and key_or_seed.dtype == np.uint32 \
            and key_or_seed.shape == (2,):
        return jax.random.wrap_key_data(jnp.asarray(key_or_seed))
    raise TypeError(
        "key must be an int seed, a jax.random.key or a legacy uint32[2] key; got "
        f"{type(key_or_seed).__name__} {key_or_seed!r}"
    )


def check_num_trials(num_trials: Any) -> int:
    """ValueError naming the range unless ``num_trials`` is an integer in [1, MAX_TRIALS]."""
    if not _is_int(num_trials) or not 1 <= num_trials <= MAX_TRIALS:
        raise ValueError(f"num_trials must be an integer in [1, {MAX_TRIALS}] (>= 1); got "
                         f"{num_trials!r}")
    return int(num_trials)


def trial_key_data(key_or_seed: Any, num_trials: int) -> np.ndarray:
    """Raw key data ``uint32[num_trials, 2]`` of trials ``0..num_trials-1``: row ``i`` is
    ``key_data(fold_in(key, i))``, computed on the host.

    ``jax.random.fold_in(key, i)`` for a threefry key is the Threefry-2x32 hash of the counter
    ``(0, i)`` under the key; evaluating it in NumPy gives the same bits (tested against
    ``jax.random.fold_in``) without compiling a program for every trial count.
    """
    check_num_trials(num_trials)
    return _fold_on_host(as_key(key_or_seed), num_trials)


def _fold_on_host(key: jax.Array, num_trials: int) -> np.ndarray:
    if str(jax.random.key_impl(key)) != "threefry2x32" or key.shape:
        keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(
            key, jnp.arange(num_trials, dtype=jnp.uint32))
        return np.asarray(jax.random.key_data(keys))
    k1, k2 = (np.uint32(v) for v in np.asarray(jax.random.key_data(key), dtype=np.uint32))
    counter = np.arange(num_trials, dtype=np.uint32)
    with np.errstate(over="ignore"):
        y1, y2 = threefry2x32(k1, k2, np.zeros_like(counter), counter, uint=np.uint32)
    return np.stack([y1, y2], axis=1)


def trial_keys(key_or_seed: Any, num_trials: int) -> jax.Array:
    """Keys of trials ``0..num_trials-1``: trial ``i`` gets ``fold_in(key, i)``."""
    check_num_trials(num_trials)
    key = as_key(key_or_seed)
    return jax.random.wrap_key_data(jax.device_put(_fold_on_host(key, num_trials)),
                                    impl=jax.random.key_impl(key))


def prepare(optimizer: Optimizer, problem: Problem, params: Any = None, dtype: Any = None):
    """Validate and cast everything a run needs, before anything is compiled.

    Returns ``(problem, params)`` with bounds and floating params in the run dtype: ``dtype``
    if given, else JAX's default float dtype (float32 unless x64 is enabled).
    """
    if not isinstance(optimizer, Optimizer):
        raise TypeError(f"optimizer must be a jiwoa.Optimizer; got {type(optimizer).__name__}")
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a jiwoa.Problem; got {type(problem).__name__}")
    validate_counts(optimizer.population_size, optimizer.num_steps)
    problem = problem.with_dtype(resolve_dtype(dtype))
    validate_problem(problem)
    params = optimizer.default_params if params is None else params
    if optimizer.check_params_fn is not None:
        optimizer.check_params_fn(params)
    return problem, _cast_params(params, problem.dtype)


def run_trials(
    optimizer: Optimizer,
    key: Any,
    problem: Problem,
    params: Any = None,
    *,
    num_trials: int,
    dtype: Any = None,
    devices: Any = None,
    compile: str = "auto",
):
    """``num_trials`` independent trials as one compiled, vmapped call.

    The trial axis is sharded over every JAX device (:mod:`jiwoa.sharding`: padded to a
    multiple of the device count, the padding dropped from the result); a trial's result
    does not depend on the number of devices or of trials beside it.

    Args:
      optimizer: from ``jiwoa.algorithms.get(name).make(...)``.
      key: an int seed or a ``jax.random.key``; trial ``i`` runs with ``fold_in(key, i)``.
      problem: the :class:`Problem`.
      params: the algorithm's Params (defaults when None). Floating leaves are cast to the run
        dtype; a new value reuses the compiled program.
      num_trials: number of trials (the leading axis of every output).
      dtype: "float32" or "float64" (needs x64); default: JAX's default float dtype.
      devices: the devices to split the trials over (default: :func:`jiwoa.sharding.trial_devices`).
      compile: XLA optimisation level, "auto" (default: "full" for batches expected to run
        for 2 s or more, else "fast"), "fast" or "full" (:mod:`jiwoa.compilation`). The
        numbers do not depend on it.

    Returns:
      ``(final_state, trace)``, each leaf with a leading ``[num_trials]`` axis.
    """
    from jiwoa import sharding
    compilation.check_mode(compile)
    keys = sharding.trial_keys(key, num_trials, devices)  # validates num_trials and the key
    problem, params = prepare(optimizer, problem, params, dtype)
    level = compilation.choose_level(compile, "population",
                                     batch_work(optimizer, problem, keys.shape[0]))
    return sharding.take(run_batch_program(level, optimizer, keys, problem, params), num_trials)


# ----------------------------------------------------------------------------------------------
# minimize


class MinimizeResult(NamedTuple):
    """What :func:`minimize` returns (numpy arrays, on the host).

    Attributes:
      best_position: ``[num_dims]``, or ``[num_trials, num_dims]`` when ``num_trials > 1``.
      best_fitness: scalar, or ``[num_trials]``.
      curve: best-so-far per step including the initial population, ``[num_steps + 1]`` or
        ``[num_trials, num_steps + 1]``.
      num_evals: fitness evaluations per trial.
      algorithm: the algorithm's name.
      trace: the full :class:`Trace` (numpy), for diagnostics.
    """

    best_position: np.ndarray
    best_fitness: np.ndarray
    curve: np.ndarray
    num_evals: np.ndarray
    algorithm: str
    trace: Any


def minimize(
    fun: Callable[[jax.Array], jax.Array],
    bounds: Any,
    algorithm: str = "iwoa",
    population_size: int = 30,
    num_steps: int = 500,
    num_trials: int = 1,
    seed: int = 0,
    dtype: Any = None,
    compile: str = "auto",
    **options: Any,
) -> MinimizeResult:
    """Minimise ``fun`` over a box with one call.

    Args:
      fun: fitness of ONE point ``x: [num_dims] -> scalar``, written with ``jax.numpy``.
      bounds: a sequence of ``(low, high)`` pairs, one per dimension.
      algorithm: a name from ``jiwoa.algorithms.names()``.
      population_size: whales (or particles, ...) per trial, in [2, 65536].
      num_steps: iterations T >= 1.
      num_trials: independent trials run as one batch; trial ``i`` uses ``fold_in(key(seed), i)``.
      seed: integer seed.
      dtype: "float32" (default unless x64 is on) or "float64" (needs ``JAX_ENABLE_X64=1``).
      compile: "auto" (default), "fast" or "full": the XLA optimisation level
        (:mod:`jiwoa.compilation`; "auto" compiles small batches fast and big ones in full).
        With :func:`jiwoa.enable_compilation_cache` a program compiled once is loaded from
        disk in later processes.
      **options: the algorithm's config fields (e.g. ``weight="linear"`` for IWOA) and params
        (e.g. ``p_alpha=0.3``); an unknown name raises ValueError listing the accepted ones.

    Example:
      >>> import jax.numpy as jnp, jiwoa
      >>> res = jiwoa.minimize(lambda x: jnp.sum(x ** 2), [(-5.0, 5.0)] * 3, num_steps=100)
      >>> float(res.best_fitness) < 1e-6
      True
    """
    from jiwoa import algorithms  # late import: algorithms import core

    spec = algorithms.get(algorithm)
    compilation.check_mode(compile)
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
    if not callable(fun):
        raise TypeError(f"fun must be callable; got {type(fun).__name__}")
    optimizer, params = spec.build(population_size=population_size, num_steps=num_steps, **options)
    dt = resolve_dtype(dtype)
    problem = Problem(fitness=fun, lower=lower, upper=upper, name=getattr(fun, "__name__", "fun"))
    state, trace = run_trials(optimizer, seed, problem, params, num_trials=num_trials, dtype=dt,
                              compile=compile)
    curve = np.asarray(trace.curve)
    to_np = lambda tree: jax.tree_util.tree_map(np.asarray, tree)  # noqa: E731
    best_position = np.asarray(state.best_position)
    best_fitness = np.asarray(state.best_fitness)
    num_evals = np.asarray(state.num_evals)
    trace = to_np(trace)
    if num_trials == 1:
        best_position, best_fitness, curve, num_evals = (
            best_position[0], best_fitness[0], curve[0], num_evals[0])
        trace = jax.tree_util.tree_map(lambda a: a[0], trace)
    return MinimizeResult(best_position, best_fitness, curve, num_evals, optimizer.name, trace)

