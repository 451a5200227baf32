"""Figures of the studies (matplotlib, Agg, no pyplot state): workspace slices through a point
(the RCM by default) and the heat map of the candidate ports. The format follows the file's
extension (PNG, PDF, SVG); each file is rendered in memory and written whole."""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from .._optional import require
from ..exceptions import StudyError
from ..figure_rc import SAVE_RC
from ..sim.log import atomic_write
from .ports import PortStudy
from .workspace import WorkspaceMap

__all__ = ["workspace_figure", "ports_figure"]

_FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}


def _save(fig, path: str | os.PathLike, dpi: int = 150) -> Path:
    p = Path(path)
    fmt = _FORMATS.get(p.suffix.lower())
    if fmt is None:
        raise StudyError(f"a figure is .png, .pdf or .svg, got {p.name!r}")
    p.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    from matplotlib import rc_context

    with rc_context(SAVE_RC):  # TrueType fonts in a PDF, not Type 3
        fig.savefig(buf, format=fmt, dpi=dpi)
    return atomic_write(p, buf.getvalue())


_PLANES = (("x", "y", 2), ("x", "z", 1), ("y", "z", 0))  # shown axes, the axis cut


def workspace_figure(wmap: WorkspaceMap, path: str | os.PathLike,
                     through: ArrayLike | None = None, dpi: int = 150) -> Path:
    """Slices of the map through ``through`` (3,) [m] (default: the RCM point of the map's
    fixed joints, the xy slice at the samples' mean depth) in the xy, xz and yz planes: rows
    samples per voxel (log scale), share of approach directions, best σ_min (when mapped),
    best joint-limit margin. Unreached voxels are blank."""
    with require("viz", "plotting", needs="matplotlib"):
        from matplotlib.colors import LogNorm
        from matplotlib.figure import Figure
    shape = np.asarray(wmap.shape)
    if through is None:
        c = wmap.meta.get("rcm_point")
        through = c if c is not None else wmap.origin + 0.5 * shape * wmap.resolution
        through = np.array(through, dtype=float)
        if wmap.count.any():  # the xy slice at the samples' mean depth (the RCM is above them)
            w = wmap.count.sum(axis=(0, 1)).astype(float)
            zc = wmap.origin[2] + (np.arange(shape[2]) + 0.5) * wmap.resolution
            through[2] = float((w * zc).sum() / w.sum())
    through = np.asarray(through, dtype=float)
    ijk = np.clip(wmap.voxel_of(through)[0], 0, shape - 1)
    rows = [("samples per voxel", wmap.count.astype(float), "viridis", True),
            ("approach directions (share of sphere)", wmap.direction_fraction, "magma", False)]
    if wmap.meta.get("sigma"):
        L = wmap.meta.get("length_scale")
        rows.append((f"best σ_min of [v / L; ω], L = {L:.3g} m" if L else "best σ_min",
                     wmap.sigma_min, "cividis", False))
    rows.append(("best joint-limit margin", wmap.margin, "plasma", False))
    fig = Figure(figsize=(13, 3.6 * len(rows)), layout="constrained")
    axes = fig.subplots(len(rows), 3, squeeze=False)
    lo = wmap.origin
    hi = wmap.origin + shape * wmap.resolution
    names = "xyz"
    for r, (label, arr, cmap, log) in enumerate(rows):
        reached = wmap.count > 0
        vmax = float(arr[reached].max()) if reached.any() else 1.0
        for c, (a, b, cut) in enumerate(_PLANES):
            ax = axes[r, c]
            sl: list[slice | int] = [slice(None)] * 3
            sl[cut] = int(ijk[cut])
            img = np.where(reached[tuple(sl)], arr[tuple(sl)], np.nan)
            ia, ib = names.index(a), names.index(b)
            if ia > ib:
                img = img.T
            norm = LogNorm(vmin=1, vmax=max(vmax, 1.0)) if log else None
            im = ax.imshow(img.T, origin="lower", cmap=cmap, norm=norm,
                           vmin=None if log else 0.0, vmax=None if log else max(vmax, 1e-12),
                           extent=(lo[ia], hi[ia], lo[ib], hi[ib]), interpolation="nearest",
                           aspect="equal")
            ax.plot([through[ia]], [through[ib]], "+", color="red", ms=10, mew=1.5)
            ax.set_xlabel(f"{a} [m]")
            ax.set_ylabel(f"{b} [m]")
            ax.set_title(f"{label}\n{names[cut]} = {through[cut]:.3f} m", fontsize=9)
            fig.colorbar(im, ax=ax, shrink=0.85)
    fig.suptitle(f"workspace of {wmap.meta.get('robot', '?')} ({wmap.meta.get('frame', '?')}): "
                 f"{wmap.n_samples:,} {wmap.meta.get('sampler', '')} samples, "
                 f"{wmap.resolution * 1000:g} mm voxels; + the slices' crossing (the RCM in x, y)")
    return _save(fig, path, dpi)


def ports_figure(study: PortStudy, path: str | os.PathLike,
                 quantities: Sequence[str] = ("coverage", "margin"), dpi: int = 150) -> Path:
    """The candidate ports as heat maps of ``quantities`` (columns of the table: coverage,
    reach, worst_sigma_min, margin, direction_error, ...), one row each, seen from above
    (x, y) and from the side (x, z), with the target region (grey), the inward normals and
    the best port (a star)."""
    with require("viz", "plotting", needs="matplotlib"):
        from matplotlib.figure import Figure
    for q in quantities:
        if q not in study.table:
            raise StudyError(f"unknown port quantity {q!r}; valid: {', '.join(study.table)}")
    P, T = study.ports, study.targets
    best = study.best
    fig = Figure(figsize=(12, 4.8 * len(quantities)), layout="constrained")
    axes = fig.subplots(len(quantities), 2, squeeze=False)
    for row, q in enumerate(quantities):
        v = study.table[q]
        sc = None
        for ax, (a, b) in zip(axes[row], ((0, 1), (0, 2)), strict=True):
            ax.scatter(T[:, a], T[:, b], s=3, c="0.75", label="target points")
            sc = ax.scatter(P[:, a], P[:, b], c=v, s=90, cmap="RdYlGn", edgecolors="k",
                            vmin=min(0.0, float(v.min())), vmax=max(float(v.max()), 1e-12))
            ax.scatter([P[best, a]], [P[best, b]], marker="*", s=420, facecolors="none",
                       edgecolors="blue", linewidths=1.8, label=f"best: port {best}")
            scale = 0.03
            ax.quiver(P[:, a], P[:, b], -study.normals[:, a] * scale,
                      -study.normals[:, b] * scale, angles="xy", scale_units="xy", scale=1,
                      width=0.003, color="0.3")
            ax.set_xlabel("xyz"[a] + " [m]")
            ax.set_ylabel("xyz"[b] + " [m]")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"{q.replace('_', ' ')}: " + ("top view" if b == 1 else "side view")
                         + " (arrows: inward normals)", fontsize=10)
            if b == 2:  # the side view has room below the ports
                ax.legend(loc="lower left", fontsize=8, framealpha=0.8)
        assert sc is not None
        fig.colorbar(sc, ax=axes[row], label=q.replace("_", " "), shrink=0.9)
    fig.suptitle(f"port study of {study.meta.get('robot', '?')}: {len(P)} candidate ports, "
                 f"{len(T)} target points (patient frame)")
    return _save(fig, path, dpi)
