"""Batched path planners (section 6): every registered algorithm on the path problem, grid A*,
and many pick tasks in one call.

* :func:`plan` runs ``num_trials`` independent plans of one algorithm as ONE compiled,
  vmapped call (``jiwoa.run_trials`` machinery), then scores every trial's best path with
  :func:`jiwoa.uav.path.evaluate`. Trial ``i`` uses ``fold_in(key(seed), i)`` and starts from the
  same uniform population as trial ``i`` of every other algorithm (IWOA: its Tent population).
* :func:`plan_astar` (:mod:`jiwoa.uav.grid_plan`, re-exported here) is grid / voxel A* on the
  scene's occupancy grid, resampled to the same number of waypoints, splined and scored with
  the same cost; in 3-D it respects the pitch limit.
* :func:`plan_tasks` plans N (start, goal) pairs in one scene x ``num_trials`` trials as one
  call (vmap over tasks of vmap over trials): the warehouse's many pick tasks.

One program per planner, not per scene: the problem's scene is padded to shared slot counts
(:func:`jiwoa.uav.scene.bucket_scene`, in :func:`jiwoa.uav.path.path_problem`) and its ground
kind and altitude reference are data, so every 3-D scene without an elevation model (and
every 2-D scene) of one path config, algorithm, population, steps and trial count runs the
same compiled plan program, and likewise the same tasks program (a ``dem`` scene: its own,
the raster's shape being a shape).

Timing: compilation is measured apart (``compilation.Program.compile``); ``run_s`` is the wall
time of the compiled batch, ``seconds_per_plan`` = ``run_s / num_trials``.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa import algorithms, compilation, core, pipeline, sharding
from jiwoa.keys import check_num_trials, sharded_trial_keys, trial_keys
from jiwoa.uav.grid_plan import astar_grid_shape, astar_spacing, occupancy, plan_astar
from jiwoa.uav.path import (CostParams, PathConfig, PathData, PathTerms, decode, evaluate,
                            path_problem, sample)
from jiwoa.uav.plan_result import PlanResult
from jiwoa.uav.refine import RefineConfig, check_refine, refine_batch
from jiwoa.uav.scene import Scene, SceneError, check_endpoint

__all__ = ["PlanResult", "PlanJob", "plan", "plan_job", "plan_astar", "plan_tasks",
           "TasksResult", "occupancy",
           "astar_grid_shape", "astar_spacing"]


def _geometry(positions, scene, config):
    """Every trial's nodes and dense spline samples."""
    def one(x):
        nodes = decode(x, scene, config)
        return sample(nodes, config), nodes
    return jax.vmap(one)(positions)


def _plan_program(optimizer, keys, problem, params, config, refine=None):
    state, trace = core.run_batch(optimizer, keys, problem, params)
    scene, cost = problem.data.scene, problem.data.params
    best = state.best_position
    terms = jax.vmap(lambda x: evaluate(x, scene, cost, config))(best)
    accepted = jnp.zeros(best.shape[0], bool)
    if refine is not None:      # memetic: polish inside the same program; it returns the terms
        best, terms, accepted = refine_batch(keys, best, terms, state.positions,
                                             state.fitness, problem.lower, problem.upper,
                                             scene, cost, config, refine)
    pts, nodes = _geometry(best, scene, config)
    return nodes, trace.curve, terms, pts, accepted


plan_program = compilation.Program(_plan_program, static_argnums=(0, 4, 5), name="plan")


def plan_work(num_trials: int, num_steps: int, population_size: int,
              config: PathConfig) -> float:
    """Units of work of a plan batch (``compilation.choose_level``, kind "plan"): trials x
    steps x population x spline samples."""
    return float(num_trials) * num_steps * population_size * config.num_samples


def plan_level(compile: str, num_trials: int, num_steps: int, population_size: int,
               config: PathConfig) -> int:
    """The XLA optimisation level :func:`plan` compiles at (trials padded to the devices)."""
    padded = sharding.padded_count(num_trials, len(sharding.trial_devices()))
    return compilation.choose_level(compile, "plan",
                                    plan_work(padded, num_steps, population_size, config))


