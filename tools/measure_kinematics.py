"""Measure the draft's kinematic deviations (docs/kinematics.md) and rcmarm's accuracy.

    python tools/measure_kinematics.py [--n 1000] [--seed 0]

For the bundled Arm V1.0 (and the dVRK PSM in tests/data) it prints, over random configurations
within the joint limits:

* the largest error of the draft's equations evaluated as written (``method="literal"``, and
  eq. 4 read as ``p = d + q η`` without the rpy rotation) against central finite differences
  of rcmarm's FK;
* the largest difference between ``method="geometric"`` and the finite differences.

Needs only numpy and rcmarm.
"""

from __future__ import annotations

import argparse
import math
import warnings
from pathlib import Path

import numpy as np

import rcmarm
from rcmarm.kinematics.fk import joint_motion
from rcmarm.kinematics.so3 import exp_so3, vee
from rcmarm.model.tree import PRISMATIC

ROOT = Path(__file__).resolve().parents[1]


def sample(robot, rng, n):
    prism = np.array([t == "prismatic" for t in robot.joint_types])
    lo = np.where(np.isfinite(robot.lower), robot.lower, np.where(prism, -0.5, -math.pi))
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.where(prism, 0.5, math.pi))
    return rng.uniform(lo, hi, (n, robot.n))


def fd(robot, frame, q, h=1e-6):
    X = robot.pose(q, frame)
    J = np.zeros((6, robot.n))
    for i in range(robot.n):
        dq = np.zeros(robot.n)
        dq[i] = h
        Xp, Xm = robot.pose(q + dq, frame), robot.pose(q - dq, frame)
        J[:3, i] = (Xp[:3, 3] - Xm[:3, 3]) / (2 * h)
        J[3:, i] = vee((Xp[:3, :3] - Xm[:3, :3]) / (2 * h) @ X[:3, :3].T)
    return J


def fk_eq4_as_written(robot, q):
    """FK with the prismatic translation added in the parent frame, p = d + q η (the draft's
    garbled eq. 4 read literally), instead of p = d + q R_rpy η."""
    t = robot.tree
    qu = robot.q_urdf(q)
    X = np.empty((t.n_frames, 4, 4))
    X[0] = t.X0[0]
    for i in range(1, t.n_frames):
        Xl = t.X0[i].copy()
        k = t.qidx[i]
        if k >= 0:
            if t.jtype[i] == PRISMATIC:
                Xl[:3, 3] += qu[k] * t.axis[i]
            else:
                Xl = Xl @ joint_motion(int(t.jtype[i]), t.axis[i], float(qu[k]))
        X[i] = X[t.parent[i]] @ Xl
    return X


def report(name, robot, Q):
    arm = robot.arm
    rows = {}

    def upd(key, v):
        rows[key] = max(rows.get(key, 0.0), float(v))

    for q in Q:
        J_eef = fd(robot, arm.eef_frame, q)
        J_car = fd(robot, arm.car_frame, q)
        for which, Jfd in (("car5", J_car), ("car6", J_car), ("rcm", J_eef), ("all", J_eef)):
            cols = list(arm.indices(which))
            if not cols:
                continue
            Jg = robot.arm_jacobian(q, which, "geometric")
            Jl = robot.arm_jacobian(q, which, "literal")
            upd(f"geometric {which} vs FD", np.abs(Jg - Jfd[:, cols]).max())
            upd(f"literal {which} vs FD", np.abs(Jl - Jfd[:, cols]).max())
            upd(f"literal {which} vs FD, linear rows", np.abs(Jl[:3] - Jfd[:3, cols]).max())
            upd(f"literal {which} vs FD, angular rows", np.abs(Jl[3:] - Jfd[3:, cols]).max())
            if which in ("car6", "all"):
                n_c = len(arm.cartesian) + (which == "car6")
                kinds = [robot.joint_types[a] == "prismatic" for a in cols[:n_c]]
                for label, want in (("prismatic", True), ("revolute", False)):
                    sel = [c for c, kp in enumerate(kinds) if kp == want]
                    if sel:
                        upd(f"literal {which} vs FD, {label} Cartesian columns",
                            np.abs(Jl[:, sel] - Jfd[:, [cols[c] for c in sel]]).max())
        # eq. 10: Σ A[k, pitch] z_k versus z of the first pitch joint
        X = robot.fk(q)
        w = np.zeros(3)
        z_first = None
        for f in robot.tree.chain(arm.eef_frame):
            k = robot.tree.qidx[f]
            if k >= 0 and robot.coupling.A[k, arm.pitch] != 0.0:
                z = X[f, :3, :3] @ robot.tree.axis[f]
                w += robot.coupling.A[k, arm.pitch] * z
                z_first = z if z_first is None else z_first
        upd("eq. 10: |sum A z_k - z7|", np.linalg.norm(w - z_first))
        # wrist offset |p_eef - p_wr|
        wr = robot.tree.moving_frame[robot.joint_names.index(
            robot.actuated_joint_names[arm.wrist[0]])]
        upd("wrist offset |p_eef - p_wr| [m]", np.linalg.norm(X[arm.eef_frame, :3, 3]
                                                             - X[wr, :3, 3]))
        upd("|p_eef - p_car| [m]", np.linalg.norm(X[arm.eef_frame, :3, 3]
                                                  - X[arm.car_frame, :3, 3]))
        # eq. 4 as written
        Xw = fk_eq4_as_written(robot, q)
        upd("eq. 4 as written: eef position error [m]",
            np.linalg.norm(Xw[arm.eef_frame, :3, 3] - X[arm.eef_frame, :3, 3]))
    print(f"\n{name}: {len(Q)} random configurations within the limits")
    for k, v in rows.items():
        print(f"  {k:<45} {v:.3g}")


def rotation_error_formulas():
    print("\neq. 18: eta = vee(R - R^T)/2 = sin(theta) u;  |eta| and theta by arccos")
    u = np.array([1.0, 2.0, -2.0]) / 3.0
    for th in (1e-8, 1e-4, 0.5, math.pi / 2, 3.0, math.pi - 1e-6):
        R = exp_so3(th * u)
        eta = vee(R)
        th_acos = math.acos(min(1.0, max(-1.0, (np.trace(R) - 1) / 2)))
        print(f"  theta = {th:<12.6g} |eta| = {np.linalg.norm(eta):<10.3g} "
              f"arccos theta error = {abs(th_acos - th):.2g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        models = {"Arm V1.0 (bundled)": rcmarm.load_robot()}
        psm = ROOT / "tests" / "data" / "dvrk_psm" / "psm.toml"
        if psm.is_file():
            models["dVRK PSM"] = rcmarm.load_robot(psm)
    for name, robot in models.items():
        report(name, robot, sample(robot, rng, a.n))
    rotation_error_formulas()


if __name__ == "__main__":
    main()
