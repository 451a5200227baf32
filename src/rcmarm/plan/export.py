"""A chosen plan as a scene TOML (:mod:`rcmarm.scene.scene`) that ``rcmarm simulate --scene``
and ``rcmarm view --scene`` run: every arm at its base pose for its port (world frame: the
body's ``frame`` times the patient-frame base), starting at its neutral pose (``q0``) with
its end effector's target the pose it takes at the plan's first target (the endoscope: its
view), and the arm-arm avoidance on."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..exceptions import PlanError
from ..kinematics.se3 import xyz_rpy_from_transform
from .patient import Body
from .search import PlanArm, PlanResult

__all__ = ["plan_scene"]


def _model(arm: PlanArm) -> str:
    src = getattr(arm.robot, "source", None) or {}
    name = src.get("model") if isinstance(src, dict) else None
    if not name:
        raise PlanError(f"arm {arm.name!r}: its robot names no model a scene can load")
    return str(name)


def _pose(X: NDArray[np.float64]) -> str:
    xyz, rpy = xyz_rpy_from_transform(X)
    f = ", ".join
    return (f"{{ xyz = [{f(repr(float(v)) for v in xyz)}], "
            f"rpy = [{f(repr(float(v)) for v in rpy)}] }}")


def plan_scene(result: PlanResult, arms: Sequence[PlanArm], body: Body,
               path: str | os.PathLike, i: int = 0, d_safe: float = 0.005) -> Path:
    """Write plan ``i`` of ``result`` as a scene TOML at ``path`` (arms as given to
    :func:`~rcmarm.plan.search.plan_procedure`, matched by name)."""
    plan = result.plan(i)
    by = {a.name: a for a in arms}
    lines = [f"# rcmarm plan {i} (cost {float(result.table['cost'][i]):.6g}): ports "
             + ", ".join(f"{a}={k}" for a, k in plan.items()),
             "# written by rcmarm.plan.plan_scene; world frame = the body's frame",
             "", "[avoidance]", f"d_safe = {float(d_safe)!r}", "gain = 10.0", ""]
    for name, k in plan.items():
        if name not in by:
            raise PlanError(f"the plan's arm {name!r} is not among the arms given")
        arm = by[name]
        r = arm.robot
        B = body.frame @ result.bases[name][k]
        q0 = result.port_table[name]["q_start"][k]
        qg = result.motions[name][k][0]
        assert r.arm is not None
        X = B @ r.pose(qg, r.arm.eef_frame)
        lines += ["[[arm]]", f'name = "{name}"', f'model = "{_model(arm)}"',
                  f"base = {_pose(B)}",
                  "q0 = [" + ", ".join(repr(float(v)) for v in q0) + "]",
                  f"target = {_pose(X)}", ""]
    p = Path(path)
    p.write_text("\n".join(lines))
    return p
