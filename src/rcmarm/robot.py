"""The robot model: a URDF tree, its joint coupling and (optionally) its RCM arm parts."""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import (
    ArmDescriptionError,
    ConfigurationError,
    CouplingError,
    FrameNotFoundError,
    JointNotFoundError,
)
from ..kinematics.fast import FastModel
from ..kinematics.reference import ReferenceKinematics
from .arm import ArmDescription, closest_point_between_lines
from .coupling import Coupling, build_coupling
from .tree import KinematicTree
from .urdf import Mimic, RcmarmWarning, UrdfModel

__all__ = ["Robot", "RcmArm", "RcmCheck"]

ARM_JACOBIANS = ("car5", "car6", "rcm", "all")


@dataclass(frozen=True)
class RcmArm:
    """An RCM arm's parts resolved to indices.

    Frame indices refer to ``robot.frame_names``; joint indices to ``robot.actuated_joint_names``
    (the q vector). ``car_frame`` is the roll joint's frame, whose origin is ``p_car``.
    """

    description: ArmDescription
    eef_frame: int
    rcm_frame: int
    tip_frame: int | None
    car_frame: int
    cartesian: tuple[int, ...]
    roll: int
    pitch: int
    insertion: int
    instrument_roll: int
    wrist: tuple[int, ...]
    home: NDArray[np.float64]
    #: frame moved by the insertion joint, and the frame (first wrist joint, else the end
    #: effector) whose depth past the RCM point the minimum insertion depth bounds.
    insertion_frame: int = -1
    depth_frame: int = -1
    #: unit axes, in their own frames, of the insertion joint and of the roll joint (car_frame).
    insertion_axis: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    roll_axis: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    @property
    def spherical(self) -> tuple[int, ...]:
        """The joints of J_rcm (document: q6…q11): roll, pitch, insertion, roll, wrist."""
        return (self.roll, self.pitch, self.insertion, self.instrument_roll, *self.wrist)

    def indices(self, which: str) -> tuple[int, ...]:
        """Actuated joint indices of the columns of ``arm_jacobian(q, which)``."""
        if which == "car5":
            return self.cartesian
        if which == "car6":
            return (*self.cartesian, self.roll)
        if which == "rcm":
            return self.spherical
        if which == "all":
            return (*self.cartesian, *self.spherical)
        raise ValueError(f"unknown arm Jacobian {which!r}; valid: {', '.join(ARM_JACOBIANS)}")


@dataclass(frozen=True)
class RcmCheck:
    """Result of :meth:`Robot.check_rcm`: how well the instrument axis keeps to the RCM point."""

    max_axis_distance: float  # [m] largest distance of the instrument axis from the RCM point
    max_rcm_motion: float  # [m] largest motion of the RCM point over the samples
    n_samples: int

    @property
    def ok(self) -> bool:
        return self.max_axis_distance <= 1e-6 and self.max_rcm_motion <= 1e-6


