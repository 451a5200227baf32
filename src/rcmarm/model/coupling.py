"""Joint coupling: ``q_urdf = A q + b`` (the design document's eq. 2).

``q`` is the actuated joint vector (tree order, coupled joints removed); ``q_urdf`` holds every
moving URDF joint in tree order. For Arm V1.0, A is the 13×11 matrix of eq. 2 with the
parallelogram column (1, −1, 1). Jacobians map through it: ``J = J_urdf A``.

A coupled URDF joint follows one actuated source (a ``<mimic>``, :class:`Mimic`) or a linear
combination of several (a differential or cable-coupled wrist, :class:`LinearCoupling`): a row of
A with one entry, or with several.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError, CouplingError
from .urdf import Mimic, RcmarmWarning, UrdfModel

__all__ = ["Coupling", "LinearCoupling", "build_coupling", "collect_mimics", "ActuatedLimits",
           "actuated_limits"]


@dataclass(frozen=True)
class LinearCoupling:
    """A URDF joint driven by several actuated joints: ``q_this = Σ m_i · q_joint_i + offset``.

    ``terms``: ``(joint, multiplier)`` pairs; each joint must be actuated (not coupled itself),
    named once. The arm description's ``Joint = { terms = [{ joint = "a", multiplier = 1.0 },
    ...], offset = 0.0 }``.
    """

    terms: tuple[tuple[str, float], ...]
    offset: float = 0.0

    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(j for j, _ in self.terms)

    def __str__(self) -> str:
        """``1·a - 0.5·b + 0.1``."""
        parts = [f"{m:g}·{j}" if i == 0 else f"{'-' if m < 0 else '+'} {abs(m):g}·{j}"
                 for i, (j, m) in enumerate(self.terms)]
        if self.offset:
            parts.append(f"{'-' if self.offset < 0 else '+'} {abs(self.offset):g}")
        return " ".join(parts)


#: What a coupled URDF joint follows: one source (a mimic) or a combination of several.
JointCoupling = Mimic | LinearCoupling


@dataclass(frozen=True)
class Coupling:
    """The linear map from actuated to URDF joint values.

    Attributes:
        urdf_joint_names: the moving URDF joints, tree order (n_urdf,).
        actuated_joint_names: the independent joints, tree order (n_act,).
        A: (n_urdf, n_act) coupling matrix.
        b: (n_urdf,) offsets.
        terms: for each URDF joint, its ``(actuated index, multiplier)`` pairs: one for an
            actuated or a one-source joint (a mimic, even with multiplier 0), several for a
            multi-source joint (:class:`LinearCoupling`). The general view: use it (or A).
        source: for each one-source URDF joint, the index of its actuated source; −1 for a
            multi-source joint.
        multiplier: (n_urdf,) ``A[i, source[i]]`` for a one-source joint; NaN for a
            multi-source joint.
    """

    urdf_joint_names: tuple[str, ...]
    actuated_joint_names: tuple[str, ...]
    A: NDArray[np.float64]
    b: NDArray[np.float64]
    source: NDArray[np.intp]
    multiplier: NDArray[np.float64]
    terms: tuple[tuple[tuple[int, float], ...], ...]

    @property
    def is_identity(self) -> bool:
        return self.A.shape[0] == self.A.shape[1] and not np.any(self.b)

    @property
    def n(self) -> int:
        """Number of actuated joints (length of q)."""
        return len(self.actuated_joint_names)

    @cached_property
    def one_source(self) -> bool:
        """True when every URDF joint follows one actuated joint (no multi-source joint)."""
        return bool(np.all(self.source >= 0))

    def sources(self, k: int) -> tuple[int, ...]:
        """The actuated joints (indices) that drive URDF joint ``k``."""
        return tuple(a for a, _ in self.terms[k])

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
        if self.one_source:  # a gather: one product per URDF joint
            return q[..., self.source] * self.multiplier + self.b
        return q @ self.A.T + self.b

    def mimics(self) -> dict[str, JointCoupling]:
        """The coupled (non-actuated) URDF joints: a ``Mimic`` of the actuated source for a
        one-source joint, a ``LinearCoupling`` of the actuated joints for a multi-source one."""
        out: dict[str, JointCoupling] = {}
        names = self.actuated_joint_names
        for i, name in enumerate(self.urdf_joint_names):
            if self.source[i] < 0:
                out[name] = LinearCoupling(tuple((names[a], m) for a, m in self.terms[i]),
                                           float(self.b[i]))
                continue
            src = names[self.source[i]]
            if src != name:
                out[name] = Mimic(src, float(self.multiplier[i]), float(self.b[i]))
        return out


def build_coupling(moving_joints: Sequence[str], mimics: Mapping[str, JointCoupling]
                   ) -> Coupling:
    """Resolve the coupled joints into A and b: a mimic of a mimic resolves to its source by
    composition; a :class:`LinearCoupling` sums its terms, each an actuated joint (a mimic of
    a multi-source joint composes with it).

    Raises:
        CouplingError: a source is not a moving joint, a joint mimics itself, mimics form a
            cycle, a term names a coupled joint or a joint twice, a multiplier or an offset is
            not finite, a combination has no terms.
    """
    moving = list(moving_joints)
    index = {n: i for i, n in enumerate(moving)}
    for name, m in mimics.items():
        if name not in index:
            raise CouplingError(f"coupled joint {name!r} is not a moving joint of the robot")
        if isinstance(m, LinearCoupling):
            _check_terms(name, m, index, mimics)
            continue
        if m.joint not in index:
            raise CouplingError(f"joint {name!r} mimics {m.joint!r}, which is not a moving joint "
                                f"of the robot (moving joints: {', '.join(moving)})")
        if m.joint == name:
            raise CouplingError(f"joint {name!r} mimics itself")
        if not np.isfinite(m.multiplier) or not np.isfinite(m.offset):
            raise CouplingError(f"joint {name!r}: mimic multiplier/offset must be finite")

    actuated = [n for n in moving if n not in mimics]
    act_index = {n: i for i, n in enumerate(actuated)}

    def resolve(name: str) -> tuple[tuple[tuple[int, float], ...], float]:
        """(actuated index, multiplier) terms and the offset of URDF joint ``name``."""
        mult, off, seen = 1.0, 0.0, [name]
        cur = name
        while cur in mimics:
            m = mimics[cur]
            if isinstance(m, LinearCoupling):  # its terms are actuated joints: the chain ends
                # q_name = mult * (Σ m_t q_t + m.offset) + off
                return (tuple(sorted((act_index[j], mult * mt) for j, mt in m.terms)),
                        off + mult * m.offset)
            # q_cur = m.mult * q_src + m.off, and q_name = mult * q_cur + off
            off += mult * m.offset
            mult *= m.multiplier
            cur = m.joint
            if cur in seen:
                raise CouplingError("mimic cycle: " + " -> ".join([*seen, cur]))
            seen.append(cur)
        return ((act_index[cur], mult),), off

    n_u, n_a = len(moving), len(actuated)
    A = np.zeros((n_u, n_a))
    b = np.zeros(n_u)
    source = np.full(n_u, -1, dtype=np.intp)
    mult = np.full(n_u, math.nan)
    terms = []
    for i, name in enumerate(moving):
        t, b[i] = resolve(name)
        terms.append(t)
        for j, gain in t:
            A[i, j] = gain
        if len(t) == 1:
            source[i], mult[i] = t[0]
    for arr in (A, b, mult, source):
        arr.setflags(write=False)
    return Coupling(tuple(moving), tuple(actuated), A, b, source, mult, tuple(terms))


def _check_terms(name: str, m: LinearCoupling, index: Mapping[str, int],
                 mimics: Mapping[str, JointCoupling]) -> None:
    """A combination's terms: actuated joints of the robot, each once, finite numbers."""
    if not m.terms:
        raise CouplingError(f"joint {name!r}: a coupling with terms needs at least one term")
    seen: set[str] = set()
    for j, mt in m.terms:
        if j == name:
            raise CouplingError(f"joint {name!r}: a term names the joint itself")
        if j not in index:
            raise CouplingError(f"joint {name!r}: the term {j!r} is not a moving joint of the "
                                f"robot (moving joints: {', '.join(index)})")
        if j in mimics:
            raise CouplingError(f"joint {name!r}: the term {j!r} is a coupled joint (it follows "
                                f"{_describe(mimics[j])}); a term must name an actuated joint, "
                                "so chains and cycles of combinations are refused: write the "
                                "combination of actuated joints")
        if j in seen:
            raise CouplingError(f"joint {name!r}: the term {j!r} is named twice")
        seen.add(j)
        if isinstance(mt, bool) or not math.isfinite(mt):
            raise CouplingError(f"joint {name!r}: the multiplier of {j!r} must be a finite "
                                f"number, got {mt!r}")
    if isinstance(m.offset, bool) or not math.isfinite(m.offset):
        raise CouplingError(f"joint {name!r}: the offset must be a finite number, got "
                            f"{m.offset!r}")


