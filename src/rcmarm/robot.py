"""The robot: the facade over the model (:mod:`rcmarm.model`: URDF, tree, coupling, arm parts)
and the kinematics (:mod:`rcmarm.kinematics`: the compiled core and the numpy reference).

Layers: ``rcmarm.model`` imports nothing of the rest of rcmarm; ``rcmarm.kinematics`` computes
on a :class:`~rcmarm.model.tree.KinematicTree` and a :class:`~rcmarm.model.coupling.Coupling`;
:class:`Robot` binds them, and control, simulation, viewer and CLI use the robot's public
methods (tests/test_layering.py holds that).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .exceptions import ArmDescriptionError, JointNotFoundError
from .kinematics.arm_jacobians import arm_jacobian as _arm_jacobian
from .kinematics.fast import FastModel
from .kinematics.fk import fk_all
from .kinematics.reference import ReferenceKinematics
from .model.arm import (
    ArmDescription,
    RcmArm,
    RcmCheck,
    best_pivot,
    line_distances,
    resolve_arm,
)
from .model.coupling import (
    Coupling,
    JointCoupling,
    actuated_limits,
    build_coupling,
    collect_mimics,
)
from .model.loader import model_source, read_model
from .model.tree import KinematicTree
from .model.urdf import UrdfModel, override_limits, warn_default_limits

if TYPE_CHECKING:
    from .control.ik import IKResult

__all__ = ["Robot", "load_robot"]


def load_robot(path: str | os.PathLike | None = None) -> Robot:
    """Load a robot.

    Args:
        path: a ``.urdf`` file, an arm description ``.toml`` (which names its URDF and the RCM
            arm's parts), or None for the bundled Arm V1.0.

    Raises:
        URDFError, CouplingError, ArmDescriptionError: the files are malformed (all derive from
            :class:`rcmarm.RcmarmError`).
    """
    urdf, desc = read_model(path)
    robot = Robot(urdf, arm=desc)
    robot.source = model_source(path)  # where it came from, for a run's recipe
    return robot


class Robot:
    """A kinematic model loaded from URDF (see :func:`rcmarm.load_robot`).

    All public methods take the actuated joint vector ``q`` (shape (n,), tree order, coupled
    joints removed; rad or m) and return poses as 4×4 homogeneous matrices in the base (root)
    frame and Jacobians as 6×n with rows ``[v; ω]``.

    Attributes:
        urdf: the parsed URDF. tree: the compiled kinematic tree (what :mod:`rcmarm.kinematics`
        computes on; read its structure through the accessors below). coupling: eq. 2.
        arm: the RCM arm's parts (None without an arm description). lower, upper,
        velocity_limit: (n,) limits of q. joint_types: URDF type of each actuated joint.
    """

    def __init__(self, urdf: UrdfModel, arm: ArmDescription | None = None,
                 coupling: Mapping[str, JointCoupling] | None = None):
        # The arm description's [limits] replace the URDF joints' limits before they map to
        # the actuated joints; the limits left at an exporter's default warn once.
        if arm is not None:
            urdf = override_limits(urdf, arm.limits)
        warn_default_limits(urdf, stacklevel=2)
        self.urdf = urdf
        self.name = urdf.name
        #: where :func:`load_robot` read the model (``{"model", "files": {path: sha256}}``);
        #: None for a robot built otherwise.
        self.source: dict | None = None
        mimics = collect_mimics(urdf, coupling, None if arm is None else arm.coupling)
        tree = KinematicTree.from_urdf(urdf)
        self.coupling: Coupling = build_coupling(tree.moving_joint_names, mimics)
        lim = actuated_limits(urdf, self.coupling)
        self.lower, self.upper, self.velocity_limit = lim.lower, lim.upper, lim.velocity
        self.joint_types: tuple[str, ...] = lim.joint_types
        self.arm: RcmArm | None = None
        if arm is not None:
            self.arm, tree = resolve_arm(arm, urdf, tree, self.coupling, self.joint_types,
                                         self.lower, self.upper, fk_all)
        self._set_tree(tree)

    def _set_tree(self, tree: KinematicTree) -> None:
        self.tree = tree
        self._frame_index = tree.frame_index
        self.__dict__.pop("_fast", None)  # the compiled model follows the tree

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
    def n_frames(self) -> int:
        """Number of frames (rows of :meth:`fk`)."""
        return self.tree.n_frames

    @property
    def home(self) -> NDArray[np.float64]:
        """Start configuration: the arm's ``home`` if described, else zeros clipped to limits."""
        if self.arm is not None:
            return self.arm.home.copy()
        return np.clip(np.zeros(self.n), self.lower, self.upper)

    def frame_id(self, name: str | int) -> int:
        """Index of a frame in ``frame_names`` (accepts an index too)."""
        return self.tree.frame_id(name)

    def joint_id(self, name: str) -> int:
        """Index of an actuated joint in q."""
        try:
            return self.actuated_joint_names.index(name)
        except ValueError:
            raise JointNotFoundError(name, self.actuated_joint_names) from None

    # ------------------------------------------------------------------ tree structure
    # What callers outside rcmarm.kinematics read of the tree (they do not reach into
    # ``robot.tree``): frame indices as in ``frame_names``, joints by URDF name.
    def joint_frame(self, joint: str | int) -> int:
        """The frame moved by a joint: its child link's frame, whose origin the joint axis
        passes through (URDF). ``joint``: a URDF joint name (any type, coupled and fixed
        joints included) or an actuated index (position in q: that joint's own frame)."""
        if isinstance(joint, (int, np.integer)):
            if not 0 <= int(joint) < self.n:
                raise JointNotFoundError(str(joint), self.actuated_joint_names)
            joint = self.actuated_joint_names[int(joint)]
        return self.tree.joint_frame(joint)

    def joint_axis(self, joint: str | int) -> NDArray[np.float64]:
        """Unit axis (3,) of a joint in its own frame (:meth:`joint_frame`), the URDF ``<axis>``
        normalised; the base-frame axis at poses X is ``X[f, :3, :3] @ axis``. Read-only."""
        return self.tree.axis[self.joint_frame(joint)]

    def frame_joint(self, frame: str | int) -> str | None:
        """Name of the URDF joint into a frame; None for the root and for added frames."""
        return self.tree.joint_names[self.frame_id(frame)]

    def parent_frame(self, frame: str | int) -> int:
        """Index of a frame's parent frame; −1 for the root."""
        return int(self.tree.parent[self.frame_id(frame)])

    @property
    def frame_parents(self) -> NDArray[np.intp]:
        """(n_frames,) parent index of every frame, −1 for the root (tree order: a parent comes
        before its children). Read-only."""
        return self.tree.parent

    @property
    def moving_frames(self) -> NDArray[np.intp]:
        """(n_urdf,) frame moved by each moving URDF joint, in ``joint_names`` order (the
        origins ``X[robot.moving_frames, :3, 3]`` are the joint origins p_k). Read-only."""
        return self.tree.moving_frame

    def frame_chain(self, frame: str | int) -> NDArray[np.intp]:
        """Frames from the root to ``frame`` inclusive, root first."""
        return self.tree.chain(self.frame_id(frame))

    def chain_joints(self, frame: str | int) -> tuple[str, ...]:
        """The moving URDF joints between the root and ``frame``, root first."""
        return tuple(j for f in self.frame_chain(frame) if (j := self.tree.joint_names[f])
                     is not None and self.tree.qidx[f] >= 0)

    # ------------------------------------------------------------------ input checks
    def check_q(self, q: ArrayLike) -> NDArray[np.float64]:
        """q as a float array of shape (n,), or :class:`ConfigurationError`."""
        return self.coupling.check_q(q)

    def check_Q(self, Q: ArrayLike) -> NDArray[np.float64]:
        """A batch of configurations as a float array (N, n), or :class:`ConfigurationError`."""
        return self.coupling.check_Q(Q)

    def within_limits(self, q: ArrayLike, tol: float = 0.0) -> bool:
        """True if every joint of ``q`` (n,) [rad or m] is within its limits, widened by
        ``tol`` [rad or m]."""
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
        return FastModel(self.tree, self.coupling)

    @property
    def reference(self) -> ReferenceKinematics:
        """The numpy reference path: ``fk``, ``pose``, ``jacobian``, ``fk_batch``,
        ``jacobian_batch`` with the same signatures and errors."""
        return ReferenceKinematics(self.tree, self.coupling)

    def fk(self, q: ArrayLike) -> NDArray[np.float64]:
        """Poses of every frame, ``X_base_frame``, shape (n_frames, 4, 4) (eqs. 3–6).

        Index with :meth:`frame_id` or zip with :attr:`frame_names`.
        """
        return self._fast.fk_all(q)

    def pose(self, q: ArrayLike, frame: str | int) -> NDArray[np.float64]:
        """Pose (4, 4) of one frame in the base frame (only the frame's chain is evaluated)."""
        if type(frame) is not int:  # an int goes straight to C, which checks its range
            i = self._frame_index.get(frame) if isinstance(frame, str) else None
            frame = self.frame_id(frame) if i is None else i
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
            i = self._frame_index.get(frame) if isinstance(frame, str) else None
            frame = self.frame_id(frame) if i is None else i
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
        if self.arm is None:
            raise ArmDescriptionError("this robot has no arm description; load it from an arm "
                                      "TOML to use the document's named Jacobians")
        return _arm_jacobian(self.tree, self.coupling, self.arm, self.joint_types, self.fk(q),
                             which, method)

    def incision_distance(self, Q: ArrayLike, point: ArrayLike) -> NDArray[np.float64]:
        """Distance [m] (N,) of the instrument line (the instrument-roll axis: the shaft or
        scope) from a fixed ``point`` (3,) [m], base frame, for configurations ``Q`` (N, n):
        how well the instrument keeps to an incision at ``point``."""
        if self.arm is None:
            raise ArmDescriptionError("the instrument line needs an arm description")
        arm = self.arm
        X = self.fk_batch(self.check_Q(Q), arm.instrument_frame)  # (N, 4, 4): one frame
        return line_distances(np.asarray(point, dtype=float), X[:, :3, 3],
                              X[:, :3, :3] @ arm.instrument_axis)

    def ik(self, X: ArrayLike, q0: ArrayLike | None = None, mode: str = "spherical",
           **options: Any) -> IKResult:
        """Inverse kinematics with the RCM held: q with the mode's frame at ``X`` (4, 4, base
        frame), from ``q0`` (default home), within the joint limits.

        ``q, status, errors = robot.ik(X)``; the result is an
        :class:`rcmarm.control.ik.IKResult` (also ``iterations``, ``restarts``,
        ``incision_point``, ``incision_distance``...). ``mode``: ``spherical`` (the RCM arm's
        joints, the RCM stays put), ``full`` (all the arm's joints, the RCM held at the
        incision point), ``cartesian6`` / ``cartesian5`` (the RCM frame to X). ``options``:
        ``incision``, ``params``, ``p_tol``, ``theta_tol``, ``rcm_tol``, ``max_iterations``,
        ``restarts``, ``seed`` (:func:`rcmarm.control.ik.solve_ik`, docs/ik.md).
        """
        from .control.ik import solve_ik  # the control layer builds on this module

        return solve_ik(self, X, q0, mode=mode, **options)

    def check_rcm(self, n_samples: int = 200, seed: int = 0) -> RcmCheck:
        """Sample the roll, pitch, insertion and instrument-roll joints; measure the RCM
        property on the instrument line (the instrument-roll axis: the shaft or scope).

        Returns the largest distance [m] of the instrument line from the RCM point, the
        largest motion of the RCM point, the best common pivot of the lines and their largest
        distance from it, over ``n_samples`` random configurations (the other joints at home;
        unbounded revolute joints sampled in [−π, π]); :attr:`RcmCheck.ok` compares with the
        arm's ``rcm_tolerance``.
        """
        if self.arm is None:
            raise ArmDescriptionError("check_rcm needs an arm description")
        arm = self.arm
        rng = np.random.default_rng(seed)
        Q = np.tile(arm.home, (n_samples, 1))
        for a in (arm.roll, arm.pitch, arm.insertion, arm.instrument_roll):
            lo, hi = self.lower[a], self.upper[a]
            span = math.pi if self.joint_types[a] != "prismatic" else 0.1
            lo = lo if math.isfinite(lo) else -span
            hi = hi if math.isfinite(hi) else span
            Q[:, a] = rng.uniform(lo, hi, n_samples)
        X = self.fk_batch(Q)
        p_rcm = X[:, arm.rcm_frame, :3, 3]
        a_line, u_line = arm.instrument_lines(X)
        dist = line_distances(p_rcm, a_line, u_line)
        pivot, miss = best_pivot(a_line, u_line)
        p0 = self.pose(arm.home, arm.rcm_frame)[:3, 3]
        motion = np.linalg.norm(p_rcm - p0, axis=1)
        return RcmCheck(float(dist.max()), float(motion.max()), n_samples,
                        (float(pivot[0]), float(pivot[1]), float(pivot[2])), miss,
                        float(np.linalg.norm(p0 - pivot)), arm.description.rcm_tolerance)

    def __repr__(self) -> str:
        return (f"Robot(name={self.name!r}, n={self.n}, frames={self.n_frames}, "
                f"arm={'yes' if self.arm else 'no'})")

    def _repr_html_(self) -> str:
        """A table of the actuated joints (notebooks)."""
        import html

        def num(x: float) -> str:
            return f"{x:.4g}" if math.isfinite(x) else ("inf" if x > 0 else "-inf")

        roles = ([self.arm.role(i) for i in range(self.n)] if self.arm is not None
                 else [""] * self.n)
        rows = "".join(
            f"<tr><td>{i}</td><td>{html.escape(name)}</td><td>{self.joint_types[i]}</td>"
            f"<td>{roles[i]}</td><td>{num(self.lower[i])}</td><td>{num(self.upper[i])}</td>"
            f"<td>{num(self.velocity_limit[i])}</td></tr>"
            for i, name in enumerate(self.actuated_joint_names))
        head = ("<tr><th>q</th><th>joint</th><th>type</th><th>role</th><th>lower</th>"
                "<th>upper</th><th>velocity</th></tr>")
        cap = html.escape(f"{self.name}: {self.n} actuated joints, {self.n_frames} frames, "
                          f"arm description: {'yes' if self.arm else 'no'}")
        return f"<table><caption>{cap}</caption>{head}{rows}</table>"

