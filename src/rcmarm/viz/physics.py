"""Figures of physics-in-the-loop runs (``simulate(..., plant=...)``): what the plant measured,
and a comparison of runs of the same reach on different plants (kinematic vs MuJoCo)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._optional import require
from ..exceptions import RcmarmError
from .figures import _save, distinct_colors

with require("viz", "plotting", needs="matplotlib"):
    from matplotlib.figure import Figure

if TYPE_CHECKING:
    from ..sim.simulate import SimResult

__all__ = ["plant_figure", "compare_figure", "plot_plant", "plot_compare"]


def plant_figure(result: SimResult) -> Figure:
    """Three panels over time [s]: the tracking error ``|q_des − q|`` of every actuated joint
    [mrad, mm], the RCM drift [mm] (rcmarm's, from the measured q; and the plant's own at
    the shaft line when it reports one) and the port's lateral force on the tissue [N]."""
    ps = result.plant_series
    if "q_des" not in ps:
        raise RcmarmError("this run has no plant series (run it with plant=...)")
    t = result.t
    fig = Figure(figsize=(8.0, 7.5), dpi=120, layout="constrained")
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
    q = ps.get("q_true", result.q)
    err = np.abs(ps["q_des"] - q) * 1e3
    colors = distinct_colors(len(result.joint_names))  # 11+ joints: no repeated colour
    for k, name in enumerate(result.joint_names):
        ax1.plot(t, err[:, k], lw=1, label=name, color=colors[k])
    ax1.set_ylabel("|q_des − q| [mrad, mm]")
    ax1.set_title(f"{result.robot_name}, {result.mode}, plant {result.plant}: {result.status}")
    ax1.legend(ncol=4, fontsize=7)
    ax2.plot(t, result.incision_distance * 1e3, label="rcmarm FK of the measured q")
    if "shaft_distance" in ps:
        ax2.plot(t, ps["shaft_distance"] * 1e3, "--", label=f"{result.plant}: shaft line")
    ax2.set_ylabel("RCM drift [mm]")
    ax2.legend(fontsize=8)
    if "port_force" in ps:
        ax3.plot(t, ps["port_force"], color="#d62728")
    ax3.set_ylabel("port force [N]")
    ax3.set_xlabel("t [s]")
    return fig


def compare_figure(runs: Mapping[str, SimResult], title: str = "") -> Figure:
    """The same reach on several plants (label -> run): the position error of the driven
    frame [mm] and the RCM drift [mm] over time [s], log scales."""
    if not runs:
        raise RcmarmError("compare_figure needs at least one run")
    fig = Figure(figsize=(8.0, 6.0), dpi=120, layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for label, r in runs.items():
        ax1.semilogy(r.t, np.maximum(r.position_error, 1e-7) * 1e3, lw=1.2,
                     label=f"{label}: {r.status}, {r.steps} steps")
        drift = r.plant_series.get("shaft_distance", r.incision_distance)
        ax2.semilogy(r.t, np.maximum(drift, 1e-9) * 1e3, lw=1.2, label=label)
    p_eps = next(iter(runs.values())).params["p_eps"]
    ax1.axhline(p_eps * 1e3, color="0.4", ls=":", lw=1, label="p_eps")
    ax1.set_ylabel("position error [mm]")
    ax1.legend(fontsize=8)
    ax2.set_ylabel("RCM drift [mm] (floor 1e-6 mm)")
    ax2.set_xlabel("t [s]")
    ax2.legend(fontsize=8)
    if title:
        ax1.set_title(title)
    return fig


def plot_plant(result: SimResult, path: str | os.PathLike) -> Path:
    """Write :func:`plant_figure` as a PNG (whole or not at all)."""
    return _save(plant_figure(result), path)


def plot_compare(runs: Mapping[str, SimResult], path: str | os.PathLike,
                 title: str = "") -> Path:
    """Write :func:`compare_figure` as a PNG (whole or not at all)."""
    return _save(compare_figure(runs, title), path)
