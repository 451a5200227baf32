"""Reproduce the design document's figures, and the pictures of docs/img, in one call.

:func:`reproduce` writes each figure into a folder with a table ``FIGURES.md`` that maps the
document's figure to its file and to the command that writes it alone; :func:`rebuild_docs_img`
writes the same figures under the names docs/img uses, with the same code. The figures are
deterministic: the same rcmarm gives the same curves (the PNG bytes may differ between
matplotlib versions).

>>> from rcmarm.viz.reproduce import reproduce
>>> table = reproduce("out/figures")  # doctest: +SKIP
"""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..exceptions import RcmarmError

if TYPE_CHECKING:
    from ..robot import Robot
    from ..sim.simulate import SimResult

__all__ = ["DocFigure", "DOC_FIGURES", "MAIN_JOB_OFFSET", "main_job", "reproduce",
           "rebuild_docs_img", "figure_table"]

#: The README's main job: ``rcmarm simulate --offset 0.02 0.01 -0.03 0 0 0.3`` (x y z [m],
#: roll pitch yaw [rad] about the base axes, from the start pose), spherical mode.
MAIN_JOB_OFFSET = (0.02, 0.01, -0.03, 0.0, 0.0, 0.3)
_MAIN_JOB_CMD = "rcmarm simulate --offset 0.02 0.01 -0.03 0 0 0.3 --out DIR/reach"


@dataclass(frozen=True)
class DocFigure:
    """One reproduced figure: its file name in the output folder, the figure of the design
    document (or of the docs) it is, the command that writes it alone, and its name in
    docs/img (None: not a docs picture)."""

    key: str
    file: str
    figure: str
    command: str
    docs_img: str | None = None


#: Every figure :func:`reproduce` writes, in order.
DOC_FIGURES: tuple[DocFigure, ...] = (
    DocFigure("home", "home.png", "Figure 1: Arm V1.0 at home with the base, p_car, RCM and "
              "end-effector frames, the RCM point and the instrument axis",
              "rcmarm figure home --out DIR/home.png", "home.png"),
    DocFigure("reach", "reach.png", "The tracked target: the main job's start and end pose, "
              "end-effector path and target frame (whole arm and close-up about the RCM)",
              _MAIN_JOB_CMD + "  (its arm_3d.png)", "reach.png"),
    DocFigure("errors", "errors.png", "Position and orientation error of the driven frame vs "
              "time, with p_eps and theta_eps", _MAIN_JOB_CMD + "  (its errors.png)"),
    DocFigure("joints", "joints.png", "Joint positions and velocities vs time by arm part, "
              "limits dashed", _MAIN_JOB_CMD + "  (its joints.png)"),
    DocFigure("rcm", "rcm.png", "RCM drift and the instrument line's distance from the "
              "incision vs time", _MAIN_JOB_CMD + "  (its rcm.png)"),
    DocFigure("sigma", "sigma.png", "Smallest singular value of the task Jacobian vs time",
              _MAIN_JOB_CMD + "  (its sigma.png)"),
    DocFigure("safety_sphere", "safety_sphere.png", "docs/safety.md: the tip path past a "
              "forbidden sphere, with and without the fixture",
              "python tools/safety_figures.py DIR", "safety_sphere.png"),
    DocFigure("safety_sphere_margin", "safety_sphere_margin.png", "docs/safety.md: the tip "
              "capsule's margin to d_safe over the same run",
              "python tools/safety_figures.py DIR", "safety_sphere_margin.png"),
    DocFigure("safety_two_arms", "safety_two_arms.png", "docs/safety.md: two arms swapping "
              "their tips, the margins to d_safe",
              "rcmarm simulate --scene examples/two_arms_scene.toml --max-time 1.5 --out DIR/s"
              "  (its safety.png)",
              "safety_two_arms.png"),
)

#: docs/img pictures that :func:`rebuild_docs_img` does not write, and what does.
OTHER_DOCS_IMG = {
    "physics_compare.png": "python benchmarks/bench_physics.py --figure "
                           "docs/img/physics_compare.png (the physics extra, MuJoCo)",
    "study_workspace.png": "the studies of docs/studies.md (the study extra, Dask)",
    "study_ports.png": "the studies of docs/studies.md (the study extra, Dask)",
    "viewer.png": "python tools/viewer_screenshot.py docs/img/viewer.png (Chromium)",
    "viewer_instrument.png": "python tools/viewer_screenshot.py docs/img/viewer_instrument.png "
                             "--focus instrument",
    "viewer_psm_capsules.png": "python tools/viewer_screenshot.py "
                               "docs/img/viewer_psm_capsules.png tests/data/dvrk_psm/psm.toml",
    "viewer_psm_meshes.png": "python tools/viewer_screenshot.py "
                             "docs/img/viewer_psm_meshes.png dvrk_psm_classic",
    "viewer_scene.png": "python tools/viewer_screenshot.py docs/img/viewer_scene.png "
                        "--scene examples/two_arms_scene.toml",
}