def _to_host(terms: PathTerms) -> PathTerms:
    return PathTerms(*(np.asarray(v) for v in terms))


def _options(name: str, options: dict) -> dict:
    spec = algorithms.get(name)
    out = dict(options)
    if "diagnostics" in spec.config_fields and "diagnostics" not in out:
        out["diagnostics"] = False  # the planner needs best-so-far only
    return out


class PlanJob(NamedTuple):
    """One planner's batch, ready to compile and run (:func:`plan_job`): :meth:`prefetch`
    queues its program on the background compiler (:mod:`jiwoa.pipeline`), :meth:`run`
    compiles it (or takes the one compiled ahead, or shared by an earlier scene of the same
    sizes) and plans."""

    algorithm: str
    scene: Scene
    level: int
    static_args: tuple
    args: tuple
    num_trials: int
    refine: Any

    def _program_args(self):
        optimizer, config, refine = self.static_args
        keys, problem, params = self.args
        return (optimizer, keys, problem, params, config, refine)

    def prefetch(self) -> None:
        pipeline.prefetch(plan_program, self.level, *self._program_args(),
                          label=f"plan {self.algorithm}")

    def run(self) -> PlanResult:
        compiled, info = pipeline.compile(plan_program, self.level, *self._program_args(),
                                          label=f"plan {self.algorithm}")
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*self.args))
        run_s = time.perf_counter() - t0
        nodes, curves, terms, pts, accepted = sharding.take(out, self.num_trials)
        res = _result(self.algorithm, self.scene, nodes, curves, terms, pts,
                      np.ones(self.num_trials, dtype=bool), info, run_s)
        return res if self.refine is None else res._replace(
            refined=np.asarray(accepted, dtype=bool))


def plan_job(algorithm: str, scene: Scene, *, config: PathConfig = PathConfig(),
             cost: CostParams = CostParams(), population_size: int = 50, num_steps: int = 200,
             num_trials: int = 50, seed: int = 0, dtype: Any = None, compile: str = "auto",
             refine: RefineConfig | None = None, shared: bool = False,
             **options) -> PlanJob:
    """Validate a population planner's batch and build its program's arguments (:func:`plan`;
    not grid A*), compiling nothing: bad input raises here. ``shared``: the program that
    serves every scene of the same sizes (:func:`jiwoa.uav.path.path_problem`)."""
    compilation.check_mode(compile)
    refine = check_refine(refine)
    spec = algorithms.get(algorithm)
    optimizer, params = spec.build(population_size, num_steps, **_options(algorithm, options))
    problem = path_problem(scene, config, cost, shared=shared)
    keys = sharded_trial_keys(seed, check_num_trials(num_trials))  # over every device, padded
    problem, params = core.prepare(optimizer, problem, params, dtype)
    level = compilation.choose_level(compile, "plan", plan_work(keys.shape[0], num_steps,
                                                                population_size, config))
    return PlanJob(algorithm, scene, level, (optimizer, config, refine), (keys, problem, params),
                   num_trials, refine)


