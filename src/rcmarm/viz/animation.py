"""Animation of a simulation run: the arm moving towards its target (GIF, or MP4 via ffmpeg)."""

from __future__ import annotations

import io
import math
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .._optional import require
from ..exceptions import RcmarmError
from ..sim.log import atomic_write, set_default_mode
from .figures import (
    _DPI,
    _Z_MARK,
    AXIS_COLORS,
    PATH_COLOR,
    RCM_COLOR,
    SKELETON_COLOR,
    TARGET_COLOR,
    _check_result,
    _closeup_box,
    _frame_scale,
    _label_offsets,
    _legend_handles,
    _screen_axes,
    _style_3d,
    _targets,
    _world_triangles,
    auto_view,
    draw_arm,
    draw_frame,
    set_equal_aspect,
)

with require("viz", "animation", needs="matplotlib"):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

if TYPE_CHECKING:
    from ..robot import Robot
    from ..sim.simulate import SimResult

__all__ = ["animate_run", "frame_indices", "palette_frame", "key_colors"]

_FORMATS = (".gif", ".mp4")


def frame_indices(n_samples: int, max_frames: int) -> NDArray[np.intp]:
    """Sample indices of the animation frames: at most ``max_frames``, evenly spaced, always
    the first and the last sample; ``min(n_samples, max_frames)`` of them."""
    if n_samples < 1:
        raise RcmarmError("the run has no samples to animate")
    k = min(n_samples, max_frames)
    return np.unique(np.round(np.linspace(0, n_samples - 1, k)).astype(np.intp))


def _scene_bounds(robot: Robot, result: SimResult, idx: NDArray[np.intp]
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Box [m] holding the arm over the run (a few sampled poses) and the targets."""
    pts = [result.target[:, :3, 3], result.eef[:, :3, 3]]
    for i in np.unique(idx[np.round(np.linspace(0, len(idx) - 1, min(len(idx), 5))).astype(int)]):
        X = robot.fk(result.q[i])
        tris, _ = _world_triangles(robot, X)
        pts += [X[:, :3, 3], tris.reshape(-1, 3)]
    P = np.concatenate(pts)
    return P.min(axis=0), P.max(axis=0)


def _render_frames(result: SimResult, robot: Robot, idx: NDArray[np.intp],
                   size_px: tuple[int, int], dpi: float, closeup: bool,
                   progress: Callable[[float], None] | None = None):
    """Yield each frame as an RGB array (H, W, 3) uint8."""
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    view = auto_view(robot, result.q[-1])
    if closeup:
        axes = [fig.add_axes((0.0, 0.1, 0.5, 0.8), projection="3d"),
                fig.add_axes((0.48, 0.1, 0.48, 0.8), projection="3d")]
    else:
        axes = [fig.add_axes((0.0, 0.1, 1.0, 0.8), projection="3d")]
    scene = _scene_bounds(robot, result, idx)
    box = _closeup_box(robot, result)
    scale = _frame_scale(robot, result.q[0])
    scales = [scale, round(float(np.max(box[1] - box[0])) * 0.12, 4)]
    clips = [None, box]
    p_eef = result.eef[:, :3, 3]
    for i, ax in enumerate(axes):
        _style_3d(ax, *view)
        if clips[i] is None:
            set_equal_aspect(ax, *scene)
        right, up = _screen_axes(ax)
        for T in _targets(result):  # static: the targets
            draw_frame(ax, T, scale=scales[i] * 1.5, linewidth=4.5, alpha=0.45, label="target",
                       label_offset=scales[i] * (0.6 * right - 1.2 * up),
                       label_color=TARGET_COLOR)
    fig.legend(handles=_legend_handles(target=True, path=True), loc="lower center", ncol=8,
               fontsize=8, frameon=False, bbox_to_anchor=(0.5, 0.0), handlelength=1.5,
               columnspacing=1.0)
    title = fig.suptitle("", fontsize=10, y=0.97)
    frames = ("base", "car", "rcm", "eef")
    dynamic: list = []
    done = 0
    for k in idx:
        for a in dynamic:
            a.remove()
        dynamic = []
        for i, ax in enumerate(axes):
            arts = draw_arm(ax, robot, result.q[k], frames=frames if i == 0 else ("rcm", "eef"),
                            frame_scale=scales[i], clip=clips[i], autoscale=False,
                            label_offsets=_label_offsets(ax, scales[i]))
            dynamic += [a for lst in arts.values() for a in lst]
            (ln,) = ax.plot(*p_eef[: k + 1].T, color=PATH_COLOR, lw=2.0, zorder=_Z_MARK)
            dynamic.append(ln)
        # The step number makes every frame distinct (GIF writers merge identical frames).
        title.set_text(f"{robot.name}, {result.mode} mode: t = {result.t[k]:.3f} s "
                       f"(step {k}/{len(result.t) - 1}), error "
                       f"{result.position_error[k] * 1e3:.2f} mm, "
                       f"{math.degrees(result.orientation_error[k]):.2f}°")
        canvas.draw()
        yield np.asarray(canvas.buffer_rgba())[..., :3].copy()
        if progress is not None:
            done += 1
            progress(done / len(idx))


def key_colors() -> list[tuple[int, int, int]]:
    """The figures' named colours (axes x, y, z, the path, the target, the RCM, the skeleton)
    as 8-bit RGB: a GIF frame keeps them exactly."""
    from matplotlib.colors import to_rgb

    names = [*AXIS_COLORS, PATH_COLOR, TARGET_COLOR, RCM_COLOR, SKELETON_COLOR]
    out: list[tuple[int, int, int]] = []
    for c in names:
        rgb = tuple(int(round(255 * v)) for v in to_rgb(c))
        if rgb not in out:
            out.append(rgb)  # type: ignore[arg-type]
    return out


def palette_frame(rgb: NDArray[np.uint8]):
    """One frame (H, W, 3) as a 256-colour palette image: a median-cut palette of the frame
    (the shading of the meshes, the antialiased edges) plus the figures' named colours
    (:func:`key_colors`) exactly, for the pixels that have them. A palette of median cut alone
    moved the x axis's red (214, 39, 40) by up to 38 levels, toward crimson."""
    from PIL import Image

    keys = key_colors()
    n = 256 - len(keys)
    base = Image.fromarray(rgb).quantize(n, method=Image.Quantize.MEDIANCUT,
                                         dither=Image.Dither.NONE)
    idx = np.array(base, dtype=np.uint8)
    pal = (base.getpalette() or [])[:3 * n]
    pal += [0] * (3 * n - len(pal))
    for j, c in enumerate(keys):
        idx[np.all(rgb == c, axis=-1)] = n + j
        pal += list(c)
    out = Image.fromarray(idx, mode="P")
    out.putpalette(pal)
    return out


def _write_gif(frames, path: Path, fps: float) -> None:
    with require("viz", "writing a GIF", needs="pillow"):
        pass

    # Palette images (1 byte per pixel) keep the frames small in memory.
    images = [palette_frame(rgb) for rgb in frames]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:],
                   duration=max(1, int(round(1000.0 / fps))), loop=0, optimize=False)
    atomic_write(path, buf.getvalue())