_RUN_KEYS = {"reach": "arm_3d", "errors": "errors", "joints": "joints", "rcm": "rcm",
             "sigma": "sigma"}
_ROOT = Path(__file__).resolve().parents[3]  # the source tree (docs/, examples/)


def main_job(robot: Robot | None = None) -> SimResult:
    """The README's main job on the bundled arm (``rcmarm simulate --offset 0.02 0.01 -0.03 0
    0 0.3``): from home, the spherical mode's frame moved by :data:`MAIN_JOB_OFFSET`."""
    from ..control import make_controller
    from ..kinematics.so3 import rpy_to_matrix
    from ..robot import load_robot
    from ..sim import simulate

    robot = load_robot() if robot is None else robot
    ctrl = make_controller("spherical")
    q0 = robot.home
    X = robot.fk(q0)[ctrl.frame(robot)].copy()
    X[:3, 3] += np.asarray(MAIN_JOB_OFFSET[:3])
    X[:3, :3] = rpy_to_matrix(MAIN_JOB_OFFSET[3:]) @ X[:3, :3]
    return simulate(robot, q0, X, controller=ctrl)


def _safety_figures(out: Path) -> dict[str, Path]:
    """The figures of docs/safety.md (as tools/safety_figures.py wrote them)."""
    from ..control import TaskPriority
    from ..control.stack import below_rcm, build_stack
    from ..control.tasks import ForbiddenSphere
    from ..robot import load_robot
    from ..scene import fixture_distances, load_scene, save_scene_run, simulate_scene
    from ..sim import simulate
    from .figures import _save
    from .safety import plot_safety, sphere_path_figure

    robot = load_robot()
    arm = robot.arm
    assert arm is not None
    q0 = robot.home.copy()
    X1 = robot.pose(q0, arm.eef_frame).copy()
    X1[:3, 3] += [0.04, 0.01, -0.005]
    tip = arm.eef_frame if arm.tip_frame is None else arm.tip_frame
    p0 = robot.pose(q0, tip)[:3, 3]
    center = p0 + [0.02, 0.004, -0.0025]
    sphere = ForbiddenSphere(center, 0.006)
    ctrl = TaskPriority(below_rcm(build_stack().tasks, [sphere]))
    res = simulate(robot, q0, X1, controller=ctrl, max_time=6.0)
    free = simulate(robot, q0, X1, controller=TaskPriority(), max_time=6.0)
    paths = {f"with forbidden_sphere ({res.status}, {res.steps} steps)":
             robot.fk_batch(res.q, tip)[:, :3, 3],
             f"default stack ({free.status}, {free.steps} steps)":
             robot.fk_batch(free.q, tip)[:, :3, 3]}
    fig = sphere_path_figure(paths, center, sphere.radius,
                             title="Arm V1.0: tip path past a forbidden sphere (R = 6 mm)")
    written = {"safety_sphere": _save(fig, out / "safety_sphere.png")}
    m = fixture_distances(robot, res.q, ctrl.tasks)
    act = {"forbidden_sphere": m["forbidden_sphere"] < 1e-4}
    written["safety_sphere_margin"] = plot_safety(
        res.t, m, out / "safety_sphere_margin.png", act,
        title="the tip capsule's margin to d_safe = 2 mm (shaded: within 0.1 mm)")
    scene_file = _ROOT / "examples" / "two_arms_scene.toml"
    if not scene_file.is_file():
        raise RcmarmError(f"{scene_file}: the example scene is not there (reproduce runs from "
                          "a source checkout)")
    scene = load_scene(scene_file)
    sres = simulate_scene(scene, max_time=1.5)
    with tempfile.TemporaryDirectory() as tmp:
        summary = save_scene_run(scene, sres, Path(tmp) / "run", plots=plot_safety)
        src = next(Path(f) for f in summary["files"] if Path(f).name == "safety.png")
        written["safety_two_arms"] = Path(shutil.copyfile(src, out / "safety_two_arms.png"))
    return written


