"""Joint coupling: ``q_urdf = A q + b`` (the design document's eq. 2).

``q`` is the actuated joint vector (tree order, mimic joints removed); ``q_urdf`` holds every
moving URDF joint in tree order. For Arm V1.0, A is the 13×11 matrix of eq. 2 with the
parallelogram column (1, −1, 1). Jacobians map through it: ``J = J_urdf A``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError, CouplingError
from .urdf import Mimic, RcmarmWarning, UrdfModel

__all__ = ["Coupling", "build_coupling", "collect_mimics", "ActuatedLimits", "actuated_limits"]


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

    @property
    def n(self) -> int:
        """Number of actuated joints (length of q)."""
        return len(self.actuated_joint_names)

    def check_q(self, q: ArrayLike) -> NDArray[np.float64]:
        """q as a float array of shape (n_act,), or :class:`ConfigurationError`."""
        n = self.n
        try:
            a = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            raise ConfigurationError(f"q must be {n} numbers, got {q!r}") from None
        if a.shape != (n,):
            raise ConfigurationError(f"expected q of shape ({n},) for the joints "
                                     f"{', '.join(self.actuated_joint_names)}; got shape "
                                     f"{a.shape}")
        if not np.all(np.isfinite(a)):
            bad = [self.actuated_joint_names[i] for i in np.flatnonzero(~np.isfinite(a))]
            raise ConfigurationError(f"q holds NaN or inf for joint(s) {', '.join(bad)}")
        return a

    def check_Q(self, Q: ArrayLike) -> NDArray[np.float64]:
        """A batch of configurations as a float array (N, n_act), or ConfigurationError."""
        n = self.n
        try:
            a = np.asarray(Q, dtype=float)
        except (TypeError, ValueError):
            raise ConfigurationError(f"Q must be an (N, {n}) array of numbers") from None
        if a.ndim != 2 or a.shape[1] != n:
            raise ConfigurationError(f"expected Q of shape (N, {n}); got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ConfigurationError("Q holds NaN or inf")
        return a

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
        src, gain, o = resolve(name)
        j = act_index[src]
        A[i, j], b[i], source[i], mult[i] = gain, o, j, gain
    for arr in (A, b, mult, source):
        arr.setflags(write=False)
    return Coupling(tuple(moving), tuple(actuated), A, b, source, mult)


def collect_mimics(urdf: UrdfModel, *extra: Mapping[str, Mimic] | None,
                   stacklevel: int = 2) -> dict[str, Mimic]:
    """The URDF's ``<mimic>`` tags, replaced or completed by the ``extra`` tables (an arm
    description's ``[coupling]``, applied in order), checked against the URDF's joints.

    A table entry that replaces a different ``<mimic>`` warns (:class:`RcmarmWarning`,
    attributed ``stacklevel`` frames up).

    Raises:
        CouplingError: a table names a joint the URDF lacks, or a joint mimics a fixed joint.
    """
    joints = {j.name: j for j in urdf.joints}
    mimics = {j.name: j.mimic for j in urdf.joints if j.mimic is not None}
    table: dict[str, Mimic] = {}
    for t in extra:
        table.update(t or {})
    for name, m in table.items():
        if name not in joints:
            raise CouplingError(f"coupling names joint {name!r}, which the URDF lacks "
                                f"(joints: {', '.join(joints)})")
        if name in mimics and mimics[name] != m:
            warnings.warn(f"coupling of {name!r} replaces its URDF <mimic> {mimics[name]}",
                          RcmarmWarning, stacklevel=stacklevel + 1)
        mimics[name] = m
    for name, m in mimics.items():
        if m.joint in joints and joints[m.joint].type == "fixed":
            raise CouplingError(f"joint {name!r} mimics the fixed joint {m.joint!r}")
    return mimics


@dataclass(frozen=True)
class ActuatedLimits:
    """Limits of the actuated joints (n_act,), read-only; ±inf where unbounded."""

    lower: NDArray[np.float64]  # [rad] or [m]
    upper: NDArray[np.float64]
    velocity: NDArray[np.float64]  # [rad/s] or [m/s]
    joint_types: tuple[str, ...]  # URDF type of each actuated joint


def actuated_limits(urdf: UrdfModel, coupling: Coupling) -> ActuatedLimits:
    """The URDF joints' limits mapped to their actuated sources (docs/kinematics.md §2).

    For URDF joint k with source a, multiplier m and offset b, ``lower_k <= m q_a + b <=
    upper_k`` bounds q_a (ends swapped when m < 0); the bounds of a are the intersection over
    the joints it drives, its velocity limit ``min_k velocity_k / |m|``.

    Raises:
        CouplingError: the intersection is empty.
    """
    joints = {j.name: j for j in urdf.joints}
    c = coupling
    n = c.n
    lo, hi, vel = np.full(n, -math.inf), np.full(n, math.inf), np.full(n, math.inf)
    for i, name in enumerate(c.urdf_joint_names):
        j, a, m, b = joints[name], c.source[i], c.multiplier[i], c.b[i]
        # The URDF joint's bounds map to its actuated source: lower <= m q + b <= upper.
        if m != 0.0:
            with np.errstate(over="ignore"):  # a tiny multiplier: the bound is ±inf
                l_, h_ = (j.lower - b) / m, (j.upper - b) / m
                vel_a = j.velocity / abs(m)
            if m < 0:
                l_, h_ = h_, l_
            lo[a], hi[a] = max(lo[a], l_), min(hi[a], h_)
            vel[a] = min(vel[a], vel_a)
    for a, name in enumerate(c.actuated_joint_names):
        if lo[a] > hi[a]:
            raise CouplingError(f"joint {name!r}: the limits of the joints coupled to it "
                                f"leave no range ({lo[a]} > {hi[a]})")
    for arr in (lo, hi, vel):
        arr.setflags(write=False)
    return ActuatedLimits(lo, hi, vel, tuple(joints[nm].type for nm in c.actuated_joint_names))