def _write_mp4(frames, path: Path, fps: float, ffmpeg: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".mp4", dir=path.parent)
    os.close(fd)
    set_default_mode(tmp)
    proc = None
    try:
        for rgb in frames:
            if proc is None:
                h, w = rgb.shape[:2]
                cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                       "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-",
                       # yuv420p (playable everywhere) needs even sizes.
                       "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p",
                       "-vcodec", "libx264", tmp]
                proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
            assert proc.stdin is not None  # stdin=PIPE
            proc.stdin.write(rgb.tobytes())
        if proc is None:
            raise RcmarmError("no frames to write")
        _, err = proc.communicate()
        if proc.returncode != 0:
            raise RcmarmError(f"ffmpeg failed (exit {proc.returncode}): "
                              f"{err.decode(errors='replace').strip()[-500:]}")
        os.replace(tmp, path)
    except BrokenPipeError:  # raised by a write: proc exists
        assert proc is not None
        _, err = proc.communicate()
        raise RcmarmError(f"ffmpeg stopped: {err.decode(errors='replace').strip()[-500:]}"
                          ) from None
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        if os.path.exists(tmp):
            os.unlink(tmp)


def animate_run(result: SimResult, robot: Robot, path: str | os.PathLike, fps: float = 20,
                max_frames: int = 100, *, size_px: tuple[int, int] = (960, 480),
                dpi: float = _DPI * 0.8, closeup: bool = True,
                progress: Callable[[float], None] | None = None) -> Path:
    """Animate a run: the arm at each frame, the end-effector path so far, the target triad.

    ``result.q`` is subsampled to at most ``max_frames`` evenly spaced frames (first and last
    included) shown at ``fps`` frames per second. ``path`` ending in ``.gif`` writes a GIF
    (Pillow); ``.mp4`` needs ``ffmpeg`` on the PATH. With ``closeup`` a second view shows the
    instrument about the RCM. ``progress`` is called with the fraction of frames rendered
    (:func:`rcmarm.progress.progress_bar`). The file is written whole or not at all. Returns
    the path.

    Raises:
        RcmarmError: unknown file type, no ffmpeg for MP4, bad ``fps``/``max_frames``, or a
            result that does not belong to ``robot``.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in _FORMATS:
        raise RcmarmError(f"cannot write an animation as {p.name!r}: expected a file ending in "
                          f"{' or '.join(_FORMATS)}")
    if not (math.isfinite(fps) and fps > 0):
        raise RcmarmError(f"fps must be a positive number, got {fps}")
    if int(max_frames) < 1:
        raise RcmarmError(f"max_frames must be at least 1, got {max_frames}")
    ffmpeg = None
    if suffix == ".mp4":
        ffmpeg = shutil.which("ffmpeg")
        if ffmpeg is None:
            raise RcmarmError("writing MP4 needs ffmpeg on the PATH (not found); install ffmpeg "
                              "or write a .gif")
    _check_result(result, robot)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RcmarmError(f"cannot create folder {p.parent}: {e}") from None
    idx = frame_indices(len(result.t), int(max_frames))
    frames = _render_frames(result, robot, idx, size_px, dpi, closeup, progress)
    if suffix == ".gif":
        _write_gif(frames, p, fps)
    else:
        assert ffmpeg is not None  # found above for .mp4
        _write_mp4(frames, p, fps, ffmpeg)
    return p
