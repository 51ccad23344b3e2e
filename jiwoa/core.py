"""Core types and runners: Problem, Optimizer, run, run_batch, run_trials.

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
from typing import Any, Callable, Hashable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jiwoa import ask_tell, compilation, sharding
from jiwoa.objective import Problem, box_problem, validate_bounds, validate_problem
from jiwoa.keys import (MAX_TRIALS, as_key, check_num_trials, is_int, sharded_trial_keys,
                        trial_key_data, trial_keys)
from jiwoa.numerics import default_float_dtype, resolve_dtype

__all__ = [
    "Problem",
    "Optimizer",
    "Trace",
    "run",
    "run_trials",
    "trial_keys",      # trial_keys, as_key, trial_key_data, check_num_trials, MAX_TRIALS:
    "as_key",          # re-exported from jiwoa.keys
    "trial_key_data",
    "check_num_trials",
    "MAX_TRIALS",
    "run_batch",
    "run_blocks",
    "block_trials",
    "prepare",
    "batch_work",
    "default_float_dtype",
    "resolve_dtype",
    "validate_bounds",
    "validate_problem",
    "box_problem",
]

# Populations larger than this are rejected: whale indices are drawn with 16-bit-half
# multiply-shift arithmetic in uint32 (ops/random.py), exact for up to 2**16 members.
MAX_POPULATION_SIZE = 65536
MAX_STEPS = 10_000_000      # iterations per run (int32 step indices; far beyond any study)


# default_float_dtype and resolve_dtype: jiwoa.numerics (the one dtype policy); Problem and
# its checks: jiwoa.objective (both re-exported here)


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

    # -- ask/tell (jiwoa.ask_tell): the run driven from an outside loop

    def start(self, key: Any, problem: Any, params: Any = None, *, trial: int = 0,
              num_trials: int | None = None, dtype: Any = None) -> ask_tell.AskTellState:
        """An ask/tell run before its initial population.

        ``problem`` is a :class:`Problem` (its fitness is never called) or a sequence of
        ``(low, high)`` bounds. One trial, trial ``trial`` of ``key`` (the numbers of trial
        ``trial`` of :func:`run_trials`), or ``num_trials`` trials ``0..n-1`` as one batch.
        """
        if not isinstance(problem, Problem):
            problem = box_problem(problem, name="ask/tell")
        if not is_int(trial) or not 0 <= int(trial) < MAX_TRIALS:
            raise ValueError(f"trial must be an integer in [0, {MAX_TRIALS}); got {trial!r}")
        problem, params = prepare(self, problem, params, dtype)
        if num_trials is None:
            keys = trial_keys(key, int(trial) + 1)[int(trial)]
        else:
            keys = trial_keys(key, check_num_trials(num_trials))
        return ask_tell.start_state(keys, problem, params, batched=num_trials is not None)

    def ask(self, state: ask_tell.AskTellState):
        """``(points, state)``: the points to evaluate next, ``[size, num_dims]`` (a batch:
        ``[num_trials, size, num_dims]``). Jitted; see :mod:`jiwoa.ask_tell`."""
        _check_ask_state(state)
        return ask_tell.ask(self, state)

    def tell(self, state: ask_tell.AskTellState, values: Any) -> ask_tell.AskTellState:
        """The state after the values of the asked points (``[size]``, or
        ``[num_trials, size]`` for a batch; NaN counts as +inf). Jitted."""
        _check_ask_state(state)
        sizes = ask_tell.site_sizes(self, state.problem, state.params, state.phase)
        expected = ((state.key.shape[0],) if state.batched else ()) + (sizes[state.site],)
        shape = tuple(np.shape(values))
        if shape != expected:
            raise ValueError(f"values must have shape {expected} (one per asked point); got "
                             f"{shape}")
        if not isinstance(values, jax.Array):
            try:
                values = np.asarray(values, dtype=np.float64)
            except (TypeError, ValueError) as err:
                raise ValueError(f"values must be real numbers; got {values!r}") from err
        elif not (jnp.issubdtype(values.dtype, jnp.floating)
                  or jnp.issubdtype(values.dtype, jnp.integer)):
            raise ValueError(f"values must be real numbers; got dtype {values.dtype}")
        return ask_tell.tell(self, state, values)


def _check_ask_state(state: Any) -> None:
    if not isinstance(state, ask_tell.AskTellState):
        raise TypeError("state must come from Optimizer.start (an AskTellState); got "
                        f"{type(state).__name__}")


def validate_counts(population_size: Any, num_steps: Any) -> None:
    """Raise ValueError unless 2 <= population_size <= 65536 and 1 <= num_steps <= 10^7
    (integers; step indices are int32, and a longer run is a mistake, not a study)."""
    if not is_int(population_size) or not 2 <= int(population_size) <= MAX_POPULATION_SIZE:
        raise ValueError(
            f"population_size must be an integer in [2, {MAX_POPULATION_SIZE}]; "
            f"got {population_size!r}"
        )
    if not is_int(num_steps) or not 1 <= int(num_steps) <= MAX_STEPS:
        raise ValueError(f"num_steps must be an integer in [1, {MAX_STEPS}] (>= 1); got "
                         f"{num_steps!r}")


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


def run(optimizer: Optimizer, key: jax.Array, problem: Problem, params: Any = None,
        record: str = "full"):
    """One trial: ``init`` then ``num_steps`` calls of ``step`` in a ``lax.scan``.

    The key is split once: the first half initialises the population, the second is folded
    with the step index ``t`` for step ``t`` (so every algorithm draws its initial population
    from the same key in the same trial).

    Returns ``(final_state, trace)`` with ``trace`` a :class:`Trace`; ``record="curve"``
    keeps only the curve (``trace.info`` is None: a big batch's per-step diagnostics cost more
    memory than its populations). Not jitted: call it inside ``jax.jit`` or use
    :func:`run_trials`.
    """
    params = optimizer.default_params if params is None else params
    init_key, steps_key = jax.random.split(key)
    state = optimizer.init(init_key, problem, params)

    def body(state, t):
        state, info = optimizer.step(jax.random.fold_in(steps_key, t), state, problem, params)
        return state, (info if record == "full" else info.best_fitness)

    initial_best = state.best_fitness
    state, info = lax.scan(body, state, jnp.arange(optimizer.num_steps, dtype=jnp.int32))
    best = info.best_fitness if record == "full" else info
    curve = jnp.concatenate([initial_best[None], best])
    return state, Trace(curve=curve, info=info if record == "full" else None)


def run_batch(optimizer: Optimizer, keys: jax.Array, problem: Problem, params: Any,
              record: str = "full"):
    """``vmap(run)`` over a batch of trial keys, not jitted: the building block of every
    batched program (the studies and planners compose it inside their own programs).

    ``keys`` is ``[num_trials]`` typed keys (:func:`jiwoa.keys.trial_keys`); ``problem`` and
    ``params`` must already be validated and cast (:func:`prepare`). Returns ``(final_state,
    trace)`` with a leading trial axis.
    """
    return jax.vmap(run, in_axes=(None, 0, None, None, None))(optimizer, keys, problem, params,
                                                               record)


# jit(vmap(run)) once per XLA optimisation level (jiwoa.compilation)
run_batch_program = compilation.Program(run_batch, static_argnums=0, name="run_trials")

# Blocked batches: a big batch runs as a lax.map over blocks of trials inside the one program,
# so that each block's population arrays stay in the cache instead of streaming the whole
# batch through memory every step (measured: benchmarks/scaling.py). A block's state array is
# kept near BLOCK_BYTES; a batch is blocked from two blocks up.
BLOCK_BYTES = 2 * 2**20
MIN_BLOCK = 128


def run_blocks(optimizer: Optimizer, block: int, record: str, keys: jax.Array,
               problem: Problem, params: Any):
    """:func:`run_batch` as a ``lax.map`` over blocks of ``block`` trials (``keys.shape[0]``
    a multiple of it); the same numbers as one vmap of all (a trial's numbers do not depend on
    the trials beside it), with a leading ``[num_trials]`` axis as ever."""
    n = keys.shape[0]
    out = lax.map(lambda k: run_batch(optimizer, k, problem, params, record),
                  keys.reshape((n // block, block)))
    return jax.tree_util.tree_map(lambda a: a.reshape((n,) + a.shape[2:]), out)


run_blocks_program = compilation.Program(run_blocks, static_argnums=(0, 1, 2),
                                         name="run_trials_blocked")


def block_trials(optimizer: Optimizer, problem: Problem, num_trials: int) -> int:
    """Trials per block for :func:`run_trials` (``block="auto"``), or 0: one vmap of all.

    From the shapes: a block holds about ``BLOCK_BYTES`` of one population array
    (``block x population x dims x itemsize``), at least ``MIN_BLOCK`` trials, and the batch
    is blocked only when it holds two blocks or more. A divisor of ``num_trials`` within a
    factor 2 of that size is preferred (no padding trials, no copy to drop them)."""
    per_trial = optimizer.population_size * problem.num_dims * np.dtype(problem.dtype).itemsize
    target = max(MIN_BLOCK, BLOCK_BYTES // per_trial)
    if num_trials < 2 * target:
        return 0
    near = [d for d in range(max(1, target // 2), 2 * target + 1) if num_trials % d == 0]
    return min(near, key=lambda d: abs(d - target)) if near else target


def check_block(block: Any) -> None:
    """ValueError unless ``block`` is "auto", None/0 (no blocks) or an integer >= 1."""
    if block == "auto" or block is None or (is_int(block) and int(block) >= 0):
        return
    raise ValueError(f"block must be 'auto', 0 (no blocks) or an integer number of trials >= 1; "
                     f"got {block!r}")


def batch_work(optimizer: Optimizer, problem: Problem, num_trials: int,
               dtype: Any = None) -> float:
    """Units of work of a batch for ``compilation.choose_level``: trials x steps x population
    x dimension, times the algorithm's cost relative to IWOA and the float64 factor
    (``dtype``, default the problem's)."""
    dt = np.dtype(problem.dtype if dtype is None else resolve_dtype(dtype))
    return (float(num_trials) * optimizer.num_steps * optimizer.population_size
            * problem.num_dims * compilation.RELATIVE_COST.get(optimizer.name, 1.0)
            * (compilation.FLOAT64_COST if dt == np.float64 else 1.0))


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
    block: Any = "auto",
    trace: str = "full",
):
    """``num_trials`` independent trials as one compiled, vmapped call.

    The trial axis is sharded over every JAX device (:mod:`jiwoa.sharding`: padded to a
    multiple of the device count, the padding dropped from the result); a trial's result
    does not depend on the number of devices or of trials beside it. On one device a big
    batch runs in blocks of trials (:func:`run_blocks`), with the same numbers.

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
      block: trials per block, "auto" (default: :func:`block_trials` from the shapes, on one
        device; several devices shard the batch unblocked), 0 (one vmap of all) or an integer.
        The numbers do not depend on it.
      trace: "full" (default: the curve and every step's info) or "curve" (``trace.info`` is
        None; for big batches, whose per-step info outweighs their populations: 8 kB a trial
        for IWOA over 500 steps).

    Returns:
      ``(final_state, trace)``, each leaf with a leading ``[num_trials]`` axis.
    """
    compilation.check_mode(compile)
    check_block(block)
    if trace not in ("full", "curve"):
        raise ValueError(f"trace must be 'full' or 'curve'; got {trace!r}")
    keys = sharded_trial_keys(key, num_trials, devices)  # validates num_trials and the key
    problem, params = prepare(optimizer, problem, params, dtype)
    level = compilation.choose_level(compile, "population",
                                     batch_work(optimizer, problem, keys.shape[0]))
    size = _block_size(block, optimizer, problem, num_trials, devices)
    if size:
        padded = -(-num_trials // size) * size
        keys = keys if padded == num_trials else trial_keys(key, padded)
        out = run_blocks_program(level, optimizer, size, trace, keys, problem, params)
    elif trace == "curve":   # one block of all
        out = run_blocks_program(level, optimizer, keys.shape[0], trace, keys, problem, params)
    else:
        out = run_batch_program(level, optimizer, keys, problem, params)
    return sharding.take(out, num_trials)


def _block_size(block: Any, optimizer: Optimizer, problem: Problem, num_trials: int,
                devices: Any) -> int:
    if block == "auto":
        if len(sharding.trial_devices(devices)) > 1:
            return 0
        return block_trials(optimizer, problem, num_trials)
    return 0 if not block or int(block) >= num_trials else int(block)
