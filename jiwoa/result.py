"""What :func:`jiwoa.minimize` returns: per-trial arrays, a scipy-style view, a plot.

:class:`MinimizeResult` keeps every trial (``best_position``, ``best_fitness``, ``curve``,
``num_evals``, ``stop_step``, ``stop_reason``) and, like ``scipy.optimize.OptimizeResult``,
offers the best trial's view: ``x``, ``fun``, ``nfev``, ``nit``, ``success``, ``message``.
``res.plot()`` draws the convergence band (median and interquartile range of the best-so-far
over the trials).

matplotlib is imported when ``plot`` is first called, through ``importlib`` rather than an
import statement at the top: importing ``matplotlib.pyplot`` costs 0.3-0.4 s, which every
``import jiwoa`` would otherwise pay, and it must not pick a backend for a notebook.
"""

from __future__ import annotations

import importlib
from typing import Any, NamedTuple

import numpy as np

__all__ = ["MinimizeResult", "convergence_band"]


class MinimizeResult(NamedTuple):
    """What :func:`jiwoa.minimize` returns (NumPy arrays, on the host).

    Attributes:
      best_position: ``[num_dims]``, or ``[num_trials, num_dims]`` when ``num_trials > 1``.
      best_fitness: scalar, or ``[num_trials]``.
      curve: best-so-far per step including the initial population, ``[num_steps + 1]`` or
        ``[num_trials, num_steps + 1]`` (a trial that stopped early repeats its final best).
      num_evals: fitness evaluations per trial.
      algorithm: the algorithm's name.
      trace: the full :class:`jiwoa.Trace` (NumPy), for diagnostics.
      stop_step: steps each trial took (``num_steps`` unless a stopping rule fired).
      stop_reason: why each trial stopped, a name of :data:`jiwoa.stopping.STOP_REASONS`
        (``"num_steps"``, ``"target"``, ``"max_evals"``, ``"stall"``, ``"max_time"``,
        ``"callback"``).
      messages: a sentence per trial saying why and when it stopped.
      target: the ``target`` of the run, or None.
      objective: ``"jax"``, ``"numpy"`` or ``"python"``: how ``fun`` was called.

    The scipy-style view (the best trial's): ``x``, ``fun``, ``nfev``, ``nit``, ``success``,
    ``message``.
    """

    best_position: np.ndarray
    best_fitness: np.ndarray
    curve: np.ndarray
    num_evals: np.ndarray
    algorithm: str
    trace: Any
    stop_step: Any = None
    stop_reason: Any = None
    messages: tuple = ()
    target: float | None = None
    objective: str = "jax"

    # -- the scipy-style view
    @property
    def best_trial(self) -> int:
        """Index of the trial with the lowest final value (0 for a single trial)."""
        fitness = np.atleast_1d(self.best_fitness)
        return int(np.argmin(np.where(np.isnan(fitness), np.inf, fitness)))

    def _pick(self, value):
        arr = np.asarray(value)
        return arr if np.ndim(self.best_fitness) == 0 else arr[self.best_trial]

    @property
    def x(self) -> np.ndarray:
        """The best point found (best trial)."""
        return self._pick(self.best_position)

    @property
    def fun(self) -> float:
        """The best value found (best trial)."""
        return float(self._pick(self.best_fitness))

    @property
    def nfev(self) -> int:
        """Evaluations the best trial used."""
        return int(self._pick(self.num_evals))

    @property
    def nit(self) -> int:
        """Steps the best trial took."""
        return int(self._pick(self.stop_step))

    @property
    def success(self) -> bool:
        """The best value is finite and, when a ``target`` was set, reaches it."""
        fun = self.fun
        return bool(np.isfinite(fun) and (self.target is None or fun <= self.target))

    @property
    def message(self) -> str:
        """Why the best trial stopped."""
        if not self.messages:
            return ""
        return self.messages[0] if len(self.messages) == 1 else self.messages[self.best_trial]

    def plot(self, ax: Any = None, label: str | None = None, log: bool | None = None):
        """Draw the convergence band: median and interquartile range of the best-so-far over
        the trials, against the step. Returns the matplotlib Axes (a new figure when ``ax`` is
        None); ``log`` (default: when every value is positive) sets a log y scale."""
        if ax is None:
            plt = importlib.import_module("matplotlib.pyplot")
            _, ax = plt.subplots(figsize=(5.5, 3.6))
        convergence_band(ax, np.atleast_2d(self.curve), label=label or self.algorithm, log=log)
        return ax


def convergence_band(ax: Any, curves: np.ndarray, label: str = "", log: bool | None = None):
    """Median line and 25-75% band of ``curves [trials, steps + 1]`` on ``ax``."""
    curves = np.asarray(curves, dtype=np.float64)
    steps = np.arange(curves.shape[1])
    finite = np.where(np.isfinite(curves), curves, np.nan)
    with np.errstate(all="ignore"):
        q25, median, q75 = np.nanpercentile(finite, [25, 50, 75], axis=0) \
            if np.isfinite(finite).any() else (finite[0],) * 3
    line, = ax.plot(steps, median, label=f"{label} (median of {curves.shape[0]})")
    if curves.shape[0] > 1:
        ax.fill_between(steps, q25, q75, color=line.get_color(), alpha=0.25, linewidth=0,
                        label="25-75%")
    if log is None:
        log = bool(np.nanmin(finite) > 0) if np.isfinite(finite).any() else False
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("best so far")
    ax.legend(loc="upper right", fontsize="small")
    return ax
