"""Ask/tell: drive any registered algorithm from an outside loop, one batch of points at a time.

For an objective that jiwoa cannot call at all (a lab instrument, a job queue, a model behind a
socket), the run is turned inside out::

    opt = jiwoa.algorithms.get("iwoa").make(population_size=30, num_steps=200)
    state = opt.start(0, [(-5.0, 5.0)] * 10)      # trial 0 of seed 0
    while not state.done(opt):
        x, state = opt.ask(state)                # x: [30, 10] points to evaluate
        state = opt.tell(state, my_objective(np.asarray(x)))   # [30] values
    state.best_fitness, state.best_position

How it works, and why the numbers are those of the scan. An algorithm's ``init`` and ``step``
call ``problem.evaluate(points)`` at fixed places ("evaluation sites": one in ``init``, one per
step for most algorithms, two per step for ABC and IABC: the employed and the onlooker phase).
:func:`ask` replays the pending ``init`` or ``step`` with a stand-in problem whose ``evaluate``
returns the values already told for the earlier sites of this step and records the points
reaching the next site; those points are the candidates (the work after that site is dead code
that XLA removes). :func:`tell` stores the values; once every site of the step is told it
replays the step to its end, with the same key (``fold_in(steps_key, t)``, the split of
:func:`jiwoa.run`) and the same values, so the new state is the scan's state bit for bit
whenever the told values equal what ``problem.evaluate`` would have returned (told values are
cast to the run dtype and NaN becomes +inf, as ``evaluate`` does). A step with two sites costs
two replays of its first phase: cheap beside any objective worth driving this way.

The state is a pytree whose phase (``"init"`` or ``"step"``) and site index are static, so
:func:`ask` and :func:`tell` are jitted once per site (every algorithm but ABC/IABC: two
programs in all), and a full step (every ask and tell of it) can sit inside a ``lax.scan`` or
``jax.jit`` of the caller. A batch of trials (``num_trials=n`` in ``Optimizer.start``) asks
``[n, size, num_dims]`` points and is told ``[n, size]`` values.

Below :mod:`jiwoa.core` in the house (core's ``Optimizer.start/ask/tell`` validate and call
it): it imports no jiwoa module.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

__all__ = ["AskTellState", "ask", "tell", "start_state", "site_sizes", "SiteError"]


class SiteError(RuntimeError):
    """An algorithm evaluated its population where ask/tell cannot reach (inside a transform)."""


class _Tape:
    """Trace-time record of the evaluation sites of one replay."""

    def __init__(self, told: tuple, capture: int | None):
        self.told = told
        self.capture = capture
        self.sizes: list[int] = []
        self.captured = None

    def evaluate(self, positions: jax.Array) -> jax.Array:
        k = len(self.sizes)
        self.sizes.append(int(positions.shape[0]))
        if k < len(self.told):
            return self.told[k]
        if k == self.capture:
            self.captured = positions
        # a site after the captured one: its value is never used (dead code under jit)
        return jnp.zeros(positions.shape[:1], positions.dtype)


class _TapeProblem:
    """The run's problem with ``evaluate`` answered by the tape (every other attribute is the
    problem's own)."""

    def __init__(self, problem: Any, tape: _Tape):
        self._problem = problem
        self._tape = tape

    def __getattr__(self, name: str) -> Any:
        return getattr(self._problem, name)

    def evaluate(self, positions: jax.Array) -> jax.Array:
        return self._tape.evaluate(positions)

    def point_fitness(self, x):
        raise SiteError("ask/tell needs every evaluation to go through problem.evaluate; this "
                        "algorithm called problem.point_fitness directly")


@dataclasses.dataclass(frozen=True)
class AskTellState:
    """Where an ask/tell run stands.

    Attributes:
      key: the trial key (``[num_trials]`` keys for a batch).
      t: the index of the pending step (int32; ``0`` until the initial population is told).
      state: the algorithm's state (``None`` until the initial population is told).
      told: values told for the earlier sites of the pending step.
      problem: the box (a :class:`jiwoa.Problem`, its fitness never called).
      params: the algorithm's params.
      phase: ``"init"`` (the initial population is pending) or ``"step"`` (static).
      site: the index of the next evaluation site within the pending phase (static).
      batched: whether ``key``, ``t``, ``state`` and ``told`` carry a trial axis (static).
    """

    key: Any
    t: Any
    state: Any
    told: tuple
    problem: Any
    params: Any
    phase: str = "init"
    site: int = 0
    batched: bool = False

    # -- views of the algorithm state
    @property
    def best_fitness(self):
        """Best value told so far (``inf`` before the initial population is told)."""
        if self.state is None:
            return jnp.full(jnp.shape(self.t), jnp.inf, self.problem.dtype)
        return self.state.best_fitness

    @property
    def best_position(self):
        """Best point told so far (``None`` before the initial population is told)."""
        return None if self.state is None else self.state.best_position

    @property
    def num_evals(self):
        """Evaluations told so far (0 before the initial population is told)."""
        if self.state is None:
            return jnp.zeros(jnp.shape(self.t), jnp.int32)
        return self.state.num_evals

    def done(self, optimizer) -> bool:
        """True once ``optimizer.num_steps`` steps are told (the scan's full run). The run may
        go on past it; the step schedules then extrapolate t/T beyond 1."""
        return self.phase == "step" and bool(jnp.all(self.t >= optimizer.num_steps))


def _flatten(s: AskTellState):
    return ((s.key, s.t, s.state, s.told, s.problem, s.params), (s.phase, s.site, s.batched))


