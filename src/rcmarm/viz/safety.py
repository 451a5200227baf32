"""Figures of the safety constraints (issue #12): the distances of a run over time, with
d_safe and the steps where each constraint was active; and a tip path past a fixture.

Both take what a run logged, recomputed from q (:func:`rcmarm.scene.fixture_distances`,
:func:`rcmarm.scene.arm_distances`), and write a PNG whole or not at all.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._optional import require

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["safety_figure", "plot_safety", "plot_run_safety", "sphere_path_figure"]


def safety_figure(t: ArrayLike, margins: Mapping[str, ArrayLike],
                  active: Mapping[str, ArrayLike] | None = None, *,
                  title: str = "safety constraints") -> Figure:
    """One line per constraint: its margin ``d − d_safe`` [mm] over time ``t`` (N,) [s]
    (negative: violated; the zero line is d_safe), with the steps where it was active
    (``active[name]`` (N,) bool) shaded in its colour."""
    with require("viz", "the safety figures"):
        from matplotlib.figure import Figure
    fig = Figure(figsize=(8.0, 3.8), dpi=110, layout="constrained")
    ax = fig.subplots()
    tt = np.asarray(t, dtype=float)
    for k, (name, m) in enumerate(margins.items()):
        mm = 1e3 * np.asarray(m, dtype=float)
        ax.plot(tt, mm, color=f"C{k}", lw=1.6, label=f"{name} (min {mm.min():.3f} mm)")
        a = None if active is None else active.get(name)
        if a is not None and np.any(a):
            ax.fill_between(tt, 0, 1, where=np.asarray(a, dtype=bool), color=f"C{k}", alpha=0.12,
                            transform=ax.get_xaxis_transform(), step="mid",
                            label=f"{name} active")
    ax.axhline(0.0, color="k", lw=1.0, ls="--", label=r"$d_{safe}$")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$d - d_{safe}$ [mm]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title, fontsize=11)
    return fig


def _save(fig: Figure, path: str | os.PathLike) -> Path:
    from .figures import _save as save

    return save(fig, path)


def plot_safety(t: ArrayLike, margins: Mapping[str, ArrayLike], path: str | os.PathLike,
                active: Mapping[str, ArrayLike] | None = None, *,
                title: str = "safety constraints") -> Path:
    """:func:`safety_figure` written to ``path`` (PNG, whole or not at all)."""
    return _save(safety_figure(t, margins, active, title=title), path)


def sphere_path_figure(paths: Mapping[str, NDArray[np.float64]], center: ArrayLike,
                       radius: float, *, title: str = "tip paths") -> Figure:
    """Tip paths (name → (N, 3) [m]) beside a forbidden sphere, in 3D (mm, base frame)."""
    with require("viz", "the safety figures"):
        from matplotlib.figure import Figure
    fig = Figure(figsize=(6.4, 5.4), dpi=110, layout="constrained")
    ax = fig.add_subplot(projection="3d")
    c = 1e3 * np.asarray(center, dtype=float)
    u, v = np.mgrid[0:2 * np.pi:30j, 0:np.pi:16j]
    r = 1e3 * radius
    ax.plot_surface(c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v),
                    c[2] + r * np.cos(v), color="C3", alpha=0.25, linewidth=0)
    allp = [c[None]]
    for k, (name, P) in enumerate(paths.items()):
        Pm = 1e3 * np.asarray(P, dtype=float)
        ax.plot(Pm[:, 0], Pm[:, 1], Pm[:, 2], color=f"C{k}", lw=1.8, label=name)
        ax.scatter(*Pm[-1], color=f"C{k}", s=18)
        allp.append(Pm)
    pts = np.vstack(allp)
    mid, half = pts.mean(axis=0), max(float(np.ptp(pts, axis=0).max()) / 2, r) * 1.1
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title, fontsize=11)
    return fig


def plot_run_safety(result: object, robot: object, controller: object,
                    out_dir: str | os.PathLike) -> Path | None:
    """``<out_dir>/safety.png``: the margins of a single-arm run's safety tasks (recomputed
    from its logged q), or None when the controller has none."""
    from ..control.tasks.fixture import DistanceTask
    from ..scene.run import fixture_distances

    tasks = [t for t in getattr(controller, "tasks", ()) if isinstance(t, DistanceTask)]
    if not tasks:
        return None
    q = result.q  # type: ignore[attr-defined]
    margins = fixture_distances(robot, q, tasks,
                                getattr(controller, "params", None))
    return plot_safety(result.t, margins, Path(out_dir) / "safety.png",  # type: ignore[attr-defined]
                       title="safety tasks: margin to d_safe")