def _keys(which: Iterable[str] | None) -> list[str]:
    known = [f.key for f in DOC_FIGURES]
    if which is None:
        return known
    which = list(which)
    bad = [k for k in which if k not in known]
    if bad:
        raise RcmarmError(f"unknown figure {bad[0]!r}; valid: {', '.join(known)}")
    return which


def _write_all(out: Path, keys: list[str], name: Callable[[DocFigure], str],
               style: str = "screen", fmt: str = "png") -> dict[str, Path]:
    """Write the figures ``keys`` into ``out`` under ``name(figure)``; returns key -> path."""
    from ..robot import load_robot
    from .figures import _save, figure_home, finish_figure, run_figures

    by_key = {f.key: f for f in DOC_FIGURES}
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    robot = load_robot()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. missing meshes of other models: not the point
        if "home" in keys:
            written["home"] = figure_home(robot, out / _suffixed(name(by_key["home"]), fmt),
                                          style=style)
        run_keys = [k for k in keys if k in _RUN_KEYS]
        if run_keys:
            res = main_job(robot)
            for k in run_keys:
                fig = run_figures(res, robot, (_RUN_KEYS[k],))[_RUN_KEYS[k]]
                finish_figure(fig, style=style)
                written[k] = _save(fig, out / _suffixed(name(by_key[k]), fmt))
        safety = [k for k in keys if k.startswith("safety_")]
        if safety:
            with tempfile.TemporaryDirectory() as tmp:
                made = _safety_figures(Path(tmp))
                for k in safety:
                    written[k] = Path(shutil.copyfile(made[k], out / name(by_key[k])))
    return {k: written[k] for k in keys}


def _suffixed(file: str, fmt: str) -> str:
    return str(Path(file).with_suffix("." + fmt))


def figure_table(written: dict[str, Path], out: Path) -> str:
    """The Markdown table: document figure -> file (relative to ``out``) -> command."""
    by_key = {f.key: f for f in DOC_FIGURES}
    rows = ["| document figure | file | command |", "|---|---|---|"]
    for k, p in written.items():
        f = by_key[k]
        rows.append(f"| {f.figure} | `{os.path.relpath(p, out)}` | `{f.command}` |")
    return "\n".join(rows) + "\n"


def reproduce(out_dir: str | os.PathLike, which: Iterable[str] | None = None, *,
              style: str = "screen", fmt: str = "png") -> dict[str, Path]:
    """Regenerate the design document's figures into ``out_dir``: the home configuration with
    its frames, the tracked target of the main job, its error, joint, RCM and σ_min curves,
    and the safety figures of docs/safety.md (:data:`DOC_FIGURES`; ``which``: a subset of
    their keys). ``style`` and ``fmt`` (``png``, ``pdf``, ``svg``) as for
    :func:`rcmarm.viz.figures.plot_run` (the safety figures are PNG, screen style).

    Writes ``FIGURES.md`` there too: the table document figure -> file -> command (the command
    writes that figure alone, with the same code). Returns key -> path of each figure.
    """
    from .figures import STYLES, figure_format

    if style not in STYLES:
        raise RcmarmError(f"unknown figure style {style!r}; valid: {', '.join(STYLES)}")
    figure_format(f"x.{fmt}")
    out = Path(out_dir)
    keys = _keys(which)
    written = _write_all(out, keys, lambda f: f.file, style=style, fmt=fmt)
    from ..sim.log import atomic_write

    atomic_write(out / "FIGURES.md",
                 ("# The design document's figures, reproduced\n\nWritten by "
                  "`rcmarm reproduce --out DIR` (`rcmarm.viz.reproduce.reproduce`). Each "
                  "command writes its figure alone (DIR: this folder).\n\n"
                  + figure_table(written, out)).encode())
    return written


def rebuild_docs_img(img_dir: str | os.PathLike | None = None,
                     which: Iterable[str] | None = None) -> dict[str, Path]:
    """Rewrite the pictures of docs/img that :func:`reproduce` makes (the same code), under
    their docs names: ``home.png`` (README), ``reach.png``, the ``safety_*.png`` of
    docs/safety.md. ``img_dir``: default the source tree's docs/img. The other pictures there
    are written by the commands of :data:`OTHER_DOCS_IMG`."""
    out = _ROOT / "docs" / "img" if img_dir is None else Path(img_dir)
    keys = [k for k in _keys(which) if next(f for f in DOC_FIGURES if f.key == k).docs_img]
    return _write_all(out, keys, lambda f: f.docs_img or f.file)