def _unflatten(aux, children):
    return AskTellState(*children, *aux)


jax.tree_util.register_pytree_node(AskTellState, _flatten, _unflatten)


def start_state(key: Any, problem: Any, params: Any, batched: bool) -> AskTellState:
    """A state before the initial population (``key``: one typed key, or ``[n]`` keys when
    ``batched``). ``problem`` and ``params`` must already be validated and cast."""
    t = jnp.zeros(key.shape, jnp.int32)
    return AskTellState(key=key, t=t, state=None, told=(), problem=problem, params=params,
                        phase="init", site=0, batched=batched)


def _replay(optimizer, phase, key, t, state, told, problem, params, capture):
    """Run the pending init or step of ONE trial against a tape; (tape, new_state)."""
    tape = _Tape(told, capture)
    stand_in = _TapeProblem(problem, tape)
    init_key, steps_key = jax.random.split(key)   # the split of jiwoa.run
    if phase == "init":
        new = optimizer.init(init_key, stand_in, params)
    else:
        new, _ = optimizer.step(jax.random.fold_in(steps_key, t), state, stand_in, params)
    return tape, new


def _check_captured(tape: _Tape, optimizer, phase: str, site: int):
    if tape.captured is None:
        raise SiteError(f"{optimizer.name}'s {phase} has {len(tape.sizes)} evaluation site(s); "
                        f"site {site} was not reached")


def _ask_one(optimizer, phase, site, key, t, state, told, problem, params):
    tape, _ = _replay(optimizer, phase, key, t, state, told, problem, params, site)
    _check_captured(tape, optimizer, phase, site)
    return tape.captured


def _finish_one(optimizer, phase, key, t, state, told, problem, params):
    _, new = _replay(optimizer, phase, key, t, state, told, problem, params, None)
    return new


def _vmap_if(batched: bool, fun, in_axes):
    return jax.vmap(fun, in_axes=in_axes) if batched else fun


def _ask(optimizer, s: AskTellState):
    def one(key, t, state, told):
        return _ask_one(optimizer, s.phase, s.site, key, t, state, told, s.problem, s.params)

    return _vmap_if(s.batched, one, (0, 0, 0, 0))(s.key, s.t, s.state, s.told)


def _tell(optimizer, s: AskTellState, values):
    dtype = s.problem.dtype
    values = jnp.asarray(values).astype(dtype)
    values = jnp.where(jnp.isnan(values), jnp.inf, values)   # as Problem.evaluate does
    told = s.told + (values,)
    num_sites = len(site_sizes(optimizer, s.problem, s.params, s.phase))
    if len(told) < num_sites:
        return dataclasses.replace(s, told=told, site=s.site + 1)

    def one(key, t, state, told):
        return _finish_one(optimizer, s.phase, key, t, state, told, s.problem, s.params)

    new = _vmap_if(s.batched, one, (0, 0, 0, 0))(s.key, s.t, s.state, told)
    t = s.t + 1 if s.phase == "step" else s.t
    return AskTellState(key=s.key, t=t, state=new, told=(), problem=s.problem,
                        params=s.params, phase="step", site=0, batched=s.batched)


_ask_jit = jax.jit(_ask, static_argnums=0)
_tell_jit = jax.jit(_tell, static_argnums=0)


def ask(optimizer, s: AskTellState):
    """``(candidates, state)``: the points of the next evaluation site, ``[size, num_dims]``
    (``[num_trials, size, num_dims]`` for a batch). The state is returned unchanged: asking
    twice gives the same points."""
    return _ask_jit(optimizer, s), s


def tell(optimizer, s: AskTellState, values) -> AskTellState:
    """The state after the values of the asked points (``[size]`` or ``[num_trials, size]``)."""
    return _tell_jit(optimizer, s, values)


def site_sizes(optimizer, problem, params, phase: str = "step") -> tuple[int, ...]:
    """Rows evaluated at each evaluation site of ``init`` (``phase="init"``) or of one step,
    found by an abstract trace (no compilation; remembered per optimizer, problem shape and
    phase). Their sum is the number of evaluations the phase performs."""
    key = (optimizer, problem.fitness, problem.num_dims, str(problem.dtype),
           jax.tree_util.tree_structure(problem.data), jax.tree_util.tree_structure(params),
           phase)
    try:
        return _SIZES[key]
    except TypeError:    # an unhashable part: trace every time
        return _site_sizes(optimizer, problem, params, phase)
    except KeyError:
        _SIZES[key] = _site_sizes(optimizer, problem, params, phase)
        return _SIZES[key]


_SIZES: dict = {}


def _site_sizes(optimizer, problem, params, phase: str) -> tuple[int, ...]:
    dtype = problem.dtype
    num_dims = problem.num_dims
    key = jax.random.key(0)
    sizes: list[int] = []

    def probe(key, lower, upper):
        prob = dataclasses.replace(problem, lower=lower, upper=upper)
        tape = _Tape((), None)
        stand_in = _TapeProblem(prob, tape)
        init_key, steps_key = jax.random.split(key)
        state = optimizer.init(init_key, stand_in, params)
        if phase == "step":
            tape.sizes.clear()
            optimizer.step(jax.random.fold_in(steps_key, 0), state, stand_in, params)
        sizes.extend(tape.sizes)
        return 0

    box = jax.ShapeDtypeStruct((num_dims,), dtype)
    jax.eval_shape(probe, key, box, box)
    return tuple(sizes)
