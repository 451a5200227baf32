"""Compare two models of the same arm (a URDF and a DH table, two URDF versions...).

:func:`compare_models` finds what relates them:

    T_a(q_a) ≈ X_base · T_b(q_b) · X_tool,      q_b[j] = sign[j] · q_a[j] + offset[j]

for the end-effector (or tip) frames of robots A and B, the joints being matched by their order
along each chain from the base to that frame: per joint a sign (±1, a mirrored convention) and
a zero offset, a fixed base transform ``X_base`` (B's base frame in A's) and a fixed tool
transform ``X_tool`` (A's frame in B's), fitted by least squares over sampled configurations
(scipy.optimize). The residuals say how well the two models agree once those are applied.

The robots are anything with :class:`rcmarm.Robot`'s public methods (this module computes no
kinematics of its own, and imports none).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..exceptions import ModelMismatchError as ModelMismatchError

__all__ = ["compare_models", "ModelComparison", "JointMatch", "Alternative",
           "ModelMismatchError"]

#: [m] the length that weighs an angle [rad] against a distance in the fit (1 mrad ~ 0.1 mm).
LENGTH_SCALE = 0.1
#: regularisation of the offsets [m/rad, m/m]: a base or tool transform can absorb the offset
#: of the first or last joint (about or along its axis). A first fit pulls the offsets to 0
#: with the stronger weight, so that such an offset is reported as 0 and the transform takes it;
#: the final fit keeps the weak one (its bias on the fit: below 1e-9 m).
_OFFSET_PULL = 1e-3
_OFFSET_WEIGHT = 1e-6
#: sign patterns fitted in full (the best by the joint directions' agreement).
_CANDIDATES = 8
#: among equivalent fits, those whose joint ranges match A's within this (a fraction of the
#: ranges) of the best match are kept; of those the fewest mirrored joints wins.
_OVERLAP_SLACK = 0.05


class _Robot(Protocol):  # what compare_models reads of a robot (rcmarm.Robot has it)
    arm: Any
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    joint_types: tuple[str, ...]
    coupling: Any
    name: str

    @property
    def frame_names(self) -> tuple[str, ...]: ...
    @property
    def actuated_joint_names(self) -> tuple[str, ...]: ...
    @property
    def joint_names(self) -> tuple[str, ...]: ...
    @property
    def home(self) -> NDArray[np.float64]: ...
    @property
    def n_frames(self) -> int: ...
    def frame_id(self, name: str | int) -> int: ...
    def chain_joints(self, frame: str | int) -> tuple[str, ...]: ...
    def fk_batch(self, Q: Any, frame: str | int | None = None) -> NDArray[np.float64]: ...
    def jacobian(self, q: Any, frame: str | int) -> NDArray[np.float64]: ...


@dataclass(frozen=True)
class JointMatch:
    """One matched joint pair: ``q_b = sign · q_a + offset``.

    ``lower_b``, ``upper_b`` are B's limits written in A's joint value (``(q_b − offset) /
    sign``), beside A's own ``lower_a``, ``upper_a``.
    """

    joint_a: str
    joint_b: str
    type: str  # "revolute" | "prismatic"
    sign: int
    offset: float  # [rad] or [m]
    lower_a: float
    upper_a: float
    lower_b: float
    upper_b: float


@dataclass(frozen=True)
class Alternative:
    """Another fit as good as the chosen one (a symmetry of the arm): its joints (signs,
    offsets), its base and tool transforms, and its residuals over the fitted samples."""

    joints: tuple[JointMatch, ...]
    X_base: NDArray[np.float64]
    X_tool: NDArray[np.float64]
    max_position: float
    max_angle: float


@dataclass
class _Candidate:
    s: NDArray[np.float64]
    x: NDArray[np.float64]
    cost: float
    max_position: float
    max_angle: float
    flips: int
    overlap: float


def _b_in_a(s: NDArray[np.float64], o: NDArray[np.float64], lo_b: NDArray[np.float64],
            hi_b: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """B's joint range [lo_b, hi_b] in A's joint values, q_a = (q_b - o) / s."""
    with np.errstate(invalid="ignore"):
        a, b = (lo_b - o) / s, (hi_b - o) / s
    return np.minimum(a, b), np.maximum(a, b)


def _overlap(lo_a: NDArray[np.float64], hi_a: NDArray[np.float64], lo_b: NDArray[np.float64],
             hi_b: NDArray[np.float64]) -> float:
    """Mean over the joints bounded in both models of |A's range ∩ B's| / |A's range ∪ B's|."""
    ok = np.isfinite(lo_a) & np.isfinite(hi_a) & np.isfinite(lo_b) & np.isfinite(hi_b)
    if not np.any(ok):
        return 0.0
    inter = np.clip(np.minimum(hi_a, hi_b) - np.maximum(lo_a, lo_b), 0.0, None)[ok]
    union = (np.maximum(hi_a, hi_b) - np.minimum(lo_a, lo_b))[ok]
    return float(np.mean(inter / np.maximum(union, 1e-300)))


@dataclass(frozen=True)
class ModelComparison:
    """Result of :func:`compare_models` (lengths in m, angles in rad).

    Attributes:
        frame_a, frame_b: the compared frames. joints: the matched joints, base first.
        X_base: (4, 4) pose of B's base frame in A's base frame. X_tool: (4, 4) pose of
        ``frame_a`` in ``frame_b``. max_position, rms_position, max_angle, rms_angle: the
        residuals of ``T_a`` against ``X_base T_b X_tool`` over ``n_samples`` fresh
        configurations (not those fitted), drawn within both models' limits.
        alternatives: other fits as good (the arm's symmetries: the kinematics alone cannot
        choose); the chosen fit is the one whose joint ranges best match A's, then the one
        with the fewest mirrored joints.
    """

    name_a: str
    name_b: str
    frame_a: str
    frame_b: str
    joints: tuple[JointMatch, ...]
    X_base: NDArray[np.float64]
    X_tool: NDArray[np.float64]
    max_position: float
    rms_position: float
    max_angle: float
    rms_angle: float
    n_samples: int
    alternatives: tuple[Alternative, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (lengths in m, angles in rad; ``null`` for an unbounded limit)."""
        def lim(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        def pose(X: NDArray[np.float64]) -> dict[str, Any]:
            rv = Rotation.from_matrix(X[:3, :3]).as_rotvec()
            return {"matrix": [[float(v) for v in r] for r in X],
                    "translation": [float(v) for v in X[:3, 3]],
                    "rotation_vector": [float(v) for v in rv],
                    "angle": float(np.linalg.norm(rv))}

        def joints(js: tuple[JointMatch, ...]) -> list[dict[str, Any]]:
            return [{"joint_a": j.joint_a, "joint_b": j.joint_b, "type": j.type,
                     "sign": j.sign, "offset": j.offset,
                     "limits_a": [lim(j.lower_a), lim(j.upper_a)],
                     "limits_b_in_a": [lim(j.lower_b), lim(j.upper_b)]} for j in js]

        return {
            "model_a": self.name_a, "model_b": self.name_b,
            "frame_a": self.frame_a, "frame_b": self.frame_b,
            "joints": joints(self.joints),
            "base": pose(self.X_base), "tool": pose(self.X_tool),
            "residual": {"max_position": self.max_position, "rms_position": self.rms_position,
                         "max_angle": self.max_angle, "rms_angle": self.rms_angle,
                         "n_samples": self.n_samples},
            "alternatives": [{"joints": joints(a.joints), "base": pose(a.X_base),
                              "tool": pose(a.X_tool), "max_position": a.max_position,
                              "max_angle": a.max_angle} for a in self.alternatives],
        }


def _default_frame(robot: _Robot, n_joints: int | None = None) -> str:
    """The arm's tip frame, else its end effector. Without an arm description: the most
    distal frame (the most moving joints between it and the root), or with ``n_joints`` the
    most distal one driven by that many joints (so that a tool tip is preferred to a jaw
    beside it); the last such in tree order."""
    arm = robot.arm
    if arm is not None:
        f = arm.tip_frame if arm.tip_frame is not None else arm.eef_frame
        return robot.frame_names[f]
    depth = [len(_chain(robot, robot.frame_names[i])) for i in range(robot.n_frames)]
    want = max(depth) if n_joints is None or n_joints not in depth else n_joints
    return robot.frame_names[max(i for i, d in enumerate(depth) if d == want)]


def _chain(robot: _Robot, frame: str) -> list[int]:
    """Actuated joints driving the chain to ``frame`` (through the coupling matrix A), in
    chain order."""
    names = robot.joint_names
    A = np.asarray(robot.coupling.A)
    out: list[int] = []
    for j in robot.chain_joints(frame):
        for a in np.flatnonzero(A[names.index(j)]):
            if int(a) not in out:
                out.append(int(a))
    return out


def _box(robot: _Robot, idx: list[int]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sampling box of joints ``idx``: the limits, or ±π rad / ±0.1 m where unbounded."""
    lo = np.array([robot.lower[i] for i in idx], dtype=float)
    hi = np.array([robot.upper[i] for i in idx], dtype=float)
    prism = np.array([robot.joint_types[i] == "prismatic" for i in idx], dtype=bool)
    span = np.where(prism, 0.1, math.pi)
    return np.where(np.isfinite(lo), lo, -span), np.where(np.isfinite(hi), hi, span)


def _kabsch(P: NDArray[np.float64], Q: NDArray[np.float64]
            ) -> tuple[NDArray[np.float64], float]:
    """Rotation R minimising Σ |P_i − R Q_i|², and that sum."""
    H = Q.T @ P
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(Vt.T @ U.T))) or 1.0])
    R = Vt.T @ D @ U.T
    return R, float(np.sum((P - Q @ R.T) ** 2))


def _directions(robot: _Robot, q: NDArray[np.float64], frame: str, idx: list[int]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit joint directions (axis of a revolute joint, motion of a prismatic one) at ``q``:
    in the base frame and in ``frame``, rows in ``idx`` order."""
    J = robot.jacobian(q, frame)
    R = robot.fk_batch(q[None], frame)[0, :3, :3]
    u = np.array([J[3:, i] if robot.joint_types[i] != "prismatic" else J[:3, i] for i in idx])
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    return u, u @ R


def compare_models(robot_a: _Robot, robot_b: _Robot, frame_a: str | None = None,
                   frame_b: str | None = None, n_samples: int = 60, seed: int = 0,
                   signs: Sequence[int] | None = None) -> ModelComparison:
    """Fit per-joint signs and zero offsets and fixed base and tool transforms relating two
    models of the same arm (see the module docstring), and measure what is left.

    Args:
        robot_a, robot_b: the two models (:class:`rcmarm.Robot`).
        frame_a, frame_b: the frames to align; default the arm's tip frame, else its end
            effector, else the most distal frame.
        n_samples: configurations fitted, and as many fresh ones for the residuals.
        seed: of the random configurations.
        signs: the joint signs (±1 per matched joint), to impose them instead of searching.

    Raises:
        ModelMismatchError: the chains have different numbers or types of joints.
        FrameNotFoundError: an unknown frame.
    """
    if n_samples < 4:
        raise ModelMismatchError(f"n_samples must be at least 4, got {n_samples}")
    if frame_a is None and frame_b is None and robot_a.arm is None and robot_b.arm is not None:
        frame_b = _default_frame(robot_b)
    if frame_a is not None or frame_b is None:
        fa = robot_a.frame_names[robot_a.frame_id(frame_a if frame_a is not None
                                                   else _default_frame(robot_a))]
        ia = _chain(robot_a, fa)
        fb = robot_b.frame_names[robot_b.frame_id(frame_b if frame_b is not None
                                                   else _default_frame(robot_b, len(ia)))]
        ib = _chain(robot_b, fb)
    else:  # B's frame is given (or B is the described arm): A's default follows it
        fb = robot_b.frame_names[robot_b.frame_id(frame_b)]
        ib = _chain(robot_b, fb)
        fa = robot_a.frame_names[robot_a.frame_id(_default_frame(robot_a, len(ib)))]
        ia = _chain(robot_a, fa)
    na_names = [robot_a.actuated_joint_names[i] for i in ia]
    nb_names = [robot_b.actuated_joint_names[i] for i in ib]
    if len(ia) != len(ib):
        raise ModelMismatchError(
            f"the chains have different joint counts: {len(ia)} to {fa!r} in A "
            f"({', '.join(na_names) or '-'}), {len(ib)} to {fb!r} in B "
            f"({', '.join(nb_names) or '-'})")
    if not ia:
        raise ModelMismatchError(f"no moving joint between the base and {fa!r}")
    ta = ["prismatic" if robot_a.joint_types[i] == "prismatic" else "revolute" for i in ia]
    tb = ["prismatic" if robot_b.joint_types[i] == "prismatic" else "revolute" for i in ib]
    for k, (kind_a, kind_b) in enumerate(zip(ta, tb, strict=True)):
        if kind_a != kind_b:
            raise ModelMismatchError(f"joint {k + 1} along the chains: A's {na_names[k]!r} is "
                                     f"{kind_a}, B's {nb_names[k]!r} is {kind_b}")
    n = len(ia)
    prism = np.array([t == "prismatic" for t in ta])
    rng = np.random.default_rng(seed)
    lo_a, hi_a = _box(robot_a, ia)
    lo_b, hi_b = _box(robot_b, ib)
    qa_home, qb_home = robot_a.home, robot_b.home

    def full(robot: _Robot, home: NDArray[np.float64], idx: list[int],
             Q: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.tile(home, (Q.shape[0], 1))
        out[:, idx] = Q
        return out

    def pose_a(Q: NDArray[np.float64]) -> NDArray[np.float64]:
        return robot_a.fk_batch(full(robot_a, qa_home, ia, Q), fa)

    def pose_b(Q: NDArray[np.float64]) -> NDArray[np.float64]:
        return robot_b.fk_batch(full(robot_b, qb_home, ib, Q), fb)

    def unpack(x: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        X, Y = np.eye(4), np.eye(4)
        X[:3, :3] = Rotation.from_rotvec(x[0:3]).as_matrix()
        X[:3, 3] = x[3:6]
        Y[:3, :3] = Rotation.from_rotvec(x[6:9]).as_matrix()
        Y[:3, 3] = x[9:12]
        return X, Y, x[12:]

    def errors(x: NDArray[np.float64], s: NDArray[np.float64], QA: NDArray[np.float64],
               TA: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        X, Y, o = unpack(x)
        T = X @ pose_b(QA * s + o) @ Y
        dp = T[:, :3, 3] - TA[:, :3, 3]
        dr = Rotation.from_matrix(np.swapaxes(TA[:, :3, :3], 1, 2) @ T[:, :3, :3]).as_rotvec()
        return dp, dr

    def residual(x, s, QA, TA, w):
        dp, dr = errors(x, s, QA, TA)
        return np.concatenate([dp.ravel(), LENGTH_SCALE * dr.ravel(), w * x[12:]])

    def fit(s: NDArray[np.float64], x0: NDArray[np.float64], QA: NDArray[np.float64],
            TA: NDArray[np.float64], w: float) -> NDArray[np.float64]:
        r = least_squares(residual, x0, args=(s, QA, TA, w), method="lm", xtol=1e-15,
                          ftol=1e-15, gtol=1e-15, max_nfev=200 * (13 + n))
        return np.asarray(r.x)

    def wrap(x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Revolute offsets into [-pi, pi)."""
        x = x.copy()
        o = x[12:]
        o[~prism] = (o[~prism] + math.pi) % (2 * math.pi) - math.pi
        return x

    lower_a = np.array([robot_a.lower[i] for i in ia], dtype=float)
    upper_a = np.array([robot_a.upper[i] for i in ia], dtype=float)
    lower_b = np.array([robot_b.lower[i] for i in ib], dtype=float)
    upper_b = np.array([robot_b.upper[i] for i in ib], dtype=float)

    def _candidate(s: NDArray[np.float64], x: NDArray[np.float64], QA: NDArray[np.float64],
                   TA: NDArray[np.float64], flips: int) -> _Candidate:
        x = wrap(x)
        dp, dr = errors(x, s, QA, TA)
        ep, er = np.linalg.norm(dp, axis=1), np.linalg.norm(dr, axis=1)
        cost = float(np.sum(dp ** 2) + LENGTH_SCALE ** 2 * np.sum(dr ** 2))
        lb, ub = _b_in_a(s, x[12:], lower_b, upper_b)
        return _Candidate(s, x, cost, float(ep.max()), float(er.max()), flips,
                          _overlap(lower_a, upper_a, lb, ub))

    def initial(s: NDArray[np.float64], QA, TA) -> tuple[NDArray[np.float64], float]:
        """Base and tool rotations from the joint directions (Kabsch), translations by
        linear least squares, offsets 0; and the directions' misfit (a score for s)."""
        R_x, e1 = _kabsch(ua_base, s[:, None] * ub_base)
        R_yt, e2 = _kabsch(ua_tool, s[:, None] * ub_tool)  # u_a_tool = R_y^T u_b_tool
        R_y = R_yt.T
        TB = pose_b(QA * s)
        # p_a - R_x p_b = p_x + R_x R_b p_y
        A = np.concatenate([np.tile(np.eye(3), (len(QA), 1)),
                            (R_x @ TB[:, :3, :3]).reshape(-1, 3)], axis=1)
        rhs = (TA[:, :3, 3] - TB[:, :3, 3] @ R_x.T).ravel()
        sol = np.linalg.lstsq(A, rhs, rcond=None)[0]
        x0 = np.concatenate([Rotation.from_matrix(R_x).as_rotvec(), sol[:3],
                             Rotation.from_matrix(R_y).as_rotvec(), sol[3:], np.zeros(n)])
        return x0, e1 + e2

    # joint directions at the zero configurations (clipped into the sampled boxes)
    q0a = np.clip(np.zeros(n), lo_a, hi_a)
    ua_base, ua_tool = _directions(robot_a, full(robot_a, qa_home, ia, q0a[None])[0], fa, ia)
    q0b = np.clip(np.zeros(n), lo_b, hi_b)
    ub_base, ub_tool = _directions(robot_b, full(robot_b, qb_home, ib, q0b[None])[0], fb, ib)
    # the fit's configurations: A's box at first; once the map is known, both models' limits
    QA = lo_a + (hi_a - lo_a) * rng.random((n_samples, n))
    QA = np.vstack([q0a, QA])
    TA = pose_a(QA)
    if signs is not None:
        if len(signs) != n or any(v not in (1, -1) for v in signs):
            raise ModelMismatchError(f"signs must be {n} values of +1 or -1, got {list(signs)}")
        patterns = [tuple(float(v) for v in signs)]
    else:
        patterns = list(itertools.product((1.0, -1.0), repeat=n))
    scored = []
    for bits in patterns:
        s = np.array(bits)
        x0, score = initial(s, QA, TA)
        scored.append((round(score, 6), int(np.sum(s < 0)), bits, x0))
    scored.sort(key=lambda t: t[:3])
    cands: list[_Candidate] = []
    for _, flips, bits, x0 in scored[:_CANDIDATES]:
        s = np.array(bits)
        x = fit(s, fit(s, x0, QA, TA, _OFFSET_PULL), QA, TA, _OFFSET_WEIGHT)
        cands.append(_candidate(s, x, QA, TA, flips))
    # Equivalent fits (a symmetry of the arm: e.g. a base turned by pi and two joints
    # mirrored) cannot be told apart by the kinematics; the joint ranges can.
    floor = min(c.cost for c in cands)
    equivalent = [c for c in cands if c.cost <= 2.25 * floor + 1e-12]
    top = max(c.overlap for c in equivalent)
    equivalent.sort(key=lambda c: (c.overlap < top - _OVERLAP_SLACK, c.flips, -c.overlap,
                                   c.cost))
    best, others = equivalent[0], equivalent[1:]
    s, x = best.s, best.x
    # refit within both models' limits (where the arm really goes), if they overlap
    lo_ba, hi_ba = _b_in_a(s, x[12:], lo_b, hi_b)
    lo, hi = np.maximum(lo_a, lo_ba), np.minimum(hi_a, hi_ba)
    if np.all(hi > lo):
        QA = lo + (hi - lo) * rng.random((n_samples, n))
        TA = pose_a(QA)
        x = wrap(fit(s, fit(s, x, QA, TA, _OFFSET_PULL), QA, TA, _OFFSET_WEIGHT))
    else:
        lo, hi = lo_a, hi_a
    # the residuals on fresh configurations
    QV = lo + (hi - lo) * rng.random((n_samples, n))
    dp, dr = errors(x, s, QV, pose_a(QV))
    ep, er = np.linalg.norm(dp, axis=1), np.linalg.norm(dr, axis=1)

    def matches(s: NDArray[np.float64], o: NDArray[np.float64]) -> tuple[JointMatch, ...]:
        lb, ub = _b_in_a(s, o, lower_b, upper_b)
        return tuple(JointMatch(na_names[k], nb_names[k], ta[k], int(s[k]), float(o[k]),
                                float(lower_a[k]), float(upper_a[k]), float(lb[k]),
                                float(ub[k])) for k in range(n))

    X, Y, o = unpack(x)
    alternatives = tuple(Alternative(matches(c.s, c.x[12:]), *unpack(c.x)[:2], c.max_position,
                                     c.max_angle) for c in others)
    return ModelComparison(robot_a.name, robot_b.name, fa, fb, matches(s, o), X, Y,
                           float(ep.max()), float(np.sqrt(np.mean(ep ** 2))), float(er.max()),
                           float(np.sqrt(np.mean(er ** 2))), n_samples, alternatives)
