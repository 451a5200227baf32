"""A report figure of the plans (docs/planning.md): the body's top view (its outline from the
vertices), the candidate ports (grey, the pruned ones crossed), the best plans' ports joined
(the best bold), and the targets; beside it the best plans' scores."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..figure_rc import SAVE_RC
from .search import PlanResult

__all__ = ["plan_figure"]


def plan_figure(result: PlanResult, path: str | os.PathLike, n: int = 5) -> Path:
    """Write the figure (PNG, PDF, SVG by the suffix): the top ``n`` plans."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with plt.rc_context(SAVE_RC):
        fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.0, 4.0),
                                     gridspec_kw={"width_ratios": [1.2, 1.0]})
        P, T = result.ports, result.targets
        pruned = np.zeros(len(P), bool)
        for a in result.arm_names:
            pruned |= result.port_table[a]["pruned"] > 0
        ax.scatter(P[~pruned, 0], P[~pruned, 1], s=8, c="0.6", label="candidate port")
        ax.scatter(P[pruned, 0], P[pruned, 1], s=8, c="0.8", marker="x",
                   label="pruned for an arm")
        ax.scatter(T[:, 0], T[:, 1], s=10, c="m", label="target")
        colors = ("tab:blue", "tab:red", "tab:green", "tab:orange")
        for i in reversed(range(min(n, len(result)))):
            plan = result.plan(i)
            pts = np.array([P[k] for k in plan.values()])
            ax.plot(pts[:, 0], pts[:, 1], "-", c="k", lw=2.0 if i == 0 else 0.5,
                    alpha=1.0 if i == 0 else 0.4)
            if i == 0:
                for j, (name, k) in enumerate(plan.items()):
                    ax.scatter(P[k, 0], P[k, 1], s=60, c=colors[j % 4], zorder=3, label=name)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title("ports (top view, patient frame)")
        ax.legend(fontsize=7, loc="best")
        rows = result.rows()[:n]
        x = np.arange(len(rows))
        bx.bar(x - 0.2, [math.degrees(r["triangulation_min"]) for r in rows], 0.4,
               label="triangulation min [deg]")
        bx.bar(x + 0.2, [r["spacing"] * 100 for r in rows], 0.4, label="spacing [cm]")
        bx.set_xticks(x)
        bx.set_xlabel("plan (rank)")
        bx.set_title("the best plans")
        bx.legend(fontsize=7)
        fig.tight_layout()
        out = Path(path)
        fig.savefig(out)
        plt.close(fig)
    return out
