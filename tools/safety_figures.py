"""The figures of docs/safety.md: a reach past a forbidden sphere (with and without the
fixture), and the margins of the two-arm example scene.

    python tools/safety_figures.py [OUT_DIR]        # default docs/img
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

import rcmarm
from rcmarm.control import TaskPriority
from rcmarm.control.stack import below_rcm, build_stack
from rcmarm.control.tasks import ForbiddenSphere
from rcmarm.scene import fixture_distances, load_scene, save_scene_run, simulate_scene
from rcmarm.sim import simulate
from rcmarm.viz.figures import _save
from rcmarm.viz.safety import plot_safety, sphere_path_figure

ROOT = Path(__file__).parents[1]


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "img"
    warnings.simplefilter("ignore")
    robot = rcmarm.load_robot()
    arm = robot.arm
    q0 = robot.home.copy()
    X1 = robot.pose(q0, arm.eef_frame).copy()
    X1[:3, 3] += [0.04, 0.01, -0.005]
    p0 = robot.pose(q0, arm.tip_frame)[:3, 3]
    center = p0 + [0.02, 0.004, -0.0025]
    sphere = ForbiddenSphere(center, 0.006)
    ctrl = TaskPriority(below_rcm(build_stack().tasks, [sphere]))
    res = simulate(robot, q0, X1, controller=ctrl, max_time=6.0)
    free = simulate(robot, q0, X1, controller=TaskPriority(), max_time=6.0)
    paths = {f"with forbidden_sphere ({res.status}, {res.steps} steps)":
             robot.fk_batch(res.q, arm.tip_frame)[:, :3, 3],
             f"default stack ({free.status}, {free.steps} steps)":
             robot.fk_batch(free.q, arm.tip_frame)[:, :3, 3]}
    fig = sphere_path_figure(paths, center, sphere.radius,
                             title="Arm V1.0: tip path past a forbidden sphere (R = 6 mm)")
    print(_save(fig, out / "safety_sphere.png"))
    m = fixture_distances(robot, res.q, ctrl.tasks)
    act = {"forbidden_sphere": m["forbidden_sphere"] < 1e-4}
    print(plot_safety(res.t, m, out / "safety_sphere_margin.png", act,
                      title="the tip capsule's margin to d_safe = 2 mm (shaded: within 0.1 mm)"))
    scene = load_scene(ROOT / "examples" / "two_arms_scene.toml")
    sres = simulate_scene(scene, max_time=1.5)
    summary = save_scene_run(scene, sres, out / "two_arms_run", plots=plot_safety)
    src = Path(summary["files"][1])
    (out / "safety_two_arms.png").write_bytes(src.read_bytes())
    for f in (out / "two_arms_run").iterdir():
        f.unlink()
    (out / "two_arms_run").rmdir()
    print(out / "safety_two_arms.png", {k: f"{1e3 * v:.4f} mm" for k, v in
                                         summary["min_margin"].items()})
    print("sphere run:", res.status, res.steps, "min margin",
          f"{1e3 * np.min(m['forbidden_sphere']):.4f} mm", "rcm drift", res.rcm_drift)


if __name__ == "__main__":
    main()
