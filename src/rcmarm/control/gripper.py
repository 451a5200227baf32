"""The gripper's own command: a jaw value reached at a bounded rate, never by the arm's
controllers (docs/control.md, "Joint roles")."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ArmDescriptionError, ControlError

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["gripper_step"]


def gripper_step(robot: Robot, q: ArrayLike, jaw: float | ArrayLike, dt: float,
                 rate: float | None = None) -> NDArray[np.float64]:
    """``q`` (n,) with the gripper joints moved toward ``jaw`` [rad or m] (one value, or one per
    gripper joint) by at most ``rate · dt`` (default rate: each joint's velocity limit, or
    1 rad/s where it has none), within the joint limits. The other joints are unchanged.

    Raises:
        ArmDescriptionError: the arm has no gripper joint (``gripper_joints`` in its TOML).
        ControlError: a jaw value outside the gripper's limits, NaN, or a bad rate / dt.
    """
    arm = robot.arm
    if arm is None or not arm.gripper:
        raise ArmDescriptionError("this arm has no gripper joint (name it in the arm TOML: "
                                  "gripper_joints = [\"jaw\"])")
    qq = np.array(robot.check_q(q), dtype=float)
    g = list(arm.gripper)
    target = np.broadcast_to(np.asarray(jaw, dtype=float), (len(g),)).copy()
    lo, hi = np.asarray(robot.lower)[g], np.asarray(robot.upper)[g]
    if not np.all(np.isfinite(target)):
        raise ControlError("jaw holds NaN or inf")
    if np.any(target < lo - 1e-12) or np.any(target > hi + 1e-12):
        names = ", ".join(robot.actuated_joint_names[j] for j in g)
        raise ControlError(f"jaw {target.tolist()} outside the limits of {names} "
                           f"({lo.tolist()} .. {hi.tolist()})")
    if not (isinstance(dt, (int, float)) and not isinstance(dt, bool) and math.isfinite(dt)
            and dt > 0):
        raise ControlError(f"dt must be a positive number of seconds, got {dt!r}")
    vlim = np.asarray(robot.velocity_limit)[g]
    v = np.where(np.isfinite(vlim), vlim, 1.0) if rate is None else np.full(len(g), rate)
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ControlError(f"rate must be a positive number, got {rate!r}")
    step = np.clip(target - qq[g], -v * dt, v * dt)
    qq[g] = np.clip(qq[g] + step, lo, hi)
    return qq