def _describe(m: JointCoupling) -> str:
    """``-1·J7 + 0.1`` (a mimic) or the terms of a combination."""
    if isinstance(m, LinearCoupling):
        return str(m)
    return str(LinearCoupling(((m.joint, m.multiplier),), m.offset))


def collect_mimics(urdf: UrdfModel, *extra: Mapping[str, JointCoupling] | None,
                   stacklevel: int = 2) -> dict[str, JointCoupling]:
    """The URDF's ``<mimic>`` tags, replaced or completed by the ``extra`` tables (an arm
    description's ``[coupling]``, applied in order), checked against the URDF's joints.

    A table entry that replaces a different ``<mimic>`` warns (:class:`RcmarmWarning`,
    attributed ``stacklevel`` frames up).

    Raises:
        CouplingError: a table names a joint the URDF lacks, or a joint follows a fixed joint.
    """
    joints = {j.name: j for j in urdf.joints}
    mimics: dict[str, JointCoupling] = {j.name: j.mimic for j in urdf.joints
                                        if j.mimic is not None}
    table: dict[str, JointCoupling] = {}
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
        for src in (m.joints if isinstance(m, LinearCoupling) else (m.joint,)):
            if src in joints and joints[src].type == "fixed":
                raise CouplingError(f"joint {name!r} mimics the fixed joint {src!r}")
    return mimics


