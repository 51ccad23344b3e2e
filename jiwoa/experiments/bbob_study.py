"""The BBOB study (`jiwoa bench` on a ``suite = "bbob"`` file): every arm on COCO's noiseless
functions, with COCO-style runtime ECDFs, tables of evaluations to targets, rank tests and a
verdict on the reference arm.

How it runs. One arm in one dimension is ONE compiled program: a ``lax.map`` over the functions
(inside an iteration the function's index is a scalar, so :func:`jiwoa.problems.bbob.
suite_fitness`'s ``lax.switch`` computes one function), and inside it a ``vmap`` over the
instances (the instance is data) and the runs. Every arm of a study sees, in run ``r`` of
instance ``i`` of function ``f``, the key ``fold_in(fold_in(fold_in(key(seed), f), i), r)``:
arms with the same population size start from the same points. Each (arm, dimension) is
written to ``DIR/cells/<arm>_d<D>.npz`` as soon as it finishes, so an interrupted study resumes.

What is measured. A run's best-so-far is recorded after every step (``record="curve"``); the
evaluations after step t are ``initial + t per_step`` (the algorithm's evaluation sites), so a
target's runtime is the evaluation count at the end of the first step whose best is within it:
the run reached it at that count or a little before (at most one step's evaluations early),
where COCO records the exact evaluation. The 51 targets are COCO's, ``f - f_opt`` in
``10^2, 10^1.8, ..., 10^-8``.

* runtime ECDF: the fraction of (run, target) pairs whose runtime is at most ``x D``
  evaluations, against ``x`` (log scale), over all functions and per BBOB group; every function
  weighs the same. This is the plain fraction of the runs made, without COCO's simulated
  restarts (bootstrapped runs of a run-length distribution), so a curve stops at the budget.
* ERT (expected running time, COCO's aRT): the evaluations of all runs until they reached the
  target or the budget, divided by the number of runs that reached it (inf when none did).
* rank tests: per function and dimension, the two-sided Wilcoxon rank-sum test of the
  reference's final errors against each arm's (alpha 0.05); over the (function, instance, run)
  triples of a dimension, the two-sided sign test of which of the two ended lower; the
  Friedman test over functions of the arms' median final errors.

COCO's own data format (for ``cocopp``) is not written.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from jiwoa import compilation, core, pipeline
from jiwoa.experiments.bbob_config import BbobConfig, arm_shape
from jiwoa.experiments.cells import cell_path, read_cell, write_cell
from jiwoa.experiments.study import Arm
from jiwoa.objective import Problem
from jiwoa.problems import bbob

__all__ = ["TARGETS", "ECDF_POINTS", "ArmResult", "SuiteJob", "suite_job", "run_jobs",
           "runtimes", "ert", "ecdf", "sign_test", "suite_program", "suite_keys",
           "suite_data"]

TARGETS = 10.0 ** np.linspace(2.0, -8.0, 51)   # COCO's 51 targets on f - f_opt
ECDF_POINTS = 10.0 ** np.linspace(0.0, 7.0, 141)   # evaluations / D where the ECDF is drawn


# ----------------------------------------------------------------------------------------------
# The program


def _run_suite(optimizer, fitness, keys, lower, upper, index, instances, params):
    """Every function (``lax.map``) x instance x run (``vmap``) of one arm in one dimension:
    ``(final best [F, I, R], curves [F, I, R, steps + 1])``."""
    def one_function(slot):
        idx, insts, fkeys = slot

        def one_instance(inst, ikeys):
            problem = Problem(fitness=fitness, lower=lower, upper=upper, name="bbob",
                              data=bbob.SuiteData(idx, inst))
            state, trace = core.run_batch(optimizer, ikeys, problem, params, record="curve")
            return state.best_fitness, trace.curve

        return jax.vmap(one_instance)(insts, fkeys)

    return jax.lax.map(one_function, (index, instances, keys))


suite_program = compilation.Program(_run_suite, static_argnums=(0, 1), name="bbob_suite")


def suite_keys(seed: int, functions, instances, runs: int) -> jax.Array:
    """``[F, I, R]`` typed keys: ``fold_in(fold_in(fold_in(key(seed), f), i), r)``."""
    base = jax.random.key(int(seed))
    f = jnp.asarray(functions, jnp.uint32)
    i = jnp.asarray(instances, jnp.uint32)
    r = jnp.arange(runs, dtype=jnp.uint32)
    fold = jax.random.fold_in
    return jax.vmap(lambda fk: jax.vmap(lambda ik: jax.vmap(lambda rk: fold(ik, rk))(r))(
        jax.vmap(lambda ii: fold(fk, ii))(i)))(jax.vmap(lambda ff: fold(base, ff))(f))


def suite_data(functions, instances, dim: int, dtype) -> bbob.Instance:
    """The instances of every function, stacked ``[F, I, ...]`` in the suite layout."""
    dt = np.dtype(dtype)
    rows = [[bbob.suite_instance(f, i, dim) for i in instances] for f in functions]
    return bbob.Instance(*(np.stack([np.stack([inst[k] for inst in row]) for row in rows]
                                    ).astype(dt) for k in range(len(bbob.Instance._fields))))


@dataclasses.dataclass
class ArmResult:
    """One arm in one dimension (host arrays)."""

    label: str
    dim: int
    population_size: int
    initial: int              # evaluations of init
    per_step: int             # evaluations of one step
    num_steps: int
    f_opt: np.ndarray         # [F, I]
    final_error: np.ndarray   # [F, I, R] final f - f_opt
    runtime: np.ndarray       # [F, I, R, len(TARGETS)] evaluations to each target (inf: never)
    compile_s: float
    run_s: float
    opt_level: int
    compile_source: str

    @property
    def spent(self) -> int:
        """The evaluations of a whole run."""
        return self.initial + self.num_steps * self.per_step


def runtimes(errors: np.ndarray, initial: int, per_step: int,
             targets: np.ndarray = TARGETS) -> np.ndarray:
    """Evaluations to each target: ``errors [..., steps + 1]`` (best-so-far f - f_opt after
    init and after each step, non-increasing) -> ``[..., len(targets)]`` (inf: never reached)."""
    e = np.asarray(errors, dtype=np.float64)
    hit = e[..., None, :] <= np.asarray(targets)[:, None]        # [..., T, steps + 1]
    first = np.argmax(hit, axis=-1)
    reached = np.any(hit, axis=-1)
    return np.where(reached, initial + first * float(per_step), np.inf)


def ert(runtime: np.ndarray, spent: float) -> np.ndarray:
    """COCO's expected running time over the runs (axis -2 of ``runtime [..., runs, T]``):
    ``sum(min(runtime, spent)) / #reached`` (inf when no run reached the target)."""
    rt = np.asarray(runtime, dtype=np.float64)
    ok = np.isfinite(rt)
    total = np.where(ok, rt, float(spent)).sum(axis=-2)
    count = ok.sum(axis=-2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.inf)


