"""Teleoperation: master poses drive an arm's tool by increments (motion scaling, clutch).

::

    tele = Teleop(arm, scale=0.2)   # position scaled 1:5, orientation 1:1
    tele.engage(X_master)           # refused if master and tool orientations differ too much
    tele.update(X_master)           # at the master's rate: the arm's servo_cp follows
    tele.clutch(True)               # master motion ignored ...
    tele.clutch(False)              # ... and on release the tool continues from its command

The increments are taken in the arm's base frame: ``registration`` (3, 3) is the rotation of
the master's base frame in the arm's base frame (identity by default). With ``p_m0, R_m0`` the
master pose and ``p_t0, R_t0`` the tool's set-point when engaged (on clutch release: the
tool's last commanded pose)::

    p_t = p_t0 + scale · R_reg (p_m − p_m0)
    R_t = exp(k · log(ΔR)) R_t0,   ΔR = R_reg (R_m R_m0ᵀ) R_regᵀ,   k = orientation_scale
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.controller import validate_pose
from ..control.params import finite_float
from ..exceptions import DriveError
from ..exceptions import TeleopRefused as TeleopRefused
from ..kinematics.so3 import exp_so3, is_rotation, log_so3, rotation_angle

__all__ = ["Teleop", "TeleopRefused"]


def _positive(x, what: str, zero: bool = False) -> float:
    f = finite_float(x)
    if f is None or not (f >= 0 if zero else f > 0):
        raise DriveError(f"{what} must be a {'non-negative' if zero else 'positive'} number, "
                         f"got {x!r}")
    return f


class Teleop:
    """Drive ``arm`` (an :class:`rcmarm.Arm` or a :class:`~rcmarm.drive.RemoteArm`) from
    master poses.

    Args:
        scale: tool motion per master motion (0.2: 50 mm of master, 10 mm of tool).
        orientation_scale: the same for rotations (1: 1:1; 0: the tool keeps its
            orientation and no alignment is needed).
        align_tolerance: :meth:`engage` refuses when the master's orientation (registered)
            and the tool's differ by more than this [rad] (default 30°).
        registration: rotation (3, 3) of the master's base frame in the arm's base frame.
    """

    def __init__(self, arm: Any, scale: float = 0.2, orientation_scale: float = 1.0,
                 align_tolerance: float = math.radians(30.0),
                 registration: ArrayLike | None = None):
        self.arm = arm
        self.scale = _positive(scale, "scale")
        self.orientation_scale = _positive(orientation_scale, "orientation_scale", zero=True)
        self.align_tolerance = _positive(align_tolerance, "align_tolerance", zero=True)
        R = np.eye(3) if registration is None else np.asarray(registration, dtype=float)
        if R.shape != (3, 3) or not np.isfinite(R).all() or not is_rotation(R):
            raise DriveError("registration must be a 3x3 rotation matrix")
        self.registration = R
        self.engaged = False
        self.clutched = False
        self._anchor: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._master: NDArray[np.float64] | None = None  # the latest master pose
        self._reanchor = False
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        #: The last tool target sent to the arm (4, 4), or None.
        self.target: NDArray[np.float64] | None = None

    def misalignment(self, X_master: ArrayLike) -> float:
        """Angle [rad] between the registered master orientation and the tool's."""
        Xm = validate_pose(X_master)
        Rt = np.asarray(self.arm.setpoint_cp(), dtype=float)[:3, :3]
        return rotation_angle((self.registration @ Xm[:3, :3]).T @ Rt)

    def engage(self, X_master: ArrayLike) -> None:
        """Start following the master from its pose ``X_master`` (4, 4): the tool moves by the
        master's increments from now. Raises :class:`TeleopRefused` when misaligned."""
        Xm = validate_pose(X_master)
        if self.orientation_scale > 0:
            angle = self.misalignment(Xm)
            if angle > self.align_tolerance:
                raise TeleopRefused(
                    f"teleoperation refused: master and tool orientations differ by "
                    f"{math.degrees(angle):.1f} deg (the tolerance is "
                    f"{math.degrees(self.align_tolerance):.1f} deg); align the master first",
                    angle)
        self._master = Xm
        self._anchor = (Xm, np.asarray(self.arm.setpoint_cp(), dtype=float))
        self.engaged, self.clutched, self._reanchor = True, False, False
        self.target = None

    def disengage(self) -> None:
        """Stop following (the arm holds where its last set-point took it)."""
        self.engaged = False
        self._anchor = None

    def clutch(self, on: bool) -> None:
        """``True``: master motion is ignored. ``False``: follow again, from the master's pose
        at release and the tool's last commanded pose (no jump, and no stroke lost to the
        tool's lag)."""
        with self._lock:
            if on:
                self.clutched = True
            elif self.clutched:
                self.clutched = False
                self._reanchor = True
                if self._master is not None and self.engaged:  # the master's pose at release
                    self._anchor_now(self._master)

    def _anchor_now(self, Xm: NDArray[np.float64]) -> None:
        # from the master's pose and from where the tool was *commanded* (not where it is: a
        # tool still catching up would lose that lag at every stroke — ten 1 mm strokes made
        # 8.9 mm)
        tool = self.target if self.target is not None else self.arm.setpoint_cp()
        self._anchor = (Xm, np.asarray(tool, dtype=float))
        self._reanchor = False

    def tool_target(self, X_master: NDArray[np.float64]) -> NDArray[np.float64]:
        """The tool pose (4, 4) that ``X_master`` asks for (no command sent)."""
        if self._anchor is None:
            raise DriveError("teleoperation is not engaged")
        Xm0, Xt0 = self._anchor
        R = self.registration
        X = np.eye(4)
        X[:3, 3] = Xt0[:3, 3] + self.scale * (R @ (X_master[:3, 3] - Xm0[:3, 3]))
        if self.orientation_scale > 0:
            dR = R @ (X_master[:3, :3] @ Xm0[:3, :3].T) @ R.T
            if self.orientation_scale != 1.0:
                dR = exp_so3(self.orientation_scale * log_so3(dR))
            X[:3, :3] = dR @ Xt0[:3, :3]
        else:
            X[:3, :3] = Xt0[:3, :3]
        return X

    def update(self, X_master: ArrayLike) -> NDArray[np.float64] | None:
        """A new master pose (4, 4): the arm's ``servo_cp`` gets the tool target (returned);
        None while not engaged or clutched (clutched, the last target is sent again)."""
        Xm = validate_pose(X_master)
        with self._lock:  # (a master's thread and a keep-alive may both update)
            return self._update(Xm)

    def _update(self, Xm: NDArray[np.float64]) -> NDArray[np.float64] | None:
        self._master = Xm
        if not self.engaged:
            return None
        if self.clutched:
            # the tool holds its commanded pose: the stream stays alive while the master
            # does (a master that stops updating lets the arm's stream timeout hold it)
            if self.target is not None:
                self.arm.servo_cp(self.target)
            return None
        if self._reanchor:  # released before any master pose was known
            self._anchor_now(Xm)
        X = self.tool_target(Xm)
        self.arm.servo_cp(X)
        self.target = X
        return X

    # ---------------------------------------------------------------- a polled master
    def run(self, source: Callable[[], ArrayLike | None], rate: float = 200.0) -> None:
        """Poll ``source()`` (a master pose, or None for none yet) at ``rate`` [Hz] in a
        background thread and :meth:`update` with it, until :meth:`stop`. Engages on the
        first pose (raising there if misaligned: the thread then stops)."""
        period = 1.0 / _positive(rate, "rate")
        if self._thread is not None:
            raise DriveError("teleoperation is already running")
        self._stop.clear()
        self.error: Exception | None = None

        def loop() -> None:
            while not self._stop.is_set():
                X = source()
                try:
                    if X is not None:
                        if not self.engaged:
                            self.engage(X)
                        self.update(X)
                except Exception as e:  # noqa: BLE001 - kept for the caller; loop ends
                    self.error = e
                    return
                time.sleep(period)

        self._thread = threading.Thread(target=loop, daemon=True, name="rcmarm-teleop")
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread that :meth:`run` started (the tool then holds where it is once its
        stream times out)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
