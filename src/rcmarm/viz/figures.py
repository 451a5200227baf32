"""Matplotlib figures of an RCM arm and of simulation runs (Agg, no pyplot state).

Figures are created as :class:`matplotlib.figure.Figure` objects (not through pyplot), so
nothing is kept in a global figure list and nothing needs a display. Positions are in the
robot's base frame [m]; poses are 4×4 ``X_base_frame``.
"""

from __future__ import annotations

import io
import math
import os
import weakref
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._optional import require
from ..exceptions import RcmarmError
from ..figure_rc import SAVE_RC as SAVE_RC  # the settings of every figure file
from ..geometry.meshes import link_geometry
from ..sim.log import atomic_write
from .styles import FIGURE_FORMATS as FIGURE_FORMATS
from .styles import STYLES as STYLES

with require("viz", "plotting", needs="matplotlib"):
    from matplotlib import rc_context
    from matplotlib.artist import Artist
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator, MultipleLocator
    from mpl_toolkits.mplot3d import art3d

if TYPE_CHECKING:
    from mpl_toolkits.mplot3d.axes3d import Axes3D

    from ..robot import Robot
    from ..sim.simulate import SimResult

__all__ = ["distinct_colors", "draw_arm", "draw_frame", "figure_home", "home_figure", "plot_run",
           "run_figures", "SAVE_RC", "set_equal_aspect", "instrument_line", "skeleton_segments",
           "auto_view",
           "instrument_axis_distance", "DEFAULT_FRAMES", "FRAME_LABELS", "RUN_FIGURES",
           "FIGURE_FORMATS", "STYLES", "figure_format", "finish_figure", "si_scale",
           "inequality_tasks", "POSITION_FLOOR", "ANGLE_FLOOR", "RESIDUAL_FLOOR"]

#: The four coordinate systems of the design document's Figure 1.
DEFAULT_FRAMES = ("base", "car", "rcm", "eef")
#: Labels of the named frames (any other frame is labelled with its name).
FRAME_LABELS = {"base": "base", "car": r"$p_{car}$", "rcm": "RCM", "eef": "end effector",
                "tip": "tip"}
AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")  # x red, y green, z blue
PATH_COLOR = "#e377c2"
TARGET_COLOR = "#ff7f0e"
RCM_COLOR = "#9400d3"
SKELETON_COLOR = "0.15"
_DEFAULT_RGB = (0.7, 0.7, 0.72)
_DPI = 120

# Draw order (the 3D axes' computed z-order is switched off so that frames and the RCM stay
# visible in front of the meshes instead of being sorted behind them).
_Z_MESH, _Z_SKELETON, _Z_AXIS, _Z_FRAME, _Z_MARK, _Z_TEXT = 1, 2, 3, 4, 5, 6

# Data bounds drawn so far per 3D axes, so that several draw_arm calls share one equal aspect.
_BOUNDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


# ----------------------------------------------------------------------------- geometry helpers
def distinct_colors(n: int) -> list[tuple[float, float, float]]:
    """``n`` distinct RGB colours in [0, 1]: matplotlib's ten (tab10) for up to ten series,
    then tab20's lighter shades, then evenly spaced hues (a figure with more series than
    ten must not draw two of them in one colour, as a repeating 10-colour cycle does)."""
    from matplotlib import colormaps
    from matplotlib.colors import hsv_to_rgb

    def rgb(c) -> tuple[float, float, float]:
        return float(c[0]), float(c[1]), float(c[2])

    tab20 = colormaps["tab20"]
    cols = [rgb(tab20(i)) for i in (*range(0, 20, 2), *range(1, 20, 2))]
    if n <= len(cols):
        return cols[:n]
    return [rgb(hsv_to_rgb((k / n, 0.75, 0.8))) for k in range(n)]


def _frame_index(robot: Robot, key: str | int) -> int | None:
    """Frame index of a DEFAULT_FRAMES key (or of a frame name); None if the robot lacks it."""
    arm = robot.arm
    if key == "base":
        return 0
    if key in ("car", "rcm", "eef", "tip"):
        if arm is None:
            return None
        return {"car": arm.car_frame, "rcm": arm.rcm_frame, "eef": arm.eef_frame,
                "tip": arm.tip_frame}[key]
    return robot.frame_id(key)