def ecdf(runtime: np.ndarray, dim: int, points: np.ndarray = ECDF_POINTS) -> np.ndarray:
    """Fraction of the (run, target) pairs of ``runtime [F, I, R, T]`` reached within
    ``points x dim`` evaluations, every function weighing the same -> ``[len(points)]``."""
    rt = np.asarray(runtime, dtype=np.float64) / dim
    per_function = np.stack([np.mean(rt[f][..., None] <= points, axis=(0, 1, 2))
                             for f in range(rt.shape[0])])
    return per_function.mean(axis=0)


# ----------------------------------------------------------------------------------------------
# Jobs: one (arm, dimension) ready to compile and run


@dataclasses.dataclass
class SuiteJob:
    arm: Arm
    dim: int
    optimizer: object
    params: object
    initial: int
    per_step: int
    level: int
    fitness: Callable
    args: tuple
    f_opt: np.ndarray

    def prefetch(self) -> None:
        pipeline.prefetch(suite_program, self.level, self.optimizer, self.fitness, *self.args,
                          label=f"{self.arm.label} {self.dim}-D")

    def run(self) -> ArmResult:
        compiled, info = pipeline.compile(suite_program, self.level, self.optimizer,
                                          self.fitness, *self.args,
                                          label=f"{self.arm.label} {self.dim}-D")
        start = time.perf_counter()
        final, curves = jax.block_until_ready(compiled(*self.args))
        run_s = time.perf_counter() - start
        fopt = self.f_opt[:, :, None]
        final_error = np.asarray(final, np.float64) - fopt
        errors = np.asarray(curves, np.float64) - fopt[..., None]
        return ArmResult(label=self.arm.label, dim=self.dim,
                         population_size=self.optimizer.population_size,
                         initial=self.initial, per_step=self.per_step,
                         num_steps=self.optimizer.num_steps, f_opt=self.f_opt,
                         final_error=final_error,
                         runtime=runtimes(errors, self.initial, self.per_step),
                         compile_s=info.seconds, run_s=run_s, opt_level=info.level,
                         compile_source=info.source)


