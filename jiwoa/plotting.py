"""matplotlib figures (Agg backend; files only, nothing shown)."""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jiwoa.uav.scene import band_text, scene_ground, surface_height  # noqa: E402

__all__ = ["convergence_figure", "sweep_figure", "box_figure", "ecdf_figure", "paths_figure", "paths3d_figure",
           "cost_curves_figure", "flight_figure"]


def _grid(n: int):
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes.ravel()


def _floor(arrays) -> float:
    """A log-scale floor for errors: a tenth of the smallest positive error in the panel.

    Errors at or below 0 (the optimum reached exactly, or a value a rounding below the
    tabulated f*) are drawn at the floor instead of stretching the axis to 1e-300.
    """
    values = np.concatenate([np.ravel(np.asarray(a, dtype=np.float64)) for a in arrays])
    positive = values[values > 1e-290]
    return float(positive.min() / 10) if positive.size else 1e-16


def convergence_figure(path: str | Path, panels: Mapping[str, Mapping[str, dict]],
                       title: str = "") -> Path:
    """One panel per problem: median error (f - f*) over trials with the interquartile band.

    Args:
      panels: ``{problem: {arm_label: {"q25": [...], "median": [...], "q75": [...]}}}``.
    Errors <= 0 are drawn at the panel's floor (:func:`_floor`).
    """
    fig, axes = _grid(len(panels))
    for ax, (problem, arms) in zip(axes, panels.items()):
        floor = _floor([q[k] for q in arms.values() for k in ("q25", "median", "q75")])
        for label, q in arms.items():
            steps = np.arange(len(q["median"]))
            lo, med, hi = (np.maximum(np.asarray(q[k], dtype=np.float64), floor)
                           for k in ("q25", "median", "q75"))
            (line,) = ax.plot(steps, med, label=label, lw=1.4)
            ax.fill_between(steps, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
        ax.set_yscale("log")
        ax.set_title(problem)
        ax.set_xlabel("step")
        ax.set_ylabel("error f - f*")
        ax.grid(True, which="major", alpha=0.3)
    axes[0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    return _save_atomic(fig, path)   # (closes the figure)


def sweep_figure(path: str | Path, values: Sequence[float], mean_rank: Sequence[float],
                 xlabel: str) -> Path:
    """Mean rank (over problems) of each swept value; lower is better."""
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(values, mean_rank, marker="o")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("mean rank of median error")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    return _save_atomic(fig, path)   # (closes the figure)


def box_figure(path: str | Path, panels: Mapping[str, Mapping[str, Sequence[float]]],
               title: str = "") -> Path:
    """One panel per problem: box plots of final errors (f - f*) per algorithm, log scale.

    Errors <= 0 are drawn at the panel's floor (:func:`_floor`).
    """
    fig, axes = _grid(len(panels))
    for ax, (problem, arms) in zip(axes, panels.items()):
        labels = list(arms)
        floor = _floor(list(arms.values()))
        data = [np.maximum(np.asarray(arms[k], dtype=np.float64), floor) for k in labels]
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=45, fontsize=7)
        ax.set_yscale("log")
        ax.set_title(problem)
        ax.set_ylabel("final error f - f*")
        ax.grid(True, axis="y", alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    return _save_atomic(fig, path)   # (closes the figure)


def ecdf_figure(path: str | Path, x: Sequence[float],
                panels: Mapping[str, Mapping[str, Sequence[float]]], budget: float,
                title: str = "") -> Path:
    """COCO-style runtime ECDFs: one panel per group of functions, one step line per arm.

    Args:
      x: evaluations / D where every curve is given (increasing, log-scaled axis).
      panels: ``{panel title: {arm label: fractions [len(x)]}}`` (fractions of (run, target)
        pairs reached).
      budget: the budget / D, drawn as a vertical line.
    """
    fig, axes = _grid(len(panels))
    for ax, (name, arms) in zip(axes, panels.items()):
        for label, y in arms.items():
            ax.step(x, y, where="post", label=label, lw=1.3)
        ax.axvline(budget, color="0.5", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.set_xlim(1.0, 2.0 * budget)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("evaluations / D")
        ax.set_ylabel("fraction of (run, target) pairs")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=6, loc="upper left")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save_atomic(fig, path)


# ----------------------------------------------------------------------------------------------
# Path planning (jiwoa plan)


def _save_atomic(fig, path: str | Path) -> Path:
    """Save to a temporary file beside ``path``, then rename: never a half-written figure."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def _ground_grid(scene, n: int):
    """The ground's heights (terrain or elevation model) on an n x n grid over the scene's box:
    (X, Y, Z)."""
    lo = np.asarray(scene.lower, dtype=np.float64)
    hi = np.asarray(scene.upper, dtype=np.float64)
    X, Y = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n))
    Z = np.asarray(surface_height(scene_ground(scene), jnp.asarray(X, scene.lower.dtype),
                                  jnp.asarray(Y, scene.lower.dtype)))
    return X, Y, Z


def _draw_scene_top(ax, scene):
    nd = scene.ndim
    lo = np.asarray(scene.lower, dtype=np.float64)
    hi = np.asarray(scene.upper, dtype=np.float64)
    safety = float(scene.safety_radius)
    if scene_ground(scene) is not None:
        X, Y, Z = _ground_grid(scene, 120)
        cs = ax.contourf(X, Y, Z, levels=14, cmap="terrain", alpha=0.6)
        plt.colorbar(cs, ax=ax, label="ground height")
    for x, y, zb, zt, r in np.asarray(scene.cylinders, dtype=np.float64)[
            np.asarray(scene.cylinder_mask)]:
        ax.add_patch(plt.Circle((x, y), r, color="0.45", alpha=0.8, lw=0))
        ax.add_patch(plt.Circle((x, y), r + safety, fill=False, ls=":", color="0.3", lw=0.6))
    for x, y, z, r in np.asarray(scene.spheres, dtype=np.float64)[np.asarray(scene.sphere_mask)]:
        ax.add_patch(plt.Circle((x, y), r, color="tab:brown", alpha=0.45, lw=0))
    s, g = np.asarray(scene.start, dtype=np.float64), np.asarray(scene.goal, dtype=np.float64)
    ax.plot(*s[:2], "o", color="green", ms=7, label="start", zorder=5)
    ax.plot(*g[:2], "*", color="red", ms=11, label="goal", zorder=5)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    del nd


def paths_figure(path: str | Path, scene, paths: Mapping[str, np.ndarray | None],
                 optimum: np.ndarray | None = None, title: str = "") -> Path:
    """Top view of the scene with each algorithm's best feasible path (``[M, ndim]``, or None
    when it had none) and, in 2-D, the exact shortest path."""
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    _draw_scene_top(ax, scene)
    for label, pts in paths.items():
        if pts is None:
            ax.plot([], [], lw=1.6, label=f"{label} (no feasible path)")
            continue
        pts = np.asarray(pts, dtype=np.float64)
        ax.plot(pts[:, 0], pts[:, 1], lw=1.6, label=label)
    if optimum is not None and len(optimum):
        ax.plot(optimum[:, 0], optimum[:, 1], "k--", lw=1.0, label="shortest (exact)")
    ax.legend(fontsize=7, loc="best")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return _save_atomic(fig, path)


def paths3d_figure(path: str | Path, scene, paths: Mapping[str, np.ndarray | None],
                   title: str = "") -> Path:
    """3-D view: spheres, cylinders, terrain surface and each algorithm's best feasible path."""
    fig = plt.figure(figsize=(8.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    lo = np.asarray(scene.lower, dtype=np.float64)
    hi = np.asarray(scene.upper, dtype=np.float64)
    if scene_ground(scene) is not None:
        X, Y, Z = _ground_grid(scene, 60)
        ax.plot_surface(X, Y, Z, cmap="terrain", alpha=0.5, lw=0)
    u, v = np.mgrid[0:2 * np.pi:16j, 0:np.pi:9j]
    for x, y, z, r in np.asarray(scene.spheres, dtype=np.float64)[np.asarray(scene.sphere_mask)]:
        ax.plot_surface(x + r * np.cos(u) * np.sin(v), y + r * np.sin(u) * np.sin(v),
                        z + r * np.cos(v), color="tab:brown", alpha=0.35, lw=0)
    th = np.linspace(0, 2 * np.pi, 16)
    for x, y, zb, zt, r in np.asarray(scene.cylinders, dtype=np.float64)[
            np.asarray(scene.cylinder_mask)]:
        zb, zt = max(zb, lo[2]), min(zt, hi[2])
        T, Zc = np.meshgrid(th, [zb, zt])
        ax.plot_surface(x + r * np.cos(T), y + r * np.sin(T), Zc, color="0.5", alpha=0.35, lw=0)
    for label, pts in paths.items():
        if pts is None:
            continue
        pts = np.asarray(pts, dtype=np.float64)
        ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], lw=1.8, label=label)
    s, g = np.asarray(scene.start, dtype=np.float64), np.asarray(scene.goal, dtype=np.float64)
    ax.scatter(*s, color="green", s=30)
    ax.scatter(*g, color="red", s=50, marker="*")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel(f"z ({band_text(scene)})")
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return _save_atomic(fig, path)


def cost_curves_figure(path: str | Path, curves: Mapping[str, np.ndarray], title: str = "") -> Path:
    """Median best-so-far path cost per step (interquartile band), log scale."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, c in curves.items():
        c = np.asarray(c, dtype=np.float64)
        q25, med, q75 = np.quantile(c, [0.25, 0.5, 0.75], axis=0)
        steps = np.arange(c.shape[1])
        (line,) = ax.plot(steps, med, lw=1.4, label=label)
        ax.fill_between(steps, q25, q75, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("best path cost (penalties included)")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return _save_atomic(fig, path)


def flight_figure(path: str | Path, scene, planned: np.ndarray, flown: np.ndarray,
                  time: np.ndarray, euler: np.ndarray, rotor_command: np.ndarray,
                  title: str = "") -> Path:
    """Flown vs planned path (top view, and altitude over time), attitude angles and rotor
    commands over time (scene coordinates for the paths; radians shown in degrees)."""
    planned = np.asarray(planned, dtype=np.float64)
    flown = np.asarray(flown, dtype=np.float64)
    time = np.asarray(time, dtype=np.float64)
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    ax = axes[0, 0]
    _draw_scene_top(ax, scene)
    ax.plot(planned[:, 0], planned[:, 1], "k--", lw=1.0, label="reference")
    ax.plot(flown[:, 0], flown[:, 1], lw=1.4, color="tab:blue", label="flown")
    ax.legend(fontsize=7)
    ax = axes[0, 1]
    ax.plot(time, planned[:, 2], "k--", lw=1.0, label="reference altitude")
    ax.plot(time, flown[:, 2], lw=1.2, label="flown altitude")
    err = np.linalg.norm(flown - planned, axis=1)
    ax.plot(time, err, lw=1.0, color="tab:red", label="tracking error (m)")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    ax = axes[1, 0]
    for k, label in enumerate(("roll", "pitch", "yaw")):
        ax.plot(time, np.degrees(np.asarray(euler)[:, k]), lw=1.0, label=label)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("deg")
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    ax = axes[1, 1]
    for k in range(np.asarray(rotor_command).shape[1]):
        ax.plot(time, np.asarray(rotor_command)[:, k], lw=0.8, label=f"rotor {k + 1}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("rotor speed command (rad/s)")
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save_atomic(fig, path)