@dataclass(frozen=True)
class ActuatedLimits:
    """Limits of the actuated joints (n_act,), read-only; ±inf where unbounded."""

    lower: NDArray[np.float64]  # [rad] or [m]
    upper: NDArray[np.float64]
    velocity: NDArray[np.float64]  # [rad/s] or [m/s]
    joint_types: tuple[str, ...]  # URDF type of each actuated joint


def actuated_limits(urdf: UrdfModel, coupling: Coupling, *, stacklevel: int = 2
                    ) -> ActuatedLimits:
    """The URDF joints' limits mapped to their actuated sources (docs/kinematics.md §2).

    For URDF joint k with source a, multiplier m and offset b, ``lower_k <= m q_a + b <=
    upper_k`` bounds q_a (ends swapped when m < 0); the bounds of a are the intersection over
    the joints it drives, its velocity limit ``min_k velocity_k / |m|``.

    A joint driven by several actuated joints bounds their combination, which limits on each
    q_a cannot express exactly: it is mapped conservatively by :func:`_share_limits` (each of
    its r sources gets 1/r of the joint's range about q0 = 0 clipped to the other limits, and
    1/r of its velocity), or not at all when q0 is outside its range; a
    :class:`RcmarmWarning` (attributed ``stacklevel`` frames up) names those joints.

    Raises:
        CouplingError: the intersection is empty.
    """
    joints = {j.name: j for j in urdf.joints}
    c = coupling
    n = c.n
    lo, hi, vel = np.full(n, -math.inf), np.full(n, math.inf), np.full(n, math.inf)
    multi: list[int] = []  # URDF joints driven by several actuated joints: mapped below
    for i, name in enumerate(c.urdf_joint_names):
        t = [(a_, m_) for a_, m_ in c.terms[i] if m_ != 0.0]
        if len(t) > 1:
            multi.append(i)
            continue
        j, b = joints[name], c.b[i]
        a, m = t[0] if t else (0, 0.0)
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
    if multi:
        _share_limits(urdf, c, multi, lo, hi, vel, stacklevel + 1)
    for arr in (lo, hi, vel):
        arr.setflags(write=False)
    return ActuatedLimits(lo, hi, vel, tuple(joints[nm].type for nm in c.actuated_joint_names))


def _share_limits(urdf: UrdfModel, c: Coupling, multi: Sequence[int], lo: NDArray[np.float64],
                  hi: NDArray[np.float64], vel: NDArray[np.float64], stacklevel: int) -> None:
    """Conservative limits for the multi-source URDF joints ``multi``, applied in place.

    Joint k = Σ_t m_t q_t + b with r sources and limits [l, u]: at q0 (zeros clipped to
    ``lo``, ``hi``) it is at v0; each source may move by 1/r of the room on either side,
    ``m_t (q_t − q0_t) ∈ [−(v0 − l)/r, (u − v0)/r]``, so that every q in the box keeps the
    joint within [l, u]; its velocity ``|m_t| |q̇_t| <= velocity_k / r``. The boxes all hold
    q0, so they never leave an empty range. A joint outside its range at q0 keeps only the
    velocity limit.
    """
    joints = {j.name: j for j in urdf.joints}
    q0 = np.clip(np.zeros(c.n), lo, hi)
    shared: list[str] = []
    skipped: list[str] = []
    for i in multi:
        name = c.urdf_joint_names[i]
        j = joints[name]
        t = [(a, m) for a, m in c.terms[i] if m != 0.0]
        r = len(t)
        v0 = float(sum(m * q0[a] for a, m in t) + c.b[i])
        inside = j.lower <= v0 <= j.upper
        with np.errstate(over="ignore", divide="ignore"):
            for a, m in t:
                vel[a] = min(vel[a], j.velocity / (r * abs(m)))
                if not inside:
                    continue
                d_lo, d_hi = -(v0 - j.lower) / (r * m), (j.upper - v0) / (r * m)
                if m < 0:
                    d_lo, d_hi = d_hi, d_lo
                lo[a], hi[a] = max(lo[a], q0[a] + d_lo), min(hi[a], q0[a] + d_hi)
        srcs = ", ".join(c.actuated_joint_names[a] for a, _ in t)
        (shared if inside else skipped).append(f"{name!r} ({srcs})")
    msg = []
    if shared:
        msg.append(f"the limits of {', '.join(shared)} bound a combination of actuated "
                   "joints: mapped conservatively (each source gets an equal share of the "
                   "joint's range about q = 0 and of its velocity limit), so the joint may not "
                   "reach the ends of its range")
    if skipped:
        msg.append(f"the position limits of {', '.join(skipped)} are not mapped to the actuated "
                   "joints (q = 0 is outside them); only their velocity limits are")
    warnings.warn("; ".join(msg) + " (docs/kinematics.md §2)", RcmarmWarning,
                  stacklevel=stacklevel + 1)