def plan(algorithm: str, scene: Scene, *, config: PathConfig = PathConfig(),
         cost: CostParams = CostParams(), population_size: int = 50, num_steps: int = 200,
         num_trials: int = 50, seed: int = 0, dtype: Any = None, compile: str = "auto",
         refine: RefineConfig | None = None, shared: bool = False,
         **options) -> PlanResult:
    """``num_trials`` plans of ``algorithm`` (a name from ``jiwoa.algorithms.names()``, or
    "grid_astar", alias "astar", for grid A*: see :func:`plan_astar`) as one compiled call.

    ``compile``: "auto", "fast" or "full" (:mod:`jiwoa.compilation`). ``refine``: a
    :class:`jiwoa.uav.refine.RefineConfig` polishes every trial's best path by a gradient
    method on the same cost inside the same compiled program, keeping it only if it stays
    feasible and gets cheaper (``PlanResult.refined`` says where it was kept); grid A* ignores
    it. The program is shared within the process (:mod:`jiwoa.pipeline`); ``shared``: the
    program that serves every scene of the same sizes (:func:`jiwoa.uav.path.path_problem`;
    slower to compile, the same numbers), so a second such scene reuses it."""
    compilation.check_mode(compile)
    if algorithm in ("astar", "grid_astar"):
        check_refine(refine)
        return plan_astar(scene, config=config, cost=cost, dtype=dtype, compile=compile,
                          **options)
    return plan_job(algorithm, scene, config=config, cost=cost, population_size=population_size,
                    num_steps=num_steps, num_trials=num_trials, seed=seed, dtype=dtype,
                    compile=compile, refine=refine, shared=shared, **options).run()


def _result(name, scene, nodes, curves, terms, pts, found, info, run_s):
    """Host-side PlanResult; ``nodes`` were decoded inside the compiled plan program."""
    nd = scene.ndim
    way = np.asarray(nodes, dtype=np.float64)[:, 1:-1, :nd]
    return PlanResult(algorithm=name, waypoints=way, samples=np.asarray(pts)[..., :nd],
                      terms=_to_host(terms), curves=np.asarray(curves, dtype=np.float64),
                      found=np.asarray(found, dtype=bool), compile_s=info.seconds, run_s=run_s,
                      opt_level=info.level, compile_source=info.source)


# ----------------------------------------------------------------------------------------------
# Many tasks


class TasksResult(NamedTuple):
    """``plan_tasks`` output: ``terms`` leaves ``[num_tasks, num_trials]``; ``best`` the
    decision vectors ``[num_tasks, num_trials, dim]``; ``waypoints`` ``[num_tasks, num_trials,
    num_waypoints, ndim]`` and ``samples`` ``[num_tasks, num_trials, num_samples, ndim]``: each
    plan's decoded waypoints and dense spline samples (world coordinates), the path its
    ``terms`` judged, as :func:`plan` returns them."""

    algorithm: str
    best: np.ndarray
    terms: PathTerms
    compile_s: float
    run_s: float
    opt_level: int = compilation.FULL_LEVEL
    compile_source: str = "compiled"
    waypoints: np.ndarray | None = None
    samples: np.ndarray | None = None

    @property
    def plans_per_second(self) -> float:
        return float(np.prod(self.best.shape[:2])) / self.run_s


def _tasks_program(optimizer, keys, problem, params, config, starts, goals):
    """Tasks x trials as ONE program over the (task, trial) pairs (faster on XLA's CPU than a
    vmap of vmaps); trial j of every task uses trial key j."""
    num_tasks, num_trials = starts.shape[0], keys.shape[0]
    flat_keys = jnp.tile(keys, (num_tasks,) + (1,) * (keys.ndim - 1))
    flat_starts = jnp.repeat(starts, num_trials, axis=0)
    flat_goals = jnp.repeat(goals, num_trials, axis=0)

    def one(key, start, goal):
        scene = problem.data.scene.with_endpoints(start, goal)
        p = dataclasses.replace(problem, data=PathData(scene, problem.data.params))
        state, _ = core.run(optimizer, key, p, params)
        nodes = decode(state.best_position, scene, config)
        return (state.best_position, evaluate(state.best_position, scene, problem.data.params,
                                              config), nodes, sample(nodes, config))

    # chunks of TASK_CHUNK (task, trial) pairs: vmapped inside a chunk, one chunk after the
    # other, so the working set of a population step stays in cache (a flat vmap over 1000
    # pairs ran at half the plans per second of a 50-plan batch on this CPU)
    out = jax.lax.map(lambda args: one(*args), (flat_keys, flat_starts, flat_goals),
                      batch_size=min(TASK_CHUNK, num_tasks * num_trials))
    shape = (num_tasks, num_trials)
    return jax.tree_util.tree_map(lambda v: v.reshape(shape + v.shape[1:]), out)


