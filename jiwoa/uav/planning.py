"""Batched path planners (section 6): every registered algorithm on the path problem, grid A*,
and many pick tasks in one call.

* :func:`plan` runs ``num_trials`` independent plans of one algorithm as ONE compiled,
  vmapped call (``jiwoa.run_trials`` machinery), then scores every trial's best path with
  :func:`jiwoa.uav.path.evaluate`. Trial ``i`` uses ``fold_in(key(seed), i)`` and starts from the
  same uniform population as trial ``i`` of every other algorithm (IWOA: its Tent population).
* :func:`plan_astar` is ordinary grid / voxel A* (:mod:`jiwoa.uav.grid`) on the scene's
  occupancy grid: a cell is blocked when its centre's clearance is below the safety radius
  plus half a cell diagonal (every clearance, terrain included, is a certified lower bound of
  a Euclidean distance, which changes by at most the displacement), so the polyline through
  free cell centres keeps the safety radius (the cells holding the start and the goal are always
  free: those points are valid, but may lie inside the inflation margin). Its path is
  resampled to the same number of waypoints (evenly by arc length), turned into the same
  B-spline and scored with the same cost.
  A* is deterministic: one plan, whatever the number of trials. In 3-D it respects the
  pitch limit: voxels ``min(1, k) * cell`` high and only moves that climb at most
  ``k = pitch_safety * tan(max_pitch)`` of their horizontal travel (:func:`astar_spacing`).
* :func:`plan_tasks` plans N (start, goal) pairs in one scene x ``num_trials`` trials as one
  call (vmap over tasks of vmap over trials): the warehouse's many pick tasks.

Timing: compilation is measured apart (``compilation.Program.compile``); ``run_s`` is the wall
time of the compiled batch, ``seconds_per_plan`` = ``run_s / num_trials``.

Longer than 450 lines: the three planners share the result type, the scoring of a best path,
the argument checks and the sharded trial keys; grid A* adds its occupancy grid and its
pitch-aware voxel spacing, which only it uses. Splitting grid A* off is the next step if it
grows.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa import algorithms, compilation, core, sharding
from jiwoa.keys import check_num_trials, sharded_trial_keys, trial_keys
from jiwoa.numerics import resolve_dtype
from jiwoa.uav import grid
from jiwoa.uav.path import (CostParams, PathConfig, PathData, PathTerms, check_cost_params,
                            decode, evaluate, evaluate_nodes, path_problem, sample,
                            segment_clearance)
from jiwoa.uav.scene import Scene, SceneError, cast_scene, check_endpoint

__all__ = ["PlanResult", "plan", "plan_astar", "plan_tasks", "TasksResult", "occupancy",
           "astar_grid_shape", "astar_spacing"]


class PlanResult(NamedTuple):
    """Host-side (NumPy) results of one algorithm's plans.

    Attributes:
      algorithm: its name.
      waypoints: ``[trials, num_waypoints, ndim]`` in world coordinates.
      samples: ``[trials, num_samples, ndim]`` the dense spline.
      terms: :class:`PathTerms` with ``[trials]`` arrays.
      curves: ``[trials, num_steps + 1]`` best-so-far cost (A*: ``[1, 1]``).
      found: ``[trials]`` whether the planner produced a path at all (A*: a grid path exists).
      compile_s, run_s: seconds; ``seconds_per_plan = run_s / trials``.
      opt_level, compile_source: the XLA optimisation level of the program and whether it was
        compiled or loaded from the persistent cache (:mod:`jiwoa.compilation`).
    """

    algorithm: str
    waypoints: np.ndarray
    samples: np.ndarray
    terms: PathTerms
    curves: np.ndarray
    found: np.ndarray
    compile_s: float
    run_s: float
    grid_length: float | None = None  # A*: length of the grid path itself (world units)
    opt_level: int = compilation.FULL_LEVEL
    compile_source: str = "compiled"

    @property
    def num_trials(self) -> int:
        return int(self.waypoints.shape[0])

    @property
    def seconds_per_plan(self) -> float:
        return self.run_s / max(self.num_trials, 1)

    @property
    def success(self) -> np.ndarray:
        """Collision-free and within every constraint (and found)."""
        return np.asarray(self.terms.feasible, dtype=bool) & self.found


def _score(positions, scene, cost, config):
    def one(x):
        nodes = decode(x, scene, config)
        return evaluate(x, scene, cost, config), sample(nodes, config), nodes
    return jax.vmap(one)(positions)


def _plan_program(optimizer, keys, problem, params, config):
    state, trace = core.run_batch(optimizer, keys, problem, params)
    terms, pts, nodes = _score(state.best_position, problem.data.scene, problem.data.params,
                               config)
    return nodes, trace.curve, terms, pts


plan_program = compilation.Program(_plan_program, static_argnums=(0, 4), name="plan")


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


def plan(algorithm: str, scene: Scene, *, config: PathConfig = PathConfig(),
         cost: CostParams = CostParams(), population_size: int = 50, num_steps: int = 200,
         num_trials: int = 50, seed: int = 0, dtype: Any = None, compile: str = "auto",
         **options) -> PlanResult:
    """``num_trials`` plans of ``algorithm`` (a name from ``jiwoa.algorithms.names()``, or
    "grid_astar", alias "astar", for grid A*: see :func:`plan_astar`) as one compiled call.

    ``compile``: "auto", "fast" or "full" (:mod:`jiwoa.compilation`)."""
    compilation.check_mode(compile)
    if algorithm in ("astar", "grid_astar"):
        return plan_astar(scene, config=config, cost=cost, dtype=dtype, compile=compile,
                          **options)
    spec = algorithms.get(algorithm)
    optimizer, params = spec.build(population_size, num_steps, **_options(algorithm, options))
    problem = path_problem(scene, config, cost)
    keys = sharded_trial_keys(seed, check_num_trials(num_trials))  # over every device, padded
    problem, params = core.prepare(optimizer, problem, params, dtype)
    level = compilation.choose_level(compile, "plan", plan_work(keys.shape[0], num_steps,
                                                                population_size, config))
    compiled, info = plan_program.compile(level, optimizer, keys, problem, params, config,
                                          label=f"plan {algorithm}")
    t0 = time.perf_counter()
    nodes, curves, terms, pts = jax.block_until_ready(compiled(keys, problem, params))
    run_s = time.perf_counter() - t0
    nodes, curves, terms, pts = sharding.take((nodes, curves, terms, pts), num_trials)
    return _result(algorithm, scene, nodes, curves, terms, pts,
                   np.ones(num_trials, dtype=bool), info, run_s)


def _result(name, scene, nodes, curves, terms, pts, found, info, run_s):
    """Host-side PlanResult; ``nodes`` were decoded inside the compiled plan program."""
    nd = scene.ndim
    way = np.asarray(nodes, dtype=np.float64)[:, 1:-1, :nd]
    return PlanResult(algorithm=name, waypoints=way, samples=np.asarray(pts)[..., :nd],
                      terms=_to_host(terms), curves=np.asarray(curves, dtype=np.float64),
                      found=np.asarray(found, dtype=bool), compile_s=info.seconds, run_s=run_s,
                      opt_level=info.level, compile_source=info.source)


# ----------------------------------------------------------------------------------------------
# Grid A*


def astar_grid_shape(scene: Scene, cell) -> tuple[int, ...]:
    """Cells per axis of the occupancy grid over the box (3-D: over the altitude band).

    ``cell``: one spacing for every axis, or one per axis (the pitch-aware 3-D grid of
    :func:`plan_astar`: :func:`astar_spacing`)."""
    lo, hi = _grid_box(scene)
    cells = _per_axis(cell, scene.ndim)
    return tuple(max(int(math.floor((h - l) / c)) + 1, 2) for l, h, c in zip(lo, hi, cells))


PITCH_SAFETY = 0.6  # grid A* climbs at most this fraction of tan(max_pitch) (astar_spacing)


def astar_spacing(scene: Scene, cell: float, max_pitch: float,
                  safety: float = PITCH_SAFETY) -> tuple[tuple[float, ...], float | None]:
    """The pitch-aware grid of :func:`plan_astar`: ``(spacing per axis, max_slope)``.

    2-D: ``((cell, cell), None)``. 3-D: the climb limit ``max_slope = safety * tan(max_pitch)``
    and anisotropic voxels ``(cell, cell, min(1, max_slope) * cell)``, so that every voxel
    move but the pure vertical ones (which :mod:`jiwoa.uav.grid` drops under ``max_slope``)
    climbs at most ``max_slope`` of its horizontal length: a pitch of at most
    ``atan(safety * tan(max_pitch))`` (31.0 degrees for 45 and the default 0.6), leaving the
    resampled B-spline room to round the grid path's corners within ``max_pitch``.
    """
    if scene.ndim == 2:
        return (float(cell), float(cell)), None
    slope = float(safety) * math.tan(float(max_pitch))
    return (float(cell), float(cell), float(cell) * min(1.0, slope)), slope


def _per_axis(cell, nd):
    if isinstance(cell, (int, float, np.integer, np.floating)):
        return (float(cell),) * nd
    return tuple(float(c) for c in cell)


def _half_diagonal(cell, nd):
    if isinstance(cell, (int, float, np.integer, np.floating)):
        return 0.5 * cell * math.sqrt(nd)
    return 0.5 * math.sqrt(sum(float(c) ** 2 for c in cell))


def _grid_box(scene: Scene):
    nd = scene.ndim
    lo = np.asarray(scene.lower, dtype=np.float64)[:nd].copy()
    hi = np.asarray(scene.upper, dtype=np.float64)[:nd].copy()
    if nd == 3:
        lo[2], hi[2] = np.asarray(scene.altitude, dtype=np.float64)
    return lo, hi


def _cell_centres(scene: Scene, shape, cell, dtype):
    lo, _ = _grid_box(scene)
    cells = _per_axis(cell, scene.ndim)
    axes = [jnp.asarray(lo[k] + cells[k] * np.arange(n), dtype) for k, n in enumerate(shape)]
    mesh = jnp.meshgrid(*axes, indexing="ij")
    pts = [m.reshape(-1) for m in mesh]
    if scene.ndim == 2:
        pts.append(jnp.zeros_like(pts[0]))
    return pts


def occupancy(scene: Scene, cell, dtype=jnp.float32, margin: float = 0.0) -> jax.Array:
    """Blocked cells: centre clearance < safety radius + margin + inflation (module docstring).

    ``cell``: one spacing, or one per axis (the inflation is then half the voxel's diagonal).

    The start and the goal are valid points that may lie inside the inflation margin: every
    cell within two cell diagonals of either whose centre keeps the safety radius (uninflated)
    is free, so A* can leave the start and reach the goal.
    """
    dtype = resolve_dtype(dtype)
    shape = astar_grid_shape(scene, cell)
    pts = _cell_centres(scene, shape, cell, dtype)
    clear = segment_clearance(pts, pts, scene)
    half_diag = _half_diagonal(cell, scene.ndim)
    # clear bounds a Euclidean distance D (terrain too) and |D(p) - D(c)| <= |p - c|
    safety = scene.safety_radius.astype(dtype)
    blocked = clear < safety + margin + half_diag
    if scene.ndim == 3 and not isinstance(cell, (int, float, np.integer, np.floating)):
        # pitch-aware voxels: keep the margin from the altitude band's floor and ceiling too,
        # room for the interpolating spline's overshoot (one cubic spacing: as before)
        band = scene.altitude.astype(dtype)
        blocked = blocked | (pts[2] < band[0] + margin) | (pts[2] > band[1] - margin)
    for end in (scene.start, scene.goal):
        d2 = sum((p - end[k].astype(dtype)) ** 2 for k, p in enumerate(pts[: scene.ndim]))
        near = d2 <= (4.0 * half_diag) ** 2
        blocked = blocked & ~(near & (clear >= safety))
    return blocked.reshape(shape)


def _resample(cells_world, length, start, goal, n):
    """n waypoints evenly spaced by arc length along the polyline start, cells..., goal."""
    cap = cells_world.shape[0]
    idx = jnp.arange(cap)
    valid = idx < length
    # replace the first and last valid cells by the exact start and goal
    pts = jnp.where((idx == 0)[:, None], start[None], cells_world)
    pts = jnp.where((idx == length - 1)[:, None], goal[None], pts)
    pts = jnp.where(valid[:, None], pts, goal[None])
    seg = jnp.linalg.norm(jnp.diff(pts, axis=0), axis=1)
    cum = jnp.concatenate([jnp.zeros(1, pts.dtype), jnp.cumsum(seg)])
    total = cum[-1]
    targets = total * jnp.arange(1, n + 1, dtype=pts.dtype) / (n + 1)
    j = jnp.clip(jnp.searchsorted(cum, targets, side="right") - 1, 0, cap - 2)
    span = jnp.where(seg[j] > 0, seg[j], 1.0)
    w = jnp.clip((targets - cum[j]) / span, 0.0, 1.0)
    return pts[j] + w[:, None] * (pts[j + 1] - pts[j])


def _astar_program(scene, occ, cell, config, cost, max_slope=None):
    """``cell``: a float (one spacing), or per-axis spacings (a tuple) with the climb limit
    ``max_slope`` (3-D, :func:`astar_spacing`)."""
    nd = scene.ndim
    dt = scene.lower.dtype
    lo = jnp.asarray(_grid_box_traced(scene), dt)
    shape = jnp.asarray(occ.shape)
    rel = None                                        # the cells' shape relative to cell[0]
    unit = cell
    if isinstance(cell, tuple):
        rel = tuple(c / cell[0] for c in cell)
        unit = cell[0]
        cell = jnp.asarray(cell, dt)
    start_c = jnp.clip(jnp.round((scene.start[:nd] - lo) / cell).astype(jnp.int32), 0, shape - 1)
    goal_c = jnp.clip(jnp.round((scene.goal[:nd] - lo) / cell).astype(jnp.int32), 0, shape - 1)
    # the start and goal are valid points (the scene checks them), but their cells can fall
    # inside the inflation margin: they are always free, so A* can leave and reach them
    occ = occ.at[tuple(start_c)].set(False).at[tuple(goal_c)].set(False)
    # the search's g/f scores in float32 whatever the scene's dtype, as they always were (grid
    # A*'s own default follows JAX's, float64 under x64: that would change which of several
    # equal-cost paths `jiwoa plan`, run in float64, reports)
    res = grid.astar(occ, start_c, goal_c, dtype=jnp.float32, spacing=rel, max_slope=max_slope)
    world = lo[None] + (cell if rel is None else cell[None]) * res.cells.astype(dt)
    way = _resample(world, res.length, scene.start[:nd], scene.goal[:nd], config.num_waypoints)
    full = way if nd == 3 else jnp.concatenate([way, jnp.zeros((way.shape[0], 1), dt)], 1)
    nodes = jnp.concatenate([scene.start[None], full, scene.goal[None]], axis=0)
    terms = evaluate_nodes(nodes, scene, cost, config)
    pts = sample(nodes, config)
    return nodes, terms, pts, res.found, res.cost * unit


def _grid_box_traced(scene):
    nd = scene.ndim
    lo = scene.lower[:nd]
    if nd == 3:
        lo = lo.at[2].set(scene.altitude[0])
    return lo


def astar_level(compile: str) -> int:
    """The XLA level of grid A*: one search, a short run, so "auto" is "fast"."""
    return compilation.FULL_LEVEL if compile == "full" else compilation.FAST_LEVEL


astar_program = compilation.Program(_astar_program, static_argnums=(2, 3, 5), name="grid A*")


def plan_astar(scene: Scene, *, config: PathConfig = PathConfig(),
               cost: CostParams = CostParams(), cell: float | None = None,
               margin: float | None = None, dtype: Any = None,
               compile: str = "auto", pitch_safety: float = PITCH_SAFETY) -> PlanResult:
    """Grid / voxel A* on the scene's occupancy grid, scored like every other planner.

    ``cell``: grid spacing in world units (default: the box's largest extent / 100 in 2-D,
    / 60 in 3-D); ``margin``: extra inflation of the obstacles beyond the safety radius
    (default: the cost's ``d_min``, room for the spline to cut the grid path's corners).
    ``curves`` is ``[1, 1]`` (the final cost), ``found`` says whether the grid
    has a path at all; ``terms`` score its spline (which can still be infeasible: the spline
    through resampled waypoints cuts corners the grid path did not). ``compile``: "auto" or
    "fast" (one search: fast) or "full" (:mod:`jiwoa.compilation`).

    3-D: pitch-aware voxel A* (:func:`astar_spacing`). ``cell`` is the horizontal spacing; the
    voxels are ``min(1, k) * cell`` high and the search climbs at most ``k = pitch_safety *
    tan(cost.max_pitch)`` of its horizontal travel (no pure vertical move), with the
    slope-limited distance as its (consistent) heuristic (:mod:`jiwoa.uav.grid`). A goal that
    cannot be reached under that limit gives ``found=False``. ``pitch_safety`` in (0, 1]:
    the margin left for the spline's corner rounding. 2-D ignores it.
    """
    compilation.check_mode(compile)
    check_cost_params(cost)
    dt = resolve_dtype(dtype)
    lo, hi = _grid_box(scene)
    if cell is None:
        cell = float(np.max(hi - lo)) / (100.0 if scene.ndim == 2 else 60.0)
    if not isinstance(cell, (int, float)) or not math.isfinite(cell) or cell <= 0:
        raise ValueError(f"cell must be a positive grid spacing; got {cell!r}")
    cell = float(cell)
    margin = float(cost.d_min) if margin is None else margin
    if not math.isfinite(margin) or margin < 0:
        raise ValueError(f"margin must be a finite number >= 0; got {margin!r}")
    if not 0 < pitch_safety <= 1:
        raise ValueError(f"pitch_safety must be in (0, 1]; got {pitch_safety!r}")
    spacing, max_slope = astar_spacing(scene, cell, float(cost.max_pitch), pitch_safety)
    if scene.ndim == 3:
        cell = spacing                                # anisotropic voxels, climb-limited moves
    cells = int(np.prod(astar_grid_shape(scene, cell)))
    if cells > 4_000_000:
        raise ValueError(f"cell = {cell} gives a grid of {cells} cells; the limit is 4,000,000: "
                         "choose a larger cell")
    scene = cast_scene(scene, dt)
    cost = CostParams(*(jnp.asarray(v, dt) for v in cost))
    t0 = time.perf_counter()
    occ = jax.block_until_ready(occupancy(scene, cell, dt, margin))
    occ_s = time.perf_counter() - t0
    level = astar_level(compile)
    compiled, info = astar_program.compile(level, scene, occ, cell, config, cost, max_slope,
                                           label="grid A*")
    compile_s = occ_s + info.seconds
    t0 = time.perf_counter()
    occ = jax.block_until_ready(occupancy(scene, cell, dt, margin))
    nodes, terms, pts, found, grid_length = jax.block_until_ready(compiled(scene, occ, cost))
    run_s = time.perf_counter() - t0
    terms = jax.tree_util.tree_map(lambda v: np.asarray(v)[None], terms)
    nd = scene.ndim
    return PlanResult(algorithm="grid_astar", waypoints=np.asarray(nodes)[None, 1:-1, :nd],
                      samples=np.asarray(pts)[None, :, :nd], terms=terms,
                      curves=np.asarray(terms.cost, dtype=np.float64)[:, None],
                      found=np.asarray(found)[None], compile_s=compile_s, run_s=run_s,
                      grid_length=float(grid_length), opt_level=info.level,
                      compile_source=info.source)


# ----------------------------------------------------------------------------------------------
# Many tasks


class TasksResult(NamedTuple):
    """``plan_tasks`` output: ``terms`` leaves ``[num_tasks, num_trials]``; ``best`` the
    decision vectors ``[num_tasks, num_trials, dim]``."""

    algorithm: str
    best: np.ndarray
    terms: PathTerms
    compile_s: float
    run_s: float
    opt_level: int = compilation.FULL_LEVEL
    compile_source: str = "compiled"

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
        return state.best_position, evaluate(state.best_position, scene, problem.data.params,
                                             config)

    # chunks of TASK_CHUNK (task, trial) pairs: vmapped inside a chunk, one chunk after the
    # other, so the working set of a population step stays in cache (a flat vmap over 1000
    # pairs ran at half the plans per second of a 50-plan batch on this CPU)
    best, terms = jax.lax.map(lambda args: one(*args), (flat_keys, flat_starts, flat_goals),
                              batch_size=min(TASK_CHUNK, num_tasks * num_trials))
    shape = (num_tasks, num_trials)
    return jax.tree_util.tree_map(lambda v: v.reshape(shape + v.shape[1:]), (best, terms))


tasks_program = compilation.Program(_tasks_program, static_argnums=(0, 4), name="plan_tasks")
TASK_CHUNK = 50


def plan_tasks(algorithm: str, scene: Scene, starts, goals, *, config: PathConfig = PathConfig(),
               cost: CostParams = CostParams(), population_size: int = 50, num_steps: int = 200,
               num_trials: int = 10, seed: int = 0, dtype: Any = None, compile: str = "auto",
               **options) -> TasksResult:
    """Plan N pick tasks (``starts``, ``goals``: ``[N, ndim]``) x ``num_trials`` in one call.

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
    problem = path_problem(scene, config, cost)
    keys = trial_keys(seed, check_num_trials(num_trials))
    problem, params = core.prepare(optimizer, problem, params, dtype)
    dt = problem.dtype
    s, g = jnp.asarray(starts, dt), jnp.asarray(goals, dt)
    level = compilation.choose_level(compile, "plan", plan_work(
        len(starts) * keys.shape[0], num_steps, population_size, config))
    compiled, info = tasks_program.compile(level, optimizer, keys, problem, params, config, s, g,
                                           label=f"{len(starts)} tasks")
    t0 = time.perf_counter()
    best, terms = jax.block_until_ready(compiled(keys, problem, params, s, g))
    run_s = time.perf_counter() - t0
    return TasksResult(algorithm=algorithm, best=np.asarray(best), terms=_to_host(terms),
                       compile_s=info.seconds, run_s=run_s, opt_level=info.level,
                       compile_source=info.source)
