"""The Cartesian set-up that puts the RCM at a port (an incision point), instrument inward.

An arm with Cartesian joints (the bundled Arm V1.0: three slides and two rotations ahead of
the RCM arm) solves them by bounded least squares (``scipy.optimize.least_squares``, within
the joint limits, analytic Jacobian): the RCM point on the port, exactly, and the RCM arm's
neutral instrument direction (the instrument with the roll and pitch joints mid-range) as
close as the joints allow to the inward normal. An arm without Cartesian joints (the dVRK PSM
and ECM, whose set-up joints rcmarm does not model) is placed instead: the rigid base
placement that puts its RCM on the port and its neutral direction along the inward normal.

The port and its normal are in the patient frame; ``base`` is the pose (4×4) of the robot's
base in that frame (identity: the patient frame is the base frame).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import StudyError
from ..robot import Robot
from .sampling import inward_axis, limit_margin

__all__ = ["Setup", "port_setup", "neutral_q", "rotation_between"]


@dataclass(frozen=True)
class Setup:
    """A set-up for one port.

    ``q`` (n,): the configuration (the Cartesian joints solved, the RCM arm at its neutral
    pose); ``base`` (4, 4): the robot's base in the patient frame (the one given, or the
    placement found for an arm without Cartesian joints); ``rcm_error`` [m]: the RCM point's
    distance from the port; ``direction_error`` [rad]: the angle between the neutral
    instrument direction and the inward normal; ``feasible``: ``rcm_error <= tol``;
    ``margin``: the Cartesian joints' limit margin (0..0.5; 0.5 when placed); ``mode``:
    ``"joints"`` or ``"placed"``.
    """

    q: NDArray[np.float64]
    base: NDArray[np.float64]
    rcm_error: float
    direction_error: float
    feasible: bool
    margin: float
    mode: str


def neutral_q(robot: Robot) -> NDArray[np.float64]:
    """Home with the roll and pitch joints mid-range: the axis of the RCM arm's cone."""
    arm = robot.arm
    if arm is None:
        raise StudyError("a port set-up needs an arm description")
    q = arm.home.copy()
    for i in (arm.roll, arm.pitch):
        if math.isfinite(robot.lower[i]) and math.isfinite(robot.upper[i]):
            q[i] = 0.5 * (robot.lower[i] + robot.upper[i])
    return q