def suite_job(config: BbobConfig, arm: Arm, dim: int) -> SuiteJob:
    """Validate an arm in one dimension and build its program's arguments (nothing compiled)."""
    dtype = core.resolve_dtype(config.dtype)
    optimizer, params, initial, per_step = arm_shape(arm, dim, config.budget)
    fitness = bbob.suite_fitness(config.functions)
    lower, upper = np.full(dim, -5.0), np.full(dim, 5.0)
    probe = Problem(fitness=fitness, lower=lower, upper=upper, name="bbob",
                    data=bbob.SuiteData(np.int32(0), bbob.suite_instance(
                        config.functions[0], config.instances[0], dim)))
    prepared, params = core.prepare(optimizer, probe, params, dtype)
    data64 = suite_data(config.functions, config.instances, dim, np.float64)
    data = bbob.Instance(*(leaf.astype(dtype) for leaf in data64))
    keys = suite_keys(config.seed, config.functions, config.instances, config.runs_per_instance)
    runs = len(config.functions) * config.num_runs
    level = compilation.choose_level(config.compile, "population",
                                     core.batch_work(optimizer, prepared, runs))
    args = (keys, prepared.lower, prepared.upper,
            np.arange(len(config.functions), dtype=np.int32), data, params)
    f_opt = np.asarray(data64.f_opt)
    return SuiteJob(arm=arm, dim=dim, optimizer=optimizer, params=params, initial=initial,
                    per_step=per_step, level=level, fitness=fitness, args=args, f_opt=f_opt)


# ----------------------------------------------------------------------------------------------
# Cells (resume)


def _cell_name(label: str, dim: int) -> str:
    return f"{label}_d{dim:02d}"


def _save(out: Path, result: ArmResult, fingerprint: str) -> None:
    arrays = {k: getattr(result, k) for k in ("f_opt", "final_error", "runtime")}
    meta = {"fingerprint": fingerprint, "opt_level": result.opt_level,
            "compile_source": result.compile_source, "population_size": result.population_size,
            "initial": result.initial, "per_step": result.per_step,
            "num_steps": result.num_steps, "compile_s": result.compile_s, "run_s": result.run_s}
    write_cell(cell_path(out, _cell_name(result.label, result.dim)), arrays, meta)


def _load(out: Path, label: str, dim: int, fingerprint: str, level: int) -> ArmResult | None:
    z = read_cell(cell_path(out, _cell_name(label, dim)), fingerprint, level)
    if z is None:
        return None
    try:
        return ArmResult(label=label, dim=dim, population_size=int(z["population_size"]),
                         initial=int(z["initial"]), per_step=int(z["per_step"]),
                         num_steps=int(z["num_steps"]), f_opt=z["f_opt"],
                         final_error=z["final_error"], runtime=z["runtime"],
                         compile_s=float(z["compile_s"]), run_s=float(z["run_s"]),
                         opt_level=level, compile_source=str(z["compile_source"]))
    except (KeyError, ValueError):
        return None


# ----------------------------------------------------------------------------------------------
# Running


def run_jobs(config: BbobConfig, out: str | Path, *, force: bool = False,
             progress: Callable[[str, bool], None] | None = None):
    """Run (or resume from ``out/cells``) every (arm, dimension) of a BBOB study:
    ``(results {(label, dim): ArmResult}, seconds, number resumed)``. Every program that has to
    run is queued on the background compiler first. Call inside ``jax.enable_x64`` for a
    float64 study (:func:`jiwoa.experiments.bbob_report.run_bbob` does)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fingerprint = config.fingerprint()
    started = time.perf_counter()
    plan = []
    for dim in config.dims:
        for arm in config.arms:
            job = suite_job(config, arm, dim)
            found = None if force else _load(out, arm.label, dim, fingerprint, job.level)
            plan.append((arm, dim, job, found))
    for _, _, job, found in plan:
        if found is None:
            job.prefetch()
    results: dict[tuple[str, int], ArmResult] = {}
    resumed = 0
    for arm, dim, job, found in plan:
        if progress is not None:
            progress(f"{arm.label} {dim}-D" + (" (resumed)" if found is not None else ""),
                     found is not None)
        if found is None:
            found = job.run()
            _save(out, found, fingerprint)
        else:
            resumed += 1
        results[(arm.label, dim)] = found
    return results, time.perf_counter() - started, resumed


def sign_test(a: np.ndarray, b: np.ndarray) -> tuple[int, int, float]:
    """``(wins of a, wins of b, two-sided p)``: which of two paired samples ended lower, ties
    left out (binomial test at 1/2; p = 1 when every pair ties)."""
    a, b = np.ravel(a), np.ravel(b)
    wins_a, wins_b = int(np.sum(a < b)), int(np.sum(b < a))
    n = wins_a + wins_b
    p = 1.0 if n == 0 else float(stats.binomtest(wins_a, n, 0.5).pvalue)
    return wins_a, wins_b, p