tasks_program = compilation.Program(_tasks_program, static_argnums=(0, 4), name="plan_tasks")
TASK_CHUNK = 50


def plan_tasks(algorithm: str, scene: Scene, starts, goals, *, config: PathConfig = PathConfig(),
               cost: CostParams = CostParams(), population_size: int = 50, num_steps: int = 200,
               num_trials: int = 10, seed: int = 0, dtype: Any = None, compile: str = "auto",
               shared: bool = False, **options) -> TasksResult:
    """Plan N pick tasks (``starts``, ``goals``: ``[N, ndim]``) x ``num_trials`` in one call.

    With ``shared``, one compiled tasks program serves every 3-D scene without an elevation
    model (and every 2-D scene) of the same config, algorithm, population, steps, task and
    trial counts: the scene is padded to the shared slot counts and its flags are data
    (:func:`jiwoa.uav.path.path_problem`); by default the program is the scene's own. It is
    not :func:`plan`'s program: the tasks' (task, trial) pairs run vmapped in chunks of
    ``TASK_CHUNK`` with the endpoints batched, which rounds the final scoring differently from
    a call of ``plan`` per task (measured on plan_warehouse: the same waypoints, a cost 2.9e-6
    apart, and one plan's penalty jump flipped), and keeps the plans per second of 50-pair
    batches (a 10-trial ``plan`` call per task: 2.2 against 3.1 plans per second for 20
    tasks x 10 trials of IWOA, measured once on the shared 2-core machine).

    Every task must be valid in the scene (inside the box and the altitude band, clear of every
    obstacle by the safety radius): checked on the host first, with the task's index in the
    message. ``compile``: "auto", "fast" or "full" (:mod:`jiwoa.compilation`).
    """
    compilation.check_mode(compile)
    nd = scene.ndim
    starts = np.asarray(starts, dtype=np.float64)
    goals = np.asarray(goals, dtype=np.float64)
    if starts.ndim != 2 or starts.shape[1] != nd or goals.shape != starts.shape:
        raise ValueError(f"starts and goals must both have shape [num_tasks, {nd}]; got "
                         f"{starts.shape} and {goals.shape}")
    if nd == 2:
        starts = np.concatenate([starts, np.zeros((len(starts), 1))], 1)
        goals = np.concatenate([goals, np.zeros((len(goals), 1))], 1)
    for i in range(len(starts)):
        for label, p in (("start", starts[i]), ("goal", goals[i])):
            try:
                check_endpoint(scene, p, label, f"task {i}")
            except SceneError as err:
                raise SceneError(str(err)) from None
    spec = algorithms.get(algorithm)
    optimizer, params = spec.build(population_size, num_steps, **_options(algorithm, options))
    problem = path_problem(scene, config, cost, shared=shared)
    keys = trial_keys(seed, check_num_trials(num_trials))
    problem, params = core.prepare(optimizer, problem, params, dtype)
    dt = problem.dtype
    s, g = jnp.asarray(starts, dt), jnp.asarray(goals, dt)
    level = compilation.choose_level(compile, "plan", plan_work(
        len(starts) * keys.shape[0], num_steps, population_size, config))
    compiled, info = pipeline.compile(tasks_program, level, optimizer, keys, problem, params,
                                      config, s, g, label=f"{len(starts)} tasks")
    t0 = time.perf_counter()
    best, terms, nodes, pts = jax.block_until_ready(compiled(keys, problem, params, s, g))
    run_s = time.perf_counter() - t0
    return TasksResult(algorithm=algorithm, best=np.asarray(best), terms=_to_host(terms),
                       compile_s=info.seconds, run_s=run_s, opt_level=info.level,
                       compile_source=info.source,
                       waypoints=np.asarray(nodes)[:, :, 1:-1, :nd],
                       samples=np.asarray(pts)[:, :, :, :nd])