def rotation_between(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """The smallest rotation (3, 3) taking unit vector ``a`` to unit vector ``b``
    (axis a × b; a half turn about an axis normal to ``a`` when they are opposite)."""
    from scipy.spatial.transform import Rotation

    ua = np.asarray(a, dtype=float) / np.linalg.norm(a)
    ub = np.asarray(b, dtype=float) / np.linalg.norm(b)
    v = np.cross(ua, ub)
    s = float(np.linalg.norm(v))
    angle = math.atan2(s, float(ua @ ub))
    if s < 1e-12:  # parallel or opposite: any axis normal to a
        axis = np.cross(ua, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(ua, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
    else:
        axis = v / s
    return np.asarray(Rotation.from_rotvec(axis * angle).as_matrix())


def _unit(n: ArrayLike, what: str) -> NDArray[np.float64]:
    v = np.asarray(n, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-12:
        raise StudyError(f"{what} must be a finite non-zero 3-vector")
    return v / np.linalg.norm(v)


def _pose(base: ArrayLike | None) -> NDArray[np.float64]:
    if base is None:
        return np.eye(4)
    T = np.asarray(base, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1]) \
            or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6) \
            or np.linalg.det(T[:3, :3]) < 0:
        raise StudyError("base must be a 4x4 homogeneous pose (a rotation and a translation)")
    return T


def port_setup(robot: Robot, port: ArrayLike, normal: ArrayLike, *,
               base: ArrayLike | None = None, tol: float = 1e-6,
               direction_weight: float = 0.05) -> Setup:
    """The set-up that puts the RCM at ``port`` (3,) [m] with the instrument pointing along
    ``-normal`` (the body surface's outward normal (3,)), both in the patient frame.

    ``direction_weight`` [m per unit of direction error] trades the direction against the
    RCM position in the first least-squares pass; a second pass then puts the RCM on the port
    (to ``tol`` [m]) from there. An RCM point the Cartesian joints cannot bring to the port
    within their limits gives ``feasible=False``.
    """
    arm = robot.arm
    if arm is None:
        raise StudyError("a port set-up needs an arm description")
    p = np.asarray(port, dtype=float).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise StudyError("a port must be a finite point [x, y, z] [m]")
    n_out = _unit(normal, "a port's normal")
    T = _pose(base)
    q = neutral_q(robot)
    X = robot.fk(q)
    axis = inward_axis(robot)
    u_home = X[arm.instrument_frame, :3, :3] @ axis
    if not arm.cartesian:
        # place the base: the neutral direction onto -n, the RCM onto the port
        R = rotation_between(T[:3, :3] @ u_home, -n_out) @ T[:3, :3]
        t = p - R @ X[arm.rcm_frame, :3, 3]
        B = np.eye(4)
        B[:3, :3], B[:3, 3] = R, t
        return Setup(q, B, 0.0, 0.0, True, 0.5, "placed")

    from scipy.optimize import least_squares

    Ti = np.linalg.inv(T)
    p_b = Ti[:3, :3] @ p + Ti[:3, 3]
    want = -(Ti[:3, :3] @ n_out)  # the inward direction, base frame
    cols = list(arm.cartesian)
    lo = np.asarray(robot.lower)[cols]
    hi = np.asarray(robot.upper)[cols]
    lo_f = np.where(np.isfinite(lo), lo, -1e3)
    hi_f = np.where(np.isfinite(hi), hi, 1e3)

    def parts(x):
        qq = q.copy()
        qq[cols] = x
        Xq = robot.fk(qq)
        r_p = Xq[arm.rcm_frame, :3, 3] - p_b
        u = Xq[arm.instrument_frame, :3, :3] @ axis
        J = robot.jacobian(qq, arm.rcm_frame)[:, cols]
        Ju = np.cross(J[3:].T, u).T  # du/dq_j = w_j x u
        return r_p, u - want, J[:3], Ju

    def fun(x, w):
        r_p, r_u, _, _ = parts(x)
        return np.concatenate([r_p, w * r_u])

    def jac(x, w):
        _, _, Jp, Ju = parts(x)
        return np.vstack([Jp, w * Ju])

    # deterministic starts: home, and the revolute Cartesian joints (up to three) on a grid
    # of -1/2, 0, +1/2 of their half-ranges about mid-range
    x0 = np.clip(q[cols], lo_f, hi_f)
    starts = [x0]
    rev = [k for k, i in enumerate(cols) if robot.joint_types[i] != "prismatic"][:3]
    for fs in itertools.product((-0.5, 0.0, 0.5), repeat=len(rev)):
        s = x0.copy()
        for k, f in zip(rev, fs, strict=True):
            mid, half = 0.5 * (hi_f[k] + lo_f[k]), 0.5 * (hi_f[k] - lo_f[k])
            s[k] = np.clip(mid + f * half, lo_f[k], hi_f[k])
        starts.append(s)
    best: tuple[tuple[int, float], float, float, NDArray[np.float64]] | None = None
    for s in starts:
        r1 = least_squares(fun, s, jac=jac, bounds=(lo_f, hi_f), args=(direction_weight,),
                           xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
        r2 = least_squares(fun, r1.x, jac=jac, bounds=(lo_f, hi_f), args=(1e-4,),
                           xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=200)
        r_p, r_u, _, _ = parts(r2.x)
        e_p = float(np.linalg.norm(r_p))
        e_d = float(math.acos(max(-1.0, min(1.0, float((r_u + want) @ want)))))
        # a set-up on the port first, then the best direction; else the nearest RCM point
        key = (0, e_d) if e_p <= tol else (1, e_p)
        if best is None or key < best[0]:
            best = (key, e_p, e_d, r2.x)
        if key[0] == 0 and e_d < 1e-9:  # on the port and pointing inward: done
            break
    assert best is not None
    _, e_p, e_d, x = best
    qs = q.copy()
    qs[cols] = np.clip(x, lo, hi)
    margin = float(limit_margin(robot, qs[None, :], cols)[0])
    return Setup(qs, T, e_p, e_d, e_p <= tol, margin, "joints")
