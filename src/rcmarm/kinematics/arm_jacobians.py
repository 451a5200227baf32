"""The design document's named Jacobians J_car5, J_car6, J_rcm, J_all (eqs. 7–14).

``geometric`` is the FK-consistent form (what rcmarm uses); ``literal`` evaluates the draft's
equations as written, kept to show the deviations (docs/kinematics.md):

* eqs. 7–8 use ``[z × (p_car − p_i); z]`` for every joint; for a prismatic joint the column
  is ``[z; 0]``.
* eq. 10 writes the pitch rate as ``q7 ẑ7``; the coupled joints contribute
  ``Σ A[k,7] ẑ_k``, equal to ``ẑ7`` only when the parallelogram axes point the same way.
* eqs. 11–13 build ``B = [(p_rcm − p_wr)×][ẑ6 ẑ7 ẑ11]`` at the wrist origin ``p_wr`` but use
  it as the velocity of ``p_eef``; with a wrist offset the point must be ``p_eef``:
  ``B = [(p_rcm − p_eef)×][ẑ6 ẑ7 ẑ11]``.
* eq. 14 places J_car5, a Jacobian at ``p_car``, beside J_rcm at ``p_eef``; the Cartesian
  columns must be shifted to the end effector: ``v_eef = v_car + ω × (p_eef − p_car)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..exceptions import UnknownChoiceError
from ..model.arm import RcmArm
from ..model.coupling import Coupling
from ..model.tree import PRISMATIC, KinematicTree
from .jacobian import frame_jacobian

__all__ = ["arm_jacobian", "JACOBIAN_METHODS"]

#: The forms of the arm Jacobians (:meth:`rcmarm.Robot.arm_jacobian`'s ``method``).
JACOBIAN_METHODS = ("geometric", "literal")


def _coupled_axes(tree: KinematicTree, c: Coupling, X: NDArray[np.float64], eef: int):
    """For each actuated joint a, over the URDF joints k on the chain to ``eef`` that it drives:
    its summed coupled axis ``Σ A[k,a] ẑ_k``, the base-frame origin and axis of its first URDF
    joint there, and its geometric column at ``p = p_eef`` summed over the joints k,
    ``Σ A[k,a] [ẑ_k × (p − p_k); ẑ_k]`` (prismatic k: ``[ẑ_k; 0]``): rows (n, 6)."""
    n = c.n
    w = np.zeros((n, 3))
    origin = np.zeros((n, 3))
    first_axis = np.zeros((n, 3))
    col = np.zeros((n, 6))
    seen = np.zeros(n, dtype=bool)
    p = X[eef, :3, 3]
    for f in tree.chain(eef):
        k = tree.qidx[f]
        if k < 0:
            continue
        z = X[f, :3, :3] @ tree.axis[f]
        prism = tree.jtype[f] == PRISMATIC
        ck = np.concatenate([z, np.zeros(3)]) if prism else np.concatenate(
            [np.cross(z, p - X[f, :3, 3]), z])
        for a, m in c.terms[k]:  # every actuated joint that drives URDF joint k
            w[a] += m * z
            col[a] += m * ck
            if not seen[a]:
                seen[a] = True
                origin[a] = X[f, :3, 3]
                first_axis[a] = z
    return w, origin, first_axis, col


def _shift(J: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Move the reference point of a [v; ω] Jacobian by r: v' = v + ω × r."""
    out = J.copy()
    out[:3] += np.cross(J[3:].T, r).T
    return out


def arm_jacobian(tree: KinematicTree, coupling: Coupling, arm: RcmArm,
                 joint_types: Sequence[str], X: NDArray[np.float64], which: str,
                 method: str = "geometric") -> NDArray[np.float64]:
    """See :meth:`rcmarm.Robot.arm_jacobian`. ``X``: poses of all frames (n_frames, 4, 4);
    ``joint_types``: the URDF type of each actuated joint."""
    idx = arm.indices(which)  # validates `which`
    if method not in JACOBIAN_METHODS:
        raise UnknownChoiceError("arm Jacobian method", method, JACOBIAN_METHODS)
    p_car = X[arm.car_frame, :3, 3]
    p_eef = X[arm.eef_frame, :3, 3]
    p_rcm = X[arm.rcm_frame, :3, 3]

    def car(cols: tuple[int, ...]) -> NDArray[np.float64]:
        if method == "geometric":  # eqs. 7–8 with prismatic columns [z; 0]
            J = frame_jacobian(tree, coupling, X, arm.car_frame)
            return J[:, list(cols)]
        _, origin, z, _ = _coupled_axes(tree, coupling, X, arm.car_frame)
        J = np.zeros((6, len(cols)))
        for c_, a in enumerate(cols):  # eq. 7 as written: every column as if revolute
            J[:3, c_] = np.cross(z[a], p_car - origin[a])
            J[3:, c_] = z[a]
        return J

    if which in ("car5", "car6"):
        return car(idx)

    w, origin, first, col = _coupled_axes(tree, coupling, X, arm.eef_frame)
    if method == "literal":
        w = w.copy()
        w[arm.pitch] = first[arm.pitch]  # eq. 10: q7 ẑ7
        p_wr = origin[arm.wrist[0]] if arm.wrist else p_eef
        lever = p_rcm - p_wr  # eq. 11 evaluated at the wrist origin
    else:
        lever = p_rcm - p_eef
    J = np.zeros((6, len(arm.spherical)))
    for c_, a in enumerate(arm.spherical):
        if a == arm.insertion:
            J[:3, c_] = w[a]  # eq. 10: v_rcm = q̇_ins ẑ10
        elif a in (arm.roll, arm.pitch, arm.instrument_roll):
            J[:3, c_] = np.cross(lever, w[a])  # B = [(p_rcm − p)×] ẑ (eq. 11)
            J[3:, c_] = w[a]
        elif method == "geometric":  # wrist joints, eq. 12 summed over their URDF joints
            J[:, c_] = col[a]  # (several for a joint of a differential wrist)
        else:  # wrist joints, eq. 12
            if joint_types[a] == "prismatic":
                J[:3, c_] = w[a]
            else:
                J[:3, c_] = np.cross(w[a], p_eef - origin[a])
                J[3:, c_] = w[a]
    if which == "rcm":
        return J
    Jc = car(arm.cartesian)
    if method == "geometric":
        Jc = _shift(Jc, p_eef - p_car)
    return np.hstack([Jc, J])

