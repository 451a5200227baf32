"""Joint coupling: ``q_urdf = A q + b`` (the design document's eq. 2).

``q`` is the actuated joint vector (tree order, mimic joints removed); ``q_urdf`` holds every
moving URDF joint in tree order. For Arm V1.0, A is the 13×11 matrix of eq. 2 with the
parallelogram column (1, −1, 1). Jacobians map through it: ``J = J_urdf A``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..exceptions import CouplingError
from .urdf import Mimic

__all__ = ["Coupling", "build_coupling"]


@dataclass(frozen=True)
class Coupling:
    """The linear map from actuated to URDF joint values.

    Attributes:
        urdf_joint_names: the moving URDF joints, tree order (n_urdf,).
        actuated_joint_names: the independent joints, tree order (n_act,).
        A: (n_urdf, n_act) coupling matrix.
        b: (n_urdf,) offsets.
        source: for each URDF joint, the index of its actuated source joint.
        multiplier: (n_urdf,) ``A[i, source[i]]``.
    """

    urdf_joint_names: tuple[str, ...]
    actuated_joint_names: tuple[str, ...]
    A: NDArray[np.float64]
    b: NDArray[np.float64]
    source: NDArray[np.intp]
    multiplier: NDArray[np.float64]

    @property
    def is_identity(self) -> bool:
        return self.A.shape[0] == self.A.shape[1] and not np.any(self.b)

    def to_urdf(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """``q_urdf = A q + b`` for q of shape (n_act,) or (N, n_act)."""
        return q[..., self.source] * self.multiplier + self.b

    def mimics(self) -> dict[str, Mimic]:
        """The coupled (non-actuated) URDF joints as ``Mimic`` records of their actuated source."""
        out = {}
        for i, name in enumerate(self.urdf_joint_names):
            src = self.actuated_joint_names[self.source[i]]
            if src != name:
                out[name] = Mimic(src, float(self.multiplier[i]), float(self.b[i]))
        return out


def build_coupling(moving_joints: Sequence[str], mimics: Mapping[str, Mimic]) -> Coupling:
    """Resolve mimic relations (a mimic of a mimic resolves to its source) into A and b.

    Raises:
        CouplingError: the source is not a moving joint, a joint mimics itself, or mimics
            form a cycle.
    """
    moving = list(moving_joints)
    index = {n: i for i, n in enumerate(moving)}
    for name, m in mimics.items():
        if name not in index:
            raise CouplingError(f"coupled joint {name!r} is not a moving joint of the robot")
        if m.joint not in index:
            raise CouplingError(f"joint {name!r} mimics {m.joint!r}, which is not a moving joint "
                                f"of the robot (moving joints: {', '.join(moving)})")
        if m.joint == name:
            raise CouplingError(f"joint {name!r} mimics itself")
        if not np.isfinite(m.multiplier) or not np.isfinite(m.offset):
            raise CouplingError(f"joint {name!r}: mimic multiplier/offset must be finite")

    def resolve(name: str) -> tuple[str, float, float]:
        mult, off, seen = 1.0, 0.0, [name]
        cur = name
        while cur in mimics:
            m = mimics[cur]
            # q_cur = m.mult * q_src + m.off, and q_name = mult * q_cur + off
            off += mult * m.offset
            mult *= m.multiplier
            cur = m.joint
            if cur in seen:
                raise CouplingError("mimic cycle: " + " -> ".join([*seen, cur]))
            seen.append(cur)
        return cur, mult, off

    actuated = [n for n in moving if n not in mimics]
    act_index = {n: i for i, n in enumerate(actuated)}
    n_u, n_a = len(moving), len(actuated)
    A = np.zeros((n_u, n_a))
    b = np.zeros(n_u)
    source = np.zeros(n_u, dtype=np.intp)
    mult = np.zeros(n_u)
    for i, name in enumerate(moving):
        src, m, o = resolve(name)
        j = act_index[src]
        A[i, j], b[i], source[i], mult[i] = m, o, j, m
    for arr in (A, b, mult, source):
        arr.setflags(write=False)
    return Coupling(tuple(moving), tuple(actuated), A, b, source, mult)