class Robot:
    """A kinematic model loaded from URDF (see :func:`rcmarm.load_robot`).

    All public methods take the actuated joint vector ``q`` (shape (n,), tree order, coupled
    joints removed; rad or m) and return poses as 4×4 homogeneous matrices in the base (root)
    frame and Jacobians as 6×n with rows ``[v; ω]``.
    """

    def __init__(self, urdf: UrdfModel, arm: ArmDescription | None = None,
                 coupling: Mapping[str, Mimic] | None = None):
        self.urdf = urdf
        self.name = urdf.name
        joints = {j.name: j for j in urdf.joints}
        mimics = {j.name: j.mimic for j in urdf.joints if j.mimic is not None}
        extra = dict(coupling or {})
        if arm is not None:
            extra.update(arm.coupling)
        for name, m in extra.items():
            if name not in joints:
                raise CouplingError(f"coupling names joint {name!r}, which the URDF lacks "
                                    f"(joints: {', '.join(joints)})")
            if name in mimics and mimics[name] != m:
                warnings.warn(f"coupling of {name!r} replaces its URDF <mimic> {mimics[name]}",
                              RcmarmWarning, stacklevel=2)
            mimics[name] = m
        for name, m in mimics.items():
            if m.joint in joints and joints[m.joint].type == "fixed":
                raise CouplingError(f"joint {name!r} mimics the fixed joint {m.joint!r}")
        self._mimics = mimics

        tree = KinematicTree.from_urdf(urdf)
        self._set_tree(tree)
        self.coupling: Coupling = build_coupling(tree.moving_joint_names, mimics)
        self._set_limits()
        self.arm: RcmArm | None = None
        if arm is not None:
            self._set_arm(arm)

    # ------------------------------------------------------------------ set-up
    def _set_tree(self, tree: KinematicTree) -> None:
        names = tree.frame_names
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ArmDescriptionError(f"duplicate frame names {dup}")
        self.tree = tree
        self._frame_index = {n: i for i, n in enumerate(names)}
        self.__dict__.pop("_fast", None)  # the compiled model follows the tree

    def _set_limits(self) -> None:
        joints = {j.name: j for j in self.urdf.joints}
        c = self.coupling
        n = len(c.actuated_joint_names)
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
        self.lower, self.upper, self.velocity_limit = lo, hi, vel
        types = {j.name: j.type for j in self.urdf.joints}
        self.joint_types = tuple(types[n] for n in c.actuated_joint_names)

    def _set_arm(self, desc: ArmDescription) -> None:
        act = {n: i for i, n in enumerate(self.actuated_joint_names)}

        def joint(name: str | None, what: str) -> int:
            if name not in act:
                if name in self._mimics:
                    raise ArmDescriptionError(f"{what} {name!r} is a coupled joint; name its "
                                              f"source {self._mimics[name].joint!r}")
                raise ArmDescriptionError(f"{what} {name!r} is not an actuated joint "
                                          f"(actuated: {', '.join(act)})")
            return act[name]

        for key in ("eef_frame", "tip_frame"):
            fname = getattr(desc, key)
            if fname is not None and fname not in self._frame_index:
                raise ArmDescriptionError(f"{key} {fname!r} is not a frame of the robot "
                                          f"(frames: {', '.join(self.frame_names)})")
        eef = self._frame_index[desc.eef_frame]
        cart = tuple(joint(n, "cartesian joint") for n in desc.cartesian_joints)
        roll = joint(desc.roll_joint, "roll_joint")
        # Actuated joints met along the chain to the end effector, in order.
        chain_act: list[int] = []
        for f in self.tree.chain(eef):
            k = self.tree.qidx[f]
            if k >= 0:
                a = int(self.coupling.source[k])
                if a not in chain_act:
                    chain_act.append(a)
        for a in (*cart, roll):
            if a not in chain_act:
                raise ArmDescriptionError(f"joint {self.actuated_joint_names[a]!r} is not on "
                                          f"the chain from the base to {desc.eef_frame!r}")
        after = chain_act[chain_act.index(roll) + 1:]

        def pick(name: str | None, what: str, pred) -> int:
            if name is not None:
                return joint(name, what)
            for a in after:
                if pred(a):
                    return a
            raise ArmDescriptionError(f"cannot infer the {what} after the roll joint; name it")

        pitch = pick(desc.pitch_joint, "pitch_joint", lambda a: True)
        if pitch not in after:
            raise ArmDescriptionError("pitch_joint must come after roll_joint on the chain")
        ins = pick(desc.insertion_joint, "insertion_joint",
                   lambda a: self.joint_types[a] == "prismatic"
                   and after.index(a) > after.index(pitch))
        if ins not in after:
            raise ArmDescriptionError("insertion_joint must come after pitch_joint on the chain")
        iroll = pick(desc.instrument_roll_joint, "instrument_roll_joint",
                     lambda a: self.joint_types[a] != "prismatic"
                     and after.index(a) > after.index(ins))
        if desc.wrist_joints is not None:
            wrist = tuple(joint(n, "wrist joint") for n in desc.wrist_joints)
        else:
            wrist = tuple(after[after.index(iroll) + 1:])
        if self.joint_types[ins] != "prismatic":
            raise ArmDescriptionError(f"insertion_joint {self.actuated_joint_names[ins]!r} "
                                      "must be prismatic")
        used = [*cart, roll, pitch, ins, iroll, *wrist]
        if len(set(used)) != len(used):
            raise ArmDescriptionError("a joint is named twice among the arm's parts")
        car_frame = int(self.tree.moving_frame[self._urdf_index(desc.roll_joint)])

        if desc.rcm_frame == "auto":
            rcm_name = "rcm" if "rcm" not in self._frame_index else "rcm_auto"
            home0 = np.clip(np.zeros(self.n), self.lower, self.upper)
            X = self.fk(home0)
            ins_frame = int(self.tree.moving_frame[self._urdf_index(
                self.actuated_joint_names[ins])])
            z_roll = X[car_frame, :3, :3] @ self.tree.axis[car_frame]
            z_ins = X[ins_frame, :3, :3] @ self.tree.axis[ins_frame]
            p, gap = closest_point_between_lines(X[car_frame, :3, 3], z_roll,
                                                 X[ins_frame, :3, 3], z_ins)
            if gap > 1e-6:
                warnings.warn(f"rcm_frame = 'auto': the roll axis and the insertion axis miss "
                              f"each other by {gap:.3g} m; the RCM is placed midway (not a true "
                              "RCM arm?)", RcmarmWarning, stacklevel=3)
            X_car_rcm = np.eye(4)
            X_car_rcm[:3, 3] = X[car_frame, :3, :3].T @ (p - X[car_frame, :3, 3])
            tree = KinematicTree.from_urdf(
                self.urdf, extra_frames=((rcm_name, self.frame_names[car_frame], X_car_rcm),))
            self._set_tree(tree)
            eef = self._frame_index[desc.eef_frame]
            car_frame = self._frame_index[self.frame_names[car_frame]]
        else:
            rcm_name = desc.rcm_frame
            if rcm_name not in self._frame_index:
                raise ArmDescriptionError(f"rcm_frame {rcm_name!r} is not a frame of the robot "
                                          f"(frames: {', '.join(self.frame_names)}); or use "
                                          "rcm_frame = \"auto\"")
        if desc.home is not None:
            home = np.array(desc.home, dtype=float)
            if home.shape != (self.n,):
                raise ArmDescriptionError(f"'home' has {home.size} values, the robot has "
                                          f"{self.n} actuated joints")
            if np.any(home < self.lower) or np.any(home > self.upper):
                raise ArmDescriptionError("'home' is outside the joint limits")
        else:
            home = np.clip(np.zeros(self.n), self.lower, self.upper)
        home.setflags(write=False)
        mf = self.tree.moving_frame
        ins_f = int(mf[self._urdf_index(self.actuated_joint_names[ins])])
        depth_f = (int(mf[self._urdf_index(self.actuated_joint_names[wrist[0]])]) if wrist
                   else eef)
        ax_ins, ax_roll = self.tree.axis[ins_f].copy(), self.tree.axis[car_frame].copy()
        ax_ins.setflags(write=False)
        ax_roll.setflags(write=False)
        self.arm = RcmArm(desc, eef, self._frame_index[rcm_name],
                          self._frame_index[desc.tip_frame] if desc.tip_frame else None,
                          car_frame, cart, roll, pitch, ins, iroll, wrist, home,
                          ins_f, depth_f, ax_ins, ax_roll)

    # ------------------------------------------------------------------ naming
    @property
    def n(self) -> int:
        """Number of actuated joints (length of q)."""
        return len(self.coupling.actuated_joint_names)

    @property
    def actuated_joint_names(self) -> tuple[str, ...]:
        return self.coupling.actuated_joint_names

    @property
    def joint_names(self) -> tuple[str, ...]:
        """All moving URDF joints (the q_urdf order)."""
        return self.coupling.urdf_joint_names

    @property
    def frame_names(self) -> tuple[str, ...]:
        return self.tree.frame_names

    @property
    def home(self) -> NDArray[np.float64]:
        """Start configuration: the arm's ``home`` if described, else zeros clipped to limits."""
        if self.arm is not None:
            return self.arm.home.copy()
        return np.clip(np.zeros(self.n), self.lower, self.upper)

    def frame_id(self, name: str | int) -> int:
        """Index of a frame in ``frame_names`` (accepts an index too)."""
        if isinstance(name, (int, np.integer)):
            if not 0 <= int(name) < self.tree.n_frames:
                raise FrameNotFoundError(str(name), self.frame_names)
            return int(name)
        try:
            return self._frame_index[name]
        except (KeyError, TypeError):
            raise FrameNotFoundError(name, self.frame_names) from None

    def joint_id(self, name: str) -> int:
        """Index of an actuated joint in q."""
        try:
            return self.actuated_joint_names.index(name)
        except ValueError:
            raise JointNotFoundError(name, self.actuated_joint_names) from None

    def _urdf_index(self, name: str) -> int:
        return self.coupling.urdf_joint_names.index(name)

    # ------------------------------------------------------------------ input checks
    def check_q(self, q: ArrayLike) -> NDArray[np.float64]:
        """q as a float array of shape (n,), or :class:`ConfigurationError`."""
        try:
            a = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            raise ConfigurationError(f"q must be {self.n} numbers, got {q!r}") from None
        if a.shape != (self.n,):
            raise ConfigurationError(f"expected q of shape ({self.n},) for the joints "
                                     f"{', '.join(self.actuated_joint_names)}; got shape "
                                     f"{a.shape}")
        if not np.all(np.isfinite(a)):
            bad = [self.actuated_joint_names[i] for i in np.flatnonzero(~np.isfinite(a))]
            raise ConfigurationError(f"q holds NaN or inf for joint(s) {', '.join(bad)}")
        return a

    def check_Q(self, Q: ArrayLike) -> NDArray[np.float64]:
        """A batch of configurations as a float array (N, n), or :class:`ConfigurationError`."""
        try:
            a = np.asarray(Q, dtype=float)
        except (TypeError, ValueError):
            raise ConfigurationError(f"Q must be an (N, {self.n}) array of numbers") from None
        if a.ndim != 2 or a.shape[1] != self.n:
            raise ConfigurationError(f"expected Q of shape (N, {self.n}); got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ConfigurationError("Q holds NaN or inf")
        return a

    def within_limits(self, q: ArrayLike, tol: float = 0.0) -> bool:
        a = self.check_q(q)
        return bool(np.all(a >= self.lower - tol) and np.all(a <= self.upper + tol))

    # ------------------------------------------------------------------ kinematics
    def q_urdf(self, q: ArrayLike) -> NDArray[np.float64]:
        """URDF joint values ``A q + b`` (eq. 2), shape (n_urdf,)."""
        return self.coupling.to_urdf(self.check_q(q))

    # The public kinematics run on the compiled core (kinematics/fast.py, docs/performance.md);
    # ``robot.reference`` is the readable numpy implementation they are tested against.
    @cached_property
    def _fast(self) -> FastModel:
        """The tree and coupling in C, built on first use (dropped when the tree changes)."""
        return FastModel(self)

    @property
    def reference(self) -> ReferenceKinematics:
        """The numpy reference path: ``fk``, ``pose``, ``jacobian``, ``fk_batch``,
        ``jacobian_batch`` with the same signatures and errors."""
        return ReferenceKinematics(self)

    def fk(self, q: ArrayLike) -> NDArray[np.float64]:
        """Poses of every frame, ``X_base_frame``, shape (n_frames, 4, 4) (eqs. 3–6).

        Index with :meth:`frame_id` or zip with :attr:`frame_names`.
        """
        return self._fast.fk_all(q)

    def pose(self, q: ArrayLike, frame: str | int) -> NDArray[np.float64]:
        """Pose (4, 4) of one frame in the base frame (only the frame's chain is evaluated)."""
        if type(frame) is not int:  # an int goes straight to C, which checks its range
            try:
                frame = self._frame_index[frame]
            except (KeyError, TypeError):
                frame = self.frame_id(frame)
        return self._fast.pose(q, frame)

    def fk_batch(self, Q: ArrayLike, frame: str | int | None = None, *,
                 out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Poses for N configurations Q (N, n): (N, 4, 4) for one frame, else (N, n_frames, 4, 4).

        Runs on all CPUs in chunks; ``out`` (e.g. a np.memmap of that shape) receives the result.
        For more configurations than fit in memory see :func:`rcmarm.kinematics.fast.fk_chunks`.
        """
        return self._fast.fk_batch(Q, None if frame is None else self.frame_id(frame), out=out)

    def jacobian(self, q: ArrayLike, frame: str | int, point: ArrayLike | None = None
                 ) -> NDArray[np.float64]:
        """Geometric Jacobian (6, n) of a frame, rows ``[v; ω]``, in the base frame.

        ``v`` is the velocity of the frame's origin, or of ``point`` (3,) [m] given in the
        frame's own coordinates and fixed to it. Coupling applied: ``J = J_urdf A``.
        """
        if type(frame) is not int:
            try:
                frame = self._frame_index[frame]
            except (KeyError, TypeError):
                frame = self.frame_id(frame)
        return self._fast.jacobian(q, frame, point)

    def jacobian_batch(self, Q: ArrayLike, frame: str | int, *,
                       out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Jacobians (N, 6, n) of a frame's origin for N configurations Q (N, n)."""
        return self._fast.jacobian_batch(Q, self.frame_id(frame), out=out)

    def arm_jacobian(self, q: ArrayLike, which: str = "all", method: str = "geometric"
                     ) -> NDArray[np.float64]:
        """The design document's named Jacobians (eqs. 7–14), base frame, rows ``[v; ω]``.

        ``which``: ``car5`` (6×5, Cartesian joints, at p_car, eq. 7), ``car6`` (6×6, with the
        roll joint, at p_car, eq. 8), ``rcm`` (6×6, joints 6–11 at the end effector by the
        geometric solution through the RCM, eqs. 10–13), ``all`` (6×11 at the end effector,
        eq. 14). Columns follow ``robot.arm.indices(which)``.

        ``method="geometric"`` is the FK-consistent form; ``method="literal"`` evaluates the
        equations exactly as the draft writes them (for comparison; see docs/kinematics.md).
        """
        from ..kinematics.arm_jacobians import arm_jacobian

        if self.arm is None:
            raise ArmDescriptionError("this robot has no arm description; load it from an arm "
                                      "TOML to use the document's named Jacobians")
        return arm_jacobian(self, self.fk(q), which, method)

    def check_rcm(self, n_samples: int = 200, seed: int = 0) -> RcmCheck:
        """Sample the roll, pitch and insertion joints; measure the RCM property.

        Returns the largest distance [m] of the instrument (insertion) axis from the RCM point,
        and the largest motion of the RCM point, over ``n_samples`` random configurations
        (the other joints at home). Unbounded revolute joints are sampled in [−π, π].
        """
        if self.arm is None:
            raise ArmDescriptionError("check_rcm needs an arm description")
        arm = self.arm
        rng = np.random.default_rng(seed)
        ins_frame = int(self.tree.moving_frame[self._urdf_index(
            self.actuated_joint_names[arm.insertion])])
        Q = np.tile(arm.home, (n_samples, 1))
        for a in (arm.roll, arm.pitch, arm.insertion, arm.instrument_roll):
            lo, hi = self.lower[a], self.upper[a]
            span = math.pi if self.joint_types[a] != "prismatic" else 0.1
            lo = lo if math.isfinite(lo) else -span
            hi = hi if math.isfinite(hi) else span
            Q[:, a] = rng.uniform(lo, hi, n_samples)
        X = self.fk_batch(Q)
        p_rcm = X[:, arm.rcm_frame, :3, 3]
        p_ins = X[:, ins_frame, :3, 3]
        z_ins = np.einsum("nij,j->ni", X[:, ins_frame, :3, :3], self.tree.axis[ins_frame])
        d = p_rcm - p_ins
        dist = np.linalg.norm(d - np.sum(d * z_ins, axis=1)[:, None] * z_ins, axis=1)
        X0 = self.pose(arm.home, arm.rcm_frame)
        motion = np.linalg.norm(p_rcm - X0[:3, 3], axis=1)
        return RcmCheck(float(dist.max()), float(motion.max()), n_samples)

    def __repr__(self) -> str:
        return (f"Robot(name={self.name!r}, n={self.n}, frames={self.tree.n_frames}, "
                f"arm={'yes' if self.arm else 'no'})")