def instrument_line(robot: Robot, X: NDArray[np.float64]
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The instrument (insertion) axis as (RCM point (3,) [m], unit direction (3,)), base frame.

    ``X`` are the poses of every frame (n_frames, 4, 4) from ``robot.fk(q)``. The direction is
    the insertion joint's axis (positive: deeper). None for a robot without an arm description.
    """
    arm = robot.arm
    if arm is None:
        return None
    d = X[arm.insertion_frame, :3, :3] @ arm.insertion_axis
    return X[arm.rcm_frame, :3, 3].copy(), d / np.linalg.norm(d)


def _clip_segments(P0: NDArray[np.float64], P1: NDArray[np.float64], lo: NDArray[np.float64],
                   hi: NDArray[np.float64]) -> NDArray[np.float64]:
    """Segments (S, 2, 3) clipped to the box [lo, hi] (Liang–Barsky); empty ones dropped."""
    d = P1 - P0
    t0, t1 = np.zeros(len(P0)), np.ones(len(P0))
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(3):
            for bound, sgn in ((lo[k], -1.0), (hi[k], 1.0)):
                p, q = sgn * d[:, k], sgn * (bound - P0[:, k])
                par = np.abs(p) < 1e-15
                t = q / np.where(par, 1.0, p)
                t1 = np.where(~par & (p > 0), np.minimum(t1, t), t1)
                t0 = np.where(~par & (p < 0), np.maximum(t0, t), t0)
                t1 = np.where(par & (q < 0), -1.0, t1)  # parallel and outside: drop
    keep = t1 >= t0
    return np.stack([P0 + t0[:, None] * d, P0 + t1[:, None] * d], axis=1)[keep]


def _clip_triangles(tris: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
                    max_edge: float, extra: NDArray | None = None):
    """Triangles inside the box [lo, hi]: the ones crossing its faces are split (longest edge
    first) down to ``max_edge`` [m] and the pieces outside dropped. ``extra`` (F, ...) rows
    follow their triangle."""
    extra = np.zeros((len(tris), 0)) if extra is None else extra
    for _ in range(16):
        tmin, tmax = tris.min(axis=1), tris.max(axis=1)
        touch = np.all(tmax >= lo, axis=1) & np.all(tmin <= hi, axis=1)
        tris, extra, tmin, tmax = tris[touch], extra[touch], tmin[touch], tmax[touch]
        inside = np.all(tmin >= lo, axis=1) & np.all(tmax <= hi, axis=1)
        e = np.linalg.norm(tris - np.roll(tris, -1, axis=1), axis=2)  # (F, 3): edge k = v_k v_k+1
        split = ~inside & (e.max(axis=1) > max_edge)
        if not split.any():
            break
        s, k = tris[split], np.argmax(e[split], axis=1)
        i = np.arange(len(s))
        a, b, c = s[i, k], s[i, (k + 1) % 3], s[i, (k + 2) % 3]
        m = 0.5 * (a + b)
        halves = np.concatenate([np.stack([a, m, c], 1), np.stack([m, b, c], 1)])
        tris = np.concatenate([tris[~split], halves])
        extra = np.concatenate([extra[~split], extra[split], extra[split]])
    tmin, tmax = tris.min(axis=1), tris.max(axis=1)
    inside = np.all(tmin >= lo - 1e-9, axis=1) & np.all(tmax <= hi + 1e-9, axis=1)
    return tris[inside], extra[inside]


def _view_light(ax: Axes3D) -> NDArray[np.float64]:
    """A head light: the viewing direction, raised a little (unit vector, base frame)."""
    el, az = math.radians(ax.elev), math.radians(ax.azim)
    v = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    v = v + np.array([0.0, 0.0, 0.6])
    return v / np.linalg.norm(v)


def _shade(tris: NDArray[np.float64], rgb: NDArray[np.float64], light: NDArray[np.float64]
           ) -> NDArray[np.float64]:
    """Lambert shading, two-sided (STL normals are not trusted): RGB (F, 3) in [0, 1]."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    k = 0.45 + 0.55 * np.abs(n @ light)
    return np.clip(rgb * k[:, None], 0.0, 1.0)


def set_equal_aspect(ax: Axes3D, lo: ArrayLike, hi: ArrayLike, margin: float = 0.04) -> None:
    """Set the limits of a 3D axes to the box [lo, hi] [m] (plus ``margin`` of its largest
    side) with equal scale on x, y and z (``set_box_aspect`` from the data ranges)."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    span = float(np.max(hi - lo)) or 0.1
    pad = margin * span
    # Flat directions still get some depth, so that the box aspect stays well defined.
    half = np.maximum((hi - lo) / 2 + pad, 0.12 * span)
    c = (lo + hi) / 2
    ax.set_xlim(c[0] - half[0], c[0] + half[0])
    ax.set_ylim(c[1] - half[1], c[1] + half[1])
    ax.set_zlim(c[2] - half[2], c[2] + half[2])
    ax.set_box_aspect(tuple(half))
    # Fewer ticks on short axes, so that their labels do not run into each other.
    for axis, h in zip((ax.xaxis, ax.yaxis, ax.zaxis), half, strict=True):
        nb = max(3, int(round(7 * h / half.max())))
        axis.set_major_locator(MaxNLocator(nbins=nb, steps=[1, 2, 2.5, 5, 10]))


def _zoom(ax: Axes3D, zoom: float) -> None:
    """Enlarge the 3D box within its axes (matplotlib leaves wide margins around it)."""
    ranges = [abs(b - a) for a, b in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    ax.set_box_aspect(tuple(ranges), zoom=zoom)


def _update_bounds(ax: Axes3D, pts: NDArray[np.float64]) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    old = _BOUNDS.get(ax)
    if old is not None:
        lo, hi = np.minimum(lo, old[0]), np.maximum(hi, old[1])
    _BOUNDS[ax] = (lo, hi)
    set_equal_aspect(ax, lo, hi)


def _style_3d(ax: Axes3D, elev: float, azim: float) -> None:
    ax.view_init(elev=elev, azim=azim)
    ax.computed_zorder = False
    ax.set_xlabel("x [m]", labelpad=7)  # beyond the tick labels, moved out by their pad
    ax.set_ylabel("y [m]", labelpad=7)
    ax.zaxis.set_rotate_label(False)  # reads bottom-up on either side of the box
    ax.set_zlabel("z [m]", rotation=90, labelpad=7)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_pane_color((0.96, 0.96, 0.97, 1.0))
        axis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]))
    ax.tick_params(labelsize=8, pad=4)  # clear of the tick marks (a minus ran into them)


# ----------------------------------------------------------------------------- drawing
def draw_frame(ax: Axes3D, X: ArrayLike, *, scale: float = 0.05, label: str | None = None,
               alpha: float = 1.0, linewidth: float = 2.0, linestyle: str = "-",
               label_offset: ArrayLike | None = None, label_color: str = "black",
               clip: tuple[NDArray, NDArray] | None = None) -> list[Artist]:
    """Draw a coordinate triad: x red, y green, z blue, each ``scale`` [m] long.

    ``X`` is the frame's pose (4, 4) in the base frame; ``label`` is written near its origin
    (``label_offset`` (3,) [m] from it). With ``clip`` (lo, hi), nothing is drawn for a frame
    whose origin lies outside that box. Returns the artists.
    """
    X = np.asarray(X, dtype=float)
    p = X[:3, 3]
    if clip is not None and (np.any(p < clip[0]) or np.any(p > clip[1])):
        return []
    arts: list[Artist] = []
    for k in range(3):
        e = p + scale * X[:3, k]
        (ln,) = ax.plot(*np.stack([p, e], axis=1), color=AXIS_COLORS[k], lw=linewidth,
                        ls=linestyle, alpha=alpha, zorder=_Z_FRAME, solid_capstyle="round")
        arts.append(ln)
    if label:
        off = np.array([0.25, 0.0, 0.25]) * scale if label_offset is None else label_offset
        off = np.asarray(off, dtype=float)
        q = p + off
        # Text grows away from the triad: to the left when the offset points left on screen.
        right = _screen_axes(ax)[0]
        ha = "right" if off @ right < -1e-12 else "left"
        arts.append(ax.text(*q, label, fontsize=9, color=label_color,
                            alpha=1.0 if alpha >= 0.4 else alpha,
                            zorder=_Z_TEXT, ha=ha, va="center",
                            bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none",
                                      alpha=0.7 if alpha >= 0.4 else 0.7 * alpha)))
    return arts


def skeleton_segments(robot: Robot, X: NDArray[np.float64]) -> NDArray[np.float64]:
    """Segments (S, 2, 3) [m] from every frame's parent origin to its origin, base frame, for
    the poses ``X`` (n_frames, 4, 4) of ``robot.fk``; zero-length ones left out."""
    par = robot.frame_parents
    child = np.flatnonzero(par >= 0)
    P0, P1 = X[par[child], :3, 3], X[child, :3, 3]
    keep = np.linalg.norm(P1 - P0, axis=1) > 1e-9
    return np.stack([P0[keep], P1[keep]], axis=1)


def _world_triangles(robot: Robot, X: NDArray[np.float64]):
    """World triangles (F, 3, 3) of every link and their RGBA (F, 4)."""
    geom = link_geometry(robot)
    tris, cols = [], []
    visuals = {robot.frame_id(lk.name): lk.visuals for lk in robot.urdf.links}
    for f, t in geom.items():
        tris.append(t @ X[f, :3, :3].T + X[f, :3, 3])
        rgba = next((v.rgba for v in visuals.get(f, ()) if v.rgba is not None), None)
        rgba = (*_DEFAULT_RGB, 1.0) if rgba is None else rgba
        cols.append(np.broadcast_to(np.asarray(rgba, dtype=float), (len(t), 4)))
    if not tris:
        return np.zeros((0, 3, 3)), np.zeros((0, 4))
    return np.concatenate(tris), np.concatenate(cols)


def draw_arm(ax: Axes3D, robot: Robot, q: ArrayLike, *, meshes: bool = True,
             skeleton: bool = True, frames: Sequence[str | int] = DEFAULT_FRAMES,
             frame_scale: float = 0.05, alpha: float = 1.0, labels: bool = True,
             instrument_axis: bool = True, rcm: bool = True,
             label_offsets: Mapping[str, ArrayLike] | None = None,
             clip: tuple[ArrayLike, ArrayLike] | None = None, autoscale: bool = True
             ) -> dict[str, list[Artist]]:
    """Draw the robot at configuration ``q`` (n,) [rad or m] on a 3D axes, base frame [m].

    Draws the link meshes (one shaded :class:`Poly3DCollection`, colours from the URDF
    ``rgba``), the skeleton (a line from every frame's parent origin to its origin, dots at the
    joints), coordinate triads of ``frames`` (x red, y green, z blue; keys ``base``, ``car``
    (p_car), ``rcm``, ``eef``, ``tip`` or frame names), the RCM point and the instrument axis
    (dashed, through the RCM). ``alpha`` fades everything (e.g. 0.3 for a start pose).

    ``clip`` (lo (3,), hi (3,)) [m] draws only what lies in that box (meshes are split at its
    faces) and sets the axes to it: a close-up. Otherwise, with ``autoscale``, the axes limits
    grow to everything drawn on this axes so far, with equal scale on x, y and z.

    Returns the artists by kind: ``meshes``, ``skeleton``, ``instrument``, ``rcm``, ``frames``.
    """
    q = robot.check_q(q)
    X = robot.fk(q)  # (n_frames, 4, 4)
    ax.computed_zorder = False
    box = None if clip is None else (np.asarray(clip[0], float), np.asarray(clip[1], float))
    arts: dict[str, list[Artist]] = {"meshes": [], "skeleton": [], "instrument": [], "rcm": [],
                                     "frames": []}
    pts = [X[:, :3, 3]]

    if meshes:
        tris, rgba = _world_triangles(robot, X)
        if box is not None and len(tris):
            max_edge = float(np.max(box[1] - box[0])) / 25
            tris, rgba = _clip_triangles(tris, box[0], box[1], max_edge, rgba)
        if len(tris):
            face = np.column_stack([_shade(tris, rgba[:, :3], _view_light(ax)),
                                    rgba[:, 3] * alpha])
            # Edges in the face colour hide the hairline seams between triangles; not when
            # transparent, where the overlap would show as darker lines.
            pc = art3d.Poly3DCollection(tris, facecolors=face,
                                        edgecolors=face if alpha >= 1 else "none",
                                        linewidths=0.25 if alpha >= 1 else 0.0, zorder=_Z_MESH)
            ax.add_collection3d(pc)
            arts["meshes"].append(pc)
            pts.append(tris.reshape(-1, 3))

    if skeleton:
        segs = skeleton_segments(robot, X)
        if box is not None:
            segs = _clip_segments(segs[:, 0], segs[:, 1], *box)
        if len(segs):
            # Thicker when there are no meshes: the skeleton is then the drawing.
            lw = 1.4 if arts["meshes"] else 2.4
            lc = art3d.Line3DCollection(segs, colors=SKELETON_COLOR, linewidths=lw,
                                        alpha=0.9 * alpha, zorder=_Z_SKELETON)
            ax.add_collection3d(lc)
            arts["skeleton"].append(lc)
        joints = X[robot.moving_frames, :3, 3]
        if box is not None:
            joints = joints[np.all((joints >= box[0]) & (joints <= box[1]), axis=1)]
        if len(joints):
            arts["skeleton"].append(ax.scatter(*joints.T, s=10, color=SKELETON_COLOR,
                                               alpha=alpha, depthshade=False,
                                               zorder=_Z_SKELETON))

    line = instrument_line(robot, X)
    if line is not None and robot.arm is not None and instrument_axis:
        p_rcm, d = line
        ins = robot.arm.insertion_frame
        s = [float((X[f, :3, 3] - p_rcm) @ d) for f in (ins, robot.arm.eef_frame)]
        # From above the instrument adaptor to past the end effector, through the RCM.
        s0, s1 = min(*s, 0.0) - 0.6 * frame_scale, max(*s, 0.0) + 1.2 * frame_scale
        seg = np.array([[p_rcm + s0 * d, p_rcm + s1 * d]])
        if box is not None:
            seg = _clip_segments(seg[:, 0], seg[:, 1], *box)
        if len(seg):
            (ln,) = ax.plot(*seg[0].T, color=RCM_COLOR, ls=(0, (5, 3)), lw=1.2, alpha=alpha,
                            zorder=_Z_AXIS)
            arts["instrument"].append(ln)
    if line is not None and rcm:
        p_rcm = line[0]
        if box is None or (np.all(p_rcm >= box[0]) and np.all(p_rcm <= box[1])):
            arts["rcm"].append(ax.scatter(*p_rcm, s=70, facecolors="none",
                                          edgecolors=RCM_COLOR, linewidths=2.0, alpha=alpha,
                                          depthshade=False, zorder=_Z_MARK))

    offsets = label_offsets or {}
    for key in frames:
        f = _frame_index(robot, key)
        if f is None:
            continue
        name = FRAME_LABELS.get(key, robot.frame_names[f]) if isinstance(key, str) else \
            robot.frame_names[f]
        arts["frames"] += draw_frame(ax, X[f], scale=frame_scale, alpha=alpha,
                                     label=name if labels else None,
                                     label_offset=offsets.get(key) if isinstance(key, str)
                                     else None, clip=box)
        pts.append(X[f, :3, 3] + frame_scale * X[f, :3, :3].T)

    if box is not None:
        set_equal_aspect(ax, box[0], box[1], margin=0.0)
    elif autoscale:
        _update_bounds(ax, np.concatenate(pts))
    return arts


def _legend_handles(target: bool = False, path: bool = False, start: bool = False,
                    driven: str | None = None) -> list[Line2D]:
    h = [Line2D([], [], color=c, lw=2, label=f"{a} axis")
         for a, c in zip("xyz", AXIS_COLORS, strict=True)]
    h += [Line2D([], [], color=SKELETON_COLOR, lw=1.4, marker="o", ms=3, label="skeleton"),
          Line2D([], [], color=RCM_COLOR, ls=(0, (5, 3)), lw=1.2, label="instrument axis"),
          Line2D([], [], ls="none", marker="o", ms=8, mfc="none", mec=RCM_COLOR, mew=2,
                 label="RCM")]
    if path:
        h.append(Line2D([], [], color=PATH_COLOR, lw=2.2, label="end-effector path"))
    if driven:
        h.append(Line2D([], [], color=PATH_COLOR, lw=1.6, ls=":", label=driven))
    if target:
        h.append(Line2D([], [], color=TARGET_COLOR, lw=3, alpha=0.6, label="target frame"))
    if start:
        h.append(Line2D([], [], color="0.6", lw=6, alpha=0.4, label="start pose"))
    return h


#: The smallest font a styled figure keeps [pt].
_MIN_FONT = 6.5


def figure_format(path: str | os.PathLike) -> str:
    """The format of a figure file from its suffix (``png``, ``pdf``, ``svg``), or
    RcmarmError naming the valid ones."""
    suffix = Path(path).suffix.lower()
    fmt = FIGURE_FORMATS.get(suffix)
    if fmt is None:
        raise RcmarmError(f"{path}: unknown figure format {suffix or '(no suffix)'!r}; valid: "
                          f"{', '.join(FIGURE_FORMATS)}")
    return fmt


def _mark_title(fig: Figure, artist: Artist) -> None:
    """Note a figure's title (a suptitle, an axes title that names the figure), which
    ``title=False`` removes."""
    fig.__dict__.setdefault("_rcmarm_titles", []).append(artist)


def _suptitle(fig: Figure, text: str, **kw) -> None:
    _mark_title(fig, fig.suptitle(text, **kw))


def _axes_title(fig: Figure, ax, text: str, **kw) -> None:
    _mark_title(fig, ax.set_title(text, **kw))


def finish_figure(fig: Figure, *, title: bool = True, style: str = "screen") -> Figure:
    """Apply the paper options to a figure of this module: ``title=False`` removes its title
    (a paper's caption says it); ``style`` (:data:`STYLES`) resizes it to a column or page
    width, keeping its aspect, with every font scaled alike (none below 6.5 pt). The 3-D
    figures (home, arm_3d) and the joints grid take at least a page's width (7.16 in): at a
    column's width their panels would be unreadable."""
    if style not in STYLES:
        raise RcmarmError(f"unknown figure style {style!r}; valid: {', '.join(STYLES)}")
    if not title:
        for a in fig.__dict__.get("_rcmarm_titles", []):
            a.set_visible(False)
    width = STYLES[style]
    if width is not None and fig.__dict__.get("_rcmarm_wide"):
        width = max(width, STYLES["page"] or 0.0)  # 3-D and multi-panel: a page's width
    if width is not None:
        from matplotlib.text import Text

        w, h = fig.get_size_inches()
        k = width / w
        fig.set_size_inches(width, h * k)
        texts = fig.findobj(Text)
        for t in texts:
            t.set_fontsize(max(_MIN_FONT, t.get_fontsize() * k))
        for ax in fig.axes:
            ax.tick_params(labelsize=max(_MIN_FONT, 9 * k), length=3)
            if hasattr(ax, "zaxis"):
                # The 3-D tick labels sit nearer their tick marks at a larger font for the
                # size: the minus of "−0.25" ran into the mark and read "0.25".
                ax.tick_params(pad=4)
            for ln in ax.get_lines():
                ln.set_linewidth(max(0.6, ln.get_linewidth() * k ** 0.5))
        fig.set_dpi(300 if fig.dpi < 300 else fig.dpi)
        relayout = fig.__dict__.get("_rcmarm_relayout")
        if relayout is not None:
            relayout(fig)
        _declutter(fig)
    return fig


def _renderer(fig: Figure):
    """A renderer of the figure after a draw: the text extents are then final."""
    fig.draw_without_rendering()
    return getattr(fig, "_get_renderer")()  # noqa: B009 (private: the renderer just used)


def _drawn_ticklabels(axis) -> list:
    """The tick labels an axis drew in the last draw (its major ticks in its view, labelled;
    read without updating the ticks, which would move the 3-D ones)."""
    locs = axis.get_majorticklocs()
    lo, hi = sorted(axis.get_view_interval())
    eps = 1e-9 * max(abs(hi - lo), 1e-300)
    return [t.label1 for t, v in zip(axis.majorTicks, locs, strict=False)
            if lo - eps <= v <= hi + eps and t.label1.get_visible()
            and t.label1.get_text().strip()]


def _crowded(labels: list, renderer) -> bool:
    boxes = [lb.get_window_extent(renderer) for lb in labels]
    return any(boxes[i].overlaps(boxes[j]) for i in range(len(boxes))
               for j in range(i + 1, len(boxes)))


def _declutter(fig: Figure, rounds: int = 6) -> None:
    """Move the 3-D axes clear of a legend below them, then thin the ticks of every axis
    whose tick labels run into each other (a styled figure's fonts are larger for its size
    than on the screen)."""
    renderer = _renderer(fig)
    moved = False
    for lg in (lg for lg in fig.legends if lg.get_visible()):
        lb = lg.get_window_extent(renderer)
        for ax in fig.axes:
            if not hasattr(ax, "zaxis"):
                continue
            tb = ax.get_tightbbox(renderer)
            if tb is None or not tb.overlaps(lb) or lb.y1 >= tb.y1:
                continue
            # The legend is below: raise the axes' bottom above it, keeping their top.
            pos = ax.get_position()
            dy = (lb.y1 - tb.y0) / fig.bbox.height + 0.01
            ax.set_position((pos.x0, pos.y0 + dy, pos.width, max(pos.height - dy, 0.2)))
            moved = True
    if moved:
        renderer = _renderer(fig)
    for _ in range(rounds):
        changed = False
        for ax in fig.axes:
            axes = [ax.xaxis, ax.yaxis] + ([ax.zaxis] if hasattr(ax, "zaxis") else [])
            for axis in axes:
                loc = axis.get_major_locator()
                labels = _drawn_ticklabels(axis)
                if not isinstance(loc, MaxNLocator | MultipleLocator) or len(labels) < 2 \
                        or not _crowded(labels, renderer):
                    continue
                # Fewer intervals than shown now (nbins is an upper bound); below two, every
                # other tick (MaxNLocator keeps two ticks in view however short the axis).
                nbins = getattr(loc, "_nbins", 9)
                nbins = min(nbins if isinstance(nbins, int) else 9, len(labels) - 1)
                if isinstance(loc, MaxNLocator) and nbins > 2:
                    axis.set_major_locator(MaxNLocator(nbins=nbins - 1,
                                                       steps=[1, 2, 2.5, 5, 10]))
                else:
                    locs = axis.get_majorticklocs()
                    axis.set_major_locator(MultipleLocator(2 * float(np.min(np.diff(locs)))))
                changed = True
        if not changed:
            break
        renderer = _renderer(fig)


def _save(fig: Figure, path: str | os.PathLike, dpi: float | None = None) -> Path:
    """Render in memory in the format of the file's suffix (PNG, PDF, SVG), then write the
    file whole (atomic_write)."""
    p = Path(path)
    fmt = figure_format(p)
    if dpi is not None and not (math.isfinite(dpi) and 10 <= dpi <= 2400):
        raise RcmarmError(f"dpi must be a number in [10, 2400], got {dpi}")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RcmarmError(f"cannot create folder {p.parent}: {e}") from None
    buf = io.BytesIO()
    meta = {"Creator": "rcmarm"} if fmt in ("pdf", "svg") else None
    with rc_context(SAVE_RC):
        fig.savefig(buf, format=fmt, dpi=dpi or fig.dpi, metadata=meta)
    return atomic_write(p, buf.getvalue())


def home_figure(robot: Robot, q: ArrayLike | None = None, *, title: str | None = None,
                size_px: tuple[int, int] = (1000, 800), dpi: float = _DPI,
                view: tuple[float, float] | None = None) -> Figure:
    """The Figure of :func:`figure_home` (not saved); ``view`` (elev, azim) [deg]."""
    q = robot.home if q is None else robot.check_q(q)
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    fig.__dict__["_rcmarm_wide"] = True
    ax = fig.add_axes((0.0, 0.03, 0.80, 0.89), projection="3d")
    _style_3d(ax, *(view or auto_view(robot, q)))
    scale = _frame_scale(robot, q)
    draw_arm(ax, robot, q, frame_scale=scale, label_offsets=_label_offsets(ax, scale))
    _annotate_parts(ax, robot, q, scale)
    _suptitle(fig, title or f"{robot.name}: home configuration", fontsize=13, y=0.975)
    _mark_title(fig, fig.text(0.5, 0.925, "coordinate systems: base, $p_{car}$ (spherical-arm "
                              "roll joint), RCM, end effector", ha="center", fontsize=10,
                              color="0.25"))
    fig.legend(handles=_legend_handles(), loc="center right", fontsize=9, frameon=False,
               bbox_to_anchor=(0.995, 0.5))
    return fig


def _annotate_parts(ax: Axes3D, robot: Robot, q: NDArray[np.float64], scale: float) -> None:
    """Name the arm's parts beside them: Cartesian stages, spherical arm, instrument."""
    arm = robot.arm
    if arm is None:
        return
    X = robot.fk(q)
    names = robot.actuated_joint_names

    def origin(joint: int) -> NDArray[np.float64]:
        return X[robot.joint_frame(names[joint]), :3, 3]

    right, up = _screen_axes(ax)
    p_rcm = X[arm.rcm_frame, :3, 3]
    parts = []
    if arm.cartesian:
        pts = np.array([origin(j) for j in arm.cartesian])
        parts.append(("Cartesian stages", pts.mean(axis=0), (-3.0, 0.0)))
    # The spherical arm: the moving links after the roll joint, before the insertion joint
    # (on the PSM, its parallelogram links are side branches of the tree).
    ins, moving = arm.insertion_frame, set(robot.moving_frames.tolist())
    links = [f for f in range(robot.n_frames) if f != arm.car_frame and f in moving
             and arm.car_frame in robot.frame_chain(f) and ins not in robot.frame_chain(f)]
    line = instrument_line(robot, X)
    if links and line is not None:
        _, d = line
        a, b = X[robot.frame_parents[links], :3, 3], X[links, :3, 3]
        r = b - p_rcm
        # The longest of them that lies off the instrument axis.
        off = np.linalg.norm(r - np.outer(r @ d, d), axis=1) > 0.1 * scale
        length = np.where(off, np.linalg.norm(b - a, axis=1), -1.0)
        k = int(np.argmax(length))
        parts.append(("spherical arm", 0.5 * (a[k] + b[k]), (0.6, 2.0)))
    parts.append(("instrument", p_rcm + 0.4 * (origin(arm.insertion) - p_rcm), (-1.5, 0.0)))
    for text, p, (sx, sy) in parts:
        # Off by a few triad lengths (screen right sx, up sy), beyond the links, with a leader.
        q_txt = p + scale * (sx * right + sy * up)
        ax.plot(*np.stack([p, q_txt], axis=1), color="0.45", lw=0.8, zorder=_Z_TEXT)
        ax.text(*q_txt, " " + text + " ", fontsize=9, style="italic", color="0.25",
                zorder=_Z_TEXT, ha="left" if sx >= 0 else "right",
                va="bottom" if sy > 0 else "center")


def figure_home(robot: Robot, path: str | os.PathLike, q: ArrayLike | None = None, *,
                title: str | bool | None = None, size_px: tuple[int, int] = (1000, 800),
                dpi: float | None = None, style: str = "screen") -> Path:
    """Write the design document's Figure 1: the arm at home with its coordinate systems.

    The arm at ``q`` (default ``robot.home``) with the triads of the base, p_car (roll joint
    origin), RCM and end-effector frames, the RCM point and the instrument axis; axes in m.
    The format follows the suffix of ``path``: ``.png`` (``size_px`` pixels, laid out at
    ``dpi``, 120 by default), ``.pdf`` or ``.svg`` (vector). ``title``: a text, None for the
    default, False for none. ``style``: ``screen``, ``column`` or ``page``
    (:func:`finish_figure`). Returns the path.
    """
    figure_format(path)  # a bad suffix fails before the figure is drawn
    fig = home_figure(robot, q, title=title if isinstance(title, str) else None,
                      size_px=size_px, dpi=_DPI if dpi is None else dpi)
    finish_figure(fig, title=title is not False, style=style)
    return _save(fig, path, dpi)


def _frame_scale(robot: Robot, q: NDArray[np.float64]) -> float:
    """Triad length: ~6 % of the robot's extent, so triads read at any robot size."""
    X = robot.fk(q)
    pts = X[:, :3, 3]
    geom = link_geometry(robot)
    if geom:
        pts = np.concatenate([pts, *(t.reshape(-1, 3) @ X[f, :3, :3].T + X[f, :3, 3]
                                     for f, t in geom.items())])
    ext = float(np.max(pts.max(axis=0) - pts.min(axis=0))) or 0.5
    return round(0.06 * ext, 3)


def _screen_axes(ax: Axes3D) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Base-frame unit vectors that point right and up on the screen for the axes' view."""
    el, az = math.radians(ax.elev), math.radians(ax.azim)
    right = np.array([-math.sin(az), math.cos(az), 0.0])
    up = np.array([-math.cos(az) * math.sin(el), -math.sin(az) * math.sin(el), math.cos(el)])
    return right, up


def _label_offsets(ax: Axes3D, scale: float) -> dict[str, NDArray[np.float64]]:
    """Label offsets [m] of the DEFAULT_FRAMES labels: on different sides of their triads (on
    the dVRK PSM, base, p_car and RCM share one point) and beside the Arm V1.0 links."""
    r, u = _screen_axes(ax)
    rel = {"base": (-0.3, 0.6), "car": (-0.6, -0.1), "rcm": (0.6, 0.35), "eef": (-0.8, -0.3)}
    return {k: scale * (a * r + b * u) for k, (a, b) in rel.items()}


def auto_view(robot: Robot, q: ArrayLike, offset: float = 28.0, elev: float = 16.0
              ) -> tuple[float, float]:
    """A view (elev, azim) [deg] that looks at the arm's main plane ``offset`` degrees off its
    normal, so that the links spread on screen (the Arm V1.0 lies in base x–z, the PSM in y–z).
    """
    P = robot.fk(q)[:, :3, 3]
    P = P - P.mean(axis=0)
    n = np.linalg.svd(P, full_matrices=False)[2][-1]  # normal of the best-fit plane
    if abs(n[2]) > 0.9 or not np.all(np.isfinite(n)):
        return elev, -62.0
    if n[1] > 1e-6 or (abs(n[1]) <= 1e-6 and n[0] < 0):
        n = -n  # one side of the plane, so that the choice is reproducible
    return elev, math.degrees(math.atan2(n[1], n[0])) + offset


# ----------------------------------------------------------------------------- run figures
def _check_result(result: SimResult, robot: Robot) -> None:
    if result.q.ndim != 2 or result.q.shape[1] != robot.n or len(result.t) == 0:
        raise RcmarmError(f"the result has q of shape {result.q.shape}; expected (N, {robot.n}) "
                          f"for {robot.name!r}")


def _targets(result: SimResult) -> NDArray[np.float64]:
    """The distinct target poses of a run (K, 4, 4), in order (one per waypoint)."""
    if result.target_kind == "trajectory":
        return result.target[-1:]
    keep = np.r_[True, np.diff(result.waypoint) != 0]
    return result.target[keep]


def _closeup_box(robot: Robot, result: SimResult) -> tuple[NDArray, NDArray]:
    """A cube around the instrument near the RCM: the RCM, the end-effector and target paths."""
    # Part of the instrument above the RCM too, so that the pivoting at the RCM shows.
    above = [result.rcm[i] + 0.4 * (result.rcm[i] - result.eef[i, :3, 3]) for i in (0, -1)]
    P = np.concatenate([result.eef[:, :3, 3], result.frame_pose[:, :3, 3],
                        result.target[:, :3, 3], result.rcm, np.array(above)])
    lo, hi = P.min(axis=0), P.max(axis=0)
    half = max(float(np.max(hi - lo)) / 2 * 1.15, 0.04)
    c = (lo + hi) / 2
    return c - half, c + half


def _arm_3d_figure(result: SimResult, robot: Robot, size_px=(1400, 720), dpi=_DPI,
                   view: tuple[float, float] | None = None) -> Figure:
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    fig.__dict__["_rcmarm_wide"] = True
    q0, q1 = result.q[0], result.q[-1]
    scale = _frame_scale(robot, q1)
    p_eef = result.eef[:, :3, 3]
    p_drv = result.frame_pose[:, :3, 3]
    drives_eef = np.allclose(p_eef, p_drv)
    # The Cartesian modes drive the RCM frame: name its path so.
    driven = None if drives_eef else (
        "RCM path" if np.allclose(p_drv, result.rcm) else "driven-frame path")
    targets = _targets(result)
    box = _closeup_box(robot, result)
    close_scale = round(float(np.max(box[1] - box[0])) * 0.12, 4)

    # The legend takes the bottom 13 % (two rows), below the axes' labels.
    axes: list[Axes3D] = [fig.add_axes((0.0, 0.14, 0.5, 0.75), projection="3d"),
            fig.add_axes((0.48, 0.14, 0.48, 0.75), projection="3d")]
    view = view or auto_view(robot, q1)
    for i, ax in enumerate(axes):
        _style_3d(ax, *view)
        clip = None if i == 0 else box
        sc = scale if i == 0 else close_scale
        draw_arm(ax, robot, q0, alpha=0.28, frames=(), clip=clip, frame_scale=sc)
        offs = _label_offsets(ax, sc)
        frames = DEFAULT_FRAMES if i == 0 else ("rcm", "eef")
        draw_arm(ax, robot, q1, frames=frames, clip=clip, frame_scale=sc, label_offsets=offs)
        (ln,) = ax.plot(*p_eef.T, color=PATH_COLOR, lw=2.2, zorder=_Z_MARK)
        ln.set_label("end-effector path")
        ax.scatter(*p_eef[0], s=25, color=PATH_COLOR, depthshade=False, zorder=_Z_MARK)
        if not drives_eef:
            (ln2,) = ax.plot(*p_drv.T, color=PATH_COLOR, lw=1.6, ls=":", zorder=_Z_MARK)
            ln2.set_label(driven)
        if result.target_kind == "trajectory":
            ax.plot(*result.target[:, :3, 3].T, color=TARGET_COLOR, lw=1.2, ls="--",
                    zorder=_Z_MARK, label="target path")
        right, up = _screen_axes(ax)
        for k, T in enumerate(targets):
            lbl = "target" if len(targets) == 1 else f"target {k + 1}"
            draw_frame(ax, T, scale=sc * 1.5, linewidth=4.5, alpha=0.45, label=lbl,
                       label_offset=sc * (0.6 * right - 1.2 * up), label_color=TARGET_COLOR)
    _zoom(axes[1], 1.08)
    fig.text(0.25, 0.89, "whole arm: start (faded) and end", ha="center", fontsize=10)
    fig.text(0.75, 0.89, "close-up: instrument about the RCM", ha="center", fontsize=10)
    status = f"{result.status}" + (f" ({result.reason})" if result.status != "converged" else "")
    pe, pu = _si(result.final_position_error, "m")
    oe = result.final_orientation_error
    oe = 0.0 if oe < ANGLE_FLOOR else math.degrees(oe)
    _suptitle(fig, f"{robot.name}, {result.mode} mode: {status} after {result.t[-1]:.3f} s; "
                   f"final error {pe:.3g} {pu}, "
                   f"{oe:.3g}°", fontsize=11, y=0.97)
    handles = _legend_handles(target=True, path=True, start=True, driven=driven)
    fig.legend(handles=handles, loc="lower center", ncol=math.ceil(len(handles) / 2),
               fontsize=9, frameon=False, bbox_to_anchor=(0.5, 0.005), handlelength=1.6,
               columnspacing=1.2)
    return fig


#: Values below these are rounding, not signal, and are plotted as zero (the noise floors):
#: 1 nm, 1e-9 rad (2e-7 deg), 1e-15 for task residuals (in their own units).
POSITION_FLOOR, ANGLE_FLOOR, RESIDUAL_FLOOR = 1e-9, 1e-9, 1e-15

_SI_PREFIXES = ((1.0, 1.0, ""), (1e-3, 1e3, "m"), (1e-6, 1e6, "µ"), (1e-9, 1e9, "n"))


def si_scale(top: float, unit: str = "m") -> tuple[float, str]:
    """The factor and unit to plot values whose largest magnitude is ``top`` [unit]: the
    largest of m, mm, µm, nm in which ``top`` is at least 1 (so µm values read in µm)."""
    for least, k, pre in _SI_PREFIXES:
        if abs(top) >= least:
            return k, pre + unit
    return 1e9, "n" + unit


def _si(value: float, unit: str = "m") -> tuple[float, str]:
    """A value in the unit :func:`si_scale` picks for it."""
    k, u = si_scale(value, unit)
    return value * k, u


#: A note on a plot stays legible over the curves at the noise floor.
_NOTE_BOX = {"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.75}


def _floored(ax, y: NDArray[np.float64], floor: float, unit: str, log: bool = True
             ) -> NDArray[np.float64]:
    """Plot values: on a log axis, values below the noise floor sit at the floor (the axis
    starts there, noted in a corner); a series entirely below it is zero on a linear axis."""
    y = np.asarray(y, dtype=float)
    if not np.any(y > floor):
        ax.set_ylim(-0.05, 1.0)
        ax.text(0.01, 0.95, f"zero to rounding (below {floor:g} {unit})", fontsize=8,
                color="0.35", transform=ax.transAxes, va="top")
        return np.zeros_like(y)
    if log:
        ax.set_yscale("log")
        if np.any(y < floor):
            ax.text(0.01, 0.03, f"values below {floor:g} {unit} shown at {floor:g}",
                    fontsize=8, color="0.35", transform=ax.transAxes, bbox=_NOTE_BOX)
        return np.maximum(y, floor)
    return np.where(y < floor, 0.0, y)


def _errors_figure(result: SimResult) -> Figure:
    fig = Figure(figsize=(8.0, 5.6), dpi=_DPI, layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    p_eps, th_eps = result.params.get("p_eps"), result.params.get("theta_eps")
    k, pu = si_scale(max(float(np.nanmax(result.position_error)), p_eps or 0.0), "m")
    pe = _floored(ax1, result.position_error, POSITION_FLOOR, "m") * k
    oe = np.degrees(_floored(ax2, result.orientation_error, ANGLE_FLOOR, "rad"))
    ax1.plot(result.t, pe, color="C0", lw=1.6, label="position error |p_e|")
    ax2.plot(result.t, oe, color="C1", lw=1.6, label=r"orientation error $\theta_e$")
    # The tolerances (dashed) when the controller has them (resolved rates always does),
    # and when the axis shows values near them (not a zero series).
    if p_eps is not None and ax1.get_yscale() == "log":
        ax1.axhline(p_eps * k, color="k", ls="--", lw=1.0,
                    label=f"$p_{{eps}}$ = {p_eps * k:g} {pu}")
    if th_eps is not None and ax2.get_yscale() == "log":
        ax2.axhline(math.degrees(th_eps), color="k", ls="--", lw=1.0,
                    label=rf"$\theta_{{eps}}$ = {math.degrees(th_eps):.3g}°")
    ax1.set_ylabel(f"position error [{pu}]")
    ax2.set_ylabel("orientation error [deg]")
    ax2.set_xlabel("time [s]")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best", fontsize=9)
    _axes_title(fig, ax1, f"{result.robot_name}, {result.mode} mode: errors of the driven "
                          f"frame ({result.status})", fontsize=11)
    return fig


def _joint_groups(robot: Robot) -> list[tuple[str, list[int]]]:
    """The actuated joints by arm part (Cartesian stages, RCM arm, wrist, gripper and held),
    in q order within each; a model without an arm description: one group."""
    arm = robot.arm
    if arm is None:
        return [("joints", list(range(robot.n)))]
    groups = [("Cartesian stages", list(arm.cartesian)),
              ("RCM arm", [arm.roll, arm.pitch, arm.insertion, arm.instrument_roll]),
              ("wrist", list(arm.wrist)), ("gripper and held", [*arm.gripper, *arm.held])]
    seen = {j for _, js in groups for j in js}
    groups.append(("other", [j for j in range(robot.n) if j not in seen]))
    return [(name, js) for name, js in groups if js]


def _joints_figure(result: SimResult, robot: Robot) -> Figure:
    groups = _joint_groups(robot)
    ncols = min(5, max(len(js) for _, js in groups))
    rows = [(name if i == 0 else "", js[i:i + ncols]) for name, js in groups
            for i in range(0, len(js), ncols)]
    nrows = len(rows)
    w, h = 3.4 * ncols + 0.9, 3.1 * nrows + 0.8
    fig = Figure(figsize=(w, h), dpi=100)
    fig.__dict__["_rcmarm_wide"] = True
    # A fixed grid (in inches), not constrained layout: that took ~1 s for 22 axes.
    gs = fig.add_gridspec(nrows, ncols, left=1.25 / w, right=1 - 0.15 / w, bottom=0.55 / h,
                          top=1 - 0.8 / h, wspace=0.42, hspace=0.45)
    t = result.t
    moving = _mode_joints(result, robot)
    cells: dict[str, list] = {}
    labels = {}
    for r, (group, js) in enumerate(rows):
        if group:  # the arm part, written down the left edge of its first row
            top_y = 1 - (0.8 + r * 3.1 + 0.2) / h
            labels[group] = fig.text(0.12 / w, top_y, group, rotation=90, ha="left", va="top",
                                     fontsize=11, weight="bold", color="0.3")
            cur = cells.setdefault(group, [])
        for c, j in enumerate(js):
            sub = gs[r, c].subgridspec(2, 1, hspace=0.08)
            ax_q = fig.add_subplot(sub[0])
            ax_v = fig.add_subplot(sub[1], sharex=ax_q)
            prismatic = robot.joint_types[j] == "prismatic"
            u = "m" if prismatic else "rad"
            name = robot.actuated_joint_names[j]
            ax_q.set_label(f"q:{name}")
            ax_v.set_label(f"qd:{name}")
            ax_q.plot(t, result.q[:, j], color="C0", lw=1.5, label="q")
            ax_v.plot(t, result.qd[:, j], color="C1", lw=1.5, label="qd")
            lo, hi, vmax = robot.lower[j], robot.upper[j], robot.velocity_limit[j]
            if math.isfinite(lo):
                ax_q.axhline(lo, color="C3", ls="--", lw=1.0, label="lower")
            if math.isfinite(hi):
                ax_q.axhline(hi, color="C3", ls="--", lw=1.0, label="upper")
            if math.isfinite(vmax):
                ax_v.axhline(-vmax, color="C3", ls="--", lw=1.0, label="-velocity limit")
                ax_v.axhline(vmax, color="C3", ls="--", lw=1.0, label="+velocity limit")
            moved = j in moving
            ax_q.set_title(f"{name} ({robot.joint_types[j]})" + ("" if moved else ", held"),
                           fontsize=10, pad=3, color="black" if moved else "0.45")
            ax_q.set_ylabel(f"q [{u}]", fontsize=9)
            ax_v.set_ylabel(f"q̇ [{u}/s]", fontsize=9)
            for ax in (ax_q, ax_v):
                ax.tick_params(labelsize=8.5)
                ax.grid(True, alpha=0.3)
                ax.yaxis.set_major_locator(MaxNLocator(4))
            ax_q.tick_params(labelbottom=False)
            ax_v.set_xlabel("time [s]", fontsize=9)
            cur.append((ax_q, ax_v))
    fig.__dict__["_rcmarm_joint_cells"] = [(labels[g], c) for g, c in cells.items()]
    fig.__dict__["_rcmarm_relayout"] = _relayout_joints
    _suptitle(fig, f"{result.robot_name}, {result.mode} mode: joint positions (top) and "
                   "velocities (bottom) by arm part; dashed: limits", fontsize=12,
              y=1 - 0.2 / h)
    return fig


def _relayout_joints(fig: Figure) -> None:
    """Lay the joints figure out again for its (styled) width: the margins and gaps from the
    measured extents of its tick labels, axis labels and titles at their final fonts, as many
    columns as the titles leave room for, each arm part under a heading line, and the height
    that follows. The screen style keeps its fixed grid (a draw for measuring costs time)."""
    groups = fig.__dict__["_rcmarm_joint_cells"]
    pairs = [p for _, cs in groups for p in cs]
    for ax_q, ax_v in pairs:
        for ax in (ax_q, ax_v):
            ax.yaxis.set_major_locator(MaxNLocator(3))
            ax.xaxis.set_major_locator(MaxNLocator(4))
    renderer = _renderer(fig)
    dpi = fig.dpi

    def over(ax) -> tuple[float, float, float, float]:  # left, right, top, bottom [in]
        bb, tb = ax.get_window_extent(renderer), ax.get_tightbbox(renderer)
        return ((bb.x0 - tb.x0) / dpi, (tb.x1 - bb.x1) / dpi, (tb.y1 - bb.y1) / dpi,
                (bb.y0 - tb.y0) / dpi)

    oq = np.array([over(a) for a, _ in pairs]).max(axis=0)
    ov = np.array([over(a) for _, a in pairs]).max(axis=0)
    left, right = max(oq[0], ov[0]), max(oq[1], ov[1])
    title_w = max(a.title.get_window_extent(renderer).width / dpi for a, _ in pairs)
    heading = max(t.get_fontsize() for t, _ in groups) / 72 * 1.35
    pad, gap = 0.05, 0.12
    W = fig.get_size_inches()[0]
    most = max(len(cs) for _, cs in groups)
    for ncols in range(min(5, most), 0, -1):
        w_ax = (W - 2 * pad - ncols * (left + right) - (ncols - 1) * gap) / ncols
        if w_ax + left + right + gap >= title_w + 0.05 and w_ax >= 0.75:
            break
    tick_pt = max(max(lb.get_fontsize() for lb in a.get_yticklabels() or [a.title])
                  for a, _ in pairs)
    h_ax = max(0.42, 5.5 * tick_pt / 72)
    inner = oq[3] + ov[2] + 0.03
    row_h = oq[2] + h_ax + inner + h_ax + ov[3] + gap
    sup = getattr(fig, "_suptitle", None)
    top = pad + (sup.get_fontsize() / 72 * 1.5 if sup is not None and sup.get_visible() else 0)
    n_rows = sum(math.ceil(len(cs) / ncols) for _, cs in groups)
    H = top + len(groups) * heading + n_rows * row_h + pad - gap
    fig.set_size_inches(W, H)
    if sup is not None:
        sup.set_y(1 - pad / H)
        sup.set_va("top")
    y = top  # from the top [in]
    for text, cs in groups:
        text.set_rotation(0)
        text.set_position((pad / W, 1 - y / H))
        y += heading
        for k, (ax_q, ax_v) in enumerate(cs):
            c = k % ncols
            if c == 0 and k:
                y += row_h
            x0 = pad + left + c * (w_ax + left + right + gap)
            yq = y + oq[2]
            ax_q.set_position((x0 / W, 1 - (yq + h_ax) / H, w_ax / W, h_ax / H))
            yv = yq + h_ax + inner
            ax_v.set_position((x0 / W, 1 - (yv + h_ax) / H, w_ax / W, h_ax / H))
        y += row_h


def _mode_joints(result: SimResult, robot: Robot) -> set[int]:
    """Joints that moved during the run (the others were held by the mode)."""
    span = np.ptp(result.q, axis=0)
    return set(np.flatnonzero((span > 0) | np.any(result.qd != 0, axis=0)).tolist())


def _sigma_figure(result: SimResult) -> Figure:
    fig = Figure(figsize=(8.0, 3.6), dpi=_DPI, layout="constrained")
    ax = fig.subplots()
    ax.plot(result.t, result.sigma_min, color="C2", lw=1.6, label=r"$\sigma_{min}$")
    sd, ss = result.params.get("sigma_damping"), result.params.get("sigma_singular")
    if sd:
        ax.axhline(sd, color="C1", ls="--", lw=1.0, label=f"damping threshold {sd:g}")
    if ss:
        ax.axhline(ss, color="C3", ls="--", lw=1.0, label=f"singular threshold {ss:g}")
    ax.set_ylim(bottom=0.0, top=max(float(np.max(result.sigma_min)), sd or 0.0) * 1.15 or 1.0)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$\sigma_{min}$ of the task Jacobian")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    _axes_title(fig, ax, f"{result.robot_name}, {result.mode} mode: smallest singular value",
                fontsize=11)
    return fig


def instrument_axis_distance(robot: Robot, Q: ArrayLike, point: ArrayLike
                             ) -> NDArray[np.float64]:
    """Distance [m] (N,) of the instrument line from a fixed ``point`` (3,) [m]
    (:meth:`Robot.incision_distance`)."""
    return robot.incision_distance(Q, point)


def _rcm_figure(result: SimResult, robot: Robot) -> Figure:
    fig = Figure(figsize=(8.0, 3.6), dpi=_DPI, layout="constrained")
    ax = fig.subplots()
    drift = np.linalg.norm(result.rcm - result.rcm[0], axis=1)
    dist = None
    if robot.arm is not None:
        dist = (result.incision_distance if result.incision_distance.size == len(result.t)
                else instrument_axis_distance(robot, result.q, result.rcm[0]))
    top = max(float(drift.max()), 0.0 if dist is None else float(dist.max()))
    # Rounding (1e-15 m) is no drift: below the floor the curves are zero, and the unit is
    # the one the largest value reads in (µm for µm values).
    k, u = si_scale(top if top > POSITION_FLOOR else 1e-3, "m")
    d = np.where(drift < POSITION_FLOOR, 0.0, drift) * k
    ax.plot(result.t, d, color="C4", lw=1.8, label=r"RCM drift $|p_{rcm}(t) - p_{rcm}(0)|$")
    if dist is not None:
        ax.plot(result.t, np.where(dist < POSITION_FLOOR, 0.0, dist) * k, color="C5", lw=1.2,
                ls="--", label=r"instrument line from the incision $p_{rcm}(0)$")
    if top <= POSITION_FLOOR:
        ax.set_ylim(0.0, 1.0)
        ax.text(0.99, 0.95, f"zero to rounding (below {POSITION_FLOOR * 1e9:g} nm)",
                fontsize=8, color="0.35", transform=ax.transAxes, ha="right", va="top")
    else:
        ax.set_ylim(0.0, 1.15 * top * k)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"distance [{u}]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=9)
    mx, mu = _si(float(drift.max()), "m") if drift.max() > POSITION_FLOOR else (0.0, u)
    _axes_title(fig, ax, f"{result.robot_name}, {result.mode} mode: RCM drift "
                         f"(max {mx:.3g} {mu})", fontsize=11)
    return fig


def inequality_tasks(result: SimResult) -> set[str]:
    """The names of a task-priority run's inequality tasks (bounds, e.g. ``joint_limits``):
    their logged residual is no error to plot. From the run's recipe; without one, the tasks
    named as the built-in inequality tasks."""
    from ..control.tasks import TASKS
    from ..control.tasks.task import INEQUALITY

    spec = ((result.recipe or {}).get("controller") or {}).get("stack")
    if spec:
        return {t.get("name") or t["type"] for t in spec.get("tasks", [])
                if t.get("type") in TASKS and TASKS[t["type"]].kind == INEQUALITY}
    return {n for n in result.task_errors if n in TASKS and TASKS[n].kind == INEQUALITY}


def _tasks_figure(result: SimResult) -> Figure:
    """Each equality task's residual |J_k q̇ − t_k| over time (task-priority runs), highest
    level first. The last row is left out when its command did not run (the run ended there:
    its rates are zero, so its residual would be the whole task velocity)."""
    fig = Figure(figsize=(8.0, 3.6), dpi=_DPI, layout="constrained")
    ax = fig.subplots()
    skip = inequality_tasks(result)
    n = len(result.t) - 1 if len(result.t) > 1 else len(result.t)
    shown = [(i, k, r) for i, (k, r) in enumerate(result.task_errors.items()) if k not in skip]
    all_r = np.concatenate([r[:n] for _, _, r in shown]) if shown else np.zeros(1)
    notes = []
    if np.any(all_r > RESIDUAL_FLOOR):
        ax.set_yscale("log")
        notes.append(f"values below {RESIDUAL_FLOOR:g} shown at {RESIDUAL_FLOOR:g}")
    for i, name, r in shown:
        y = r[:n]
        y = np.maximum(y, RESIDUAL_FLOOR) if ax.get_yscale() == "log" else np.zeros_like(y)
        ax.plot(result.t[:n], y, lw=1.5, label=f"{i + 1}: {name}", color=f"C{i}")
    if skip:
        notes.append(f"not shown (bounds, no residual): {', '.join(sorted(skip))}")
    if notes:  # one text, one note a line: two corner notes ran into each other in a column
        ax.text(0.01, 0.03, "\n".join(notes), fontsize=8, color="0.35", transform=ax.transAxes,
                bbox=_NOTE_BOX)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"residual $|J_k \dot q - t_k|$")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    _axes_title(fig, ax, f"{result.robot_name}, {result.mode} mode: task residuals by "
                         "priority", fontsize=11)
    return fig


#: The figures of :func:`run_figures`, in order; each is saved as ``<key>.png``.
RUN_FIGURES = ("arm_3d", "errors", "joints", "sigma", "rcm")
#: Added for task-priority runs (a result with ``task_errors``).
TASK_FIGURES = ("tasks",)


def _default_figures(result: SimResult) -> tuple[str, ...]:
    return RUN_FIGURES + (TASK_FIGURES if result.task_errors else ())


def run_figures(result: SimResult, robot: Robot, which: Iterable[str] | None = None
                ) -> dict[str, Figure]:
    """The figures of a simulation run, not saved (their line data can be read back).

    Keys: ``arm_3d`` (start and end pose, end-effector path, target; whole arm and close-up),
    ``errors`` (position error [m, mm, µm or nm: :func:`si_scale`] and orientation error
    [deg] vs time, log scale, with p_eps and θ_eps; values below the noise floors
    :data:`POSITION_FLOOR` / :data:`ANGLE_FLOOR` at the floor), ``joints`` (per joint,
    grouped by arm part: position [rad or m] and velocity with the limits dashed; axes
    labelled ``q:<joint>`` and ``qd:<joint>``), ``sigma`` (σ_min vs time), ``rcm`` (RCM
    drift ``|rcm − rcm[0]|`` and the instrument line's distance from the incision vs time, in
    the unit of the largest value; rounding below 1 nm is zero), and for task-priority runs
    ``tasks`` (each equality task's residual vs time; the inequality tasks are bounds, not
    plotted). ``which=None``: all that apply.
    """
    _check_result(result, robot)
    which = _default_figures(result) if which is None else which
    makers = {"arm_3d": lambda: _arm_3d_figure(result, robot),
              "errors": lambda: _errors_figure(result),
              "joints": lambda: _joints_figure(result, robot),
              "sigma": lambda: _sigma_figure(result),
              "rcm": lambda: _rcm_figure(result, robot),
              "tasks": lambda: _tasks_figure(result)}
    out = {}
    for key in which:
        if key not in makers:
            raise RcmarmError(f"unknown run figure {key!r}; valid: {', '.join(makers)}")
        out[key] = makers[key]()
    return out


def plot_run(result: SimResult, robot: Robot, out_dir: str | os.PathLike,
             which: Iterable[str] | None = None, *, fmt: str = "png",
             dpi: float | None = None, title: bool = True,
             style: str = "screen") -> dict[str, Path]:
    """Write the figures of :func:`run_figures` as ``<out_dir>/<key>.<fmt>`` (``png``,
    ``pdf``, ``svg``); returns the paths. ``dpi`` of a PNG (default: the figure's);
    ``title=False``: no titles; ``style``: ``screen``, ``column``, ``page``
    (:func:`finish_figure`).

    Each file is written whole or not at all (rendered in memory, then ``atomic_write``).
    """
    d = Path(out_dir)
    figure_format(f"x.{fmt}")
    out = {}
    for key in _default_figures(result) if which is None else which:
        fig = run_figures(result, robot, (key,))[key]  # one at a time: bounded memory
        finish_figure(fig, title=title, style=style)
        out[key] = _save(fig, d / f"{key}.{fmt}", dpi)
    return out
