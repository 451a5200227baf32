"""The viewer's teleoperation panel: the target gizmo is the master of an :class:`rcmarm.Arm`
(:meth:`rcmarm.viz.viewer.Viewer.attach_teleop`, ``rcmarm teleop``)."""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..drive.teleop import Teleop
from ..exceptions import RcmarmError, ViewerError
from .arm3d import wxyz as _wxyz

if TYPE_CHECKING:
    from .viewer import Viewer

__all__ = ["TeleopPanel"]


class TeleopPanel:
    """Wire ``viewer``'s gizmo to ``Teleop(arm, scale)``: the gizmo starts on the tool (aligned),
    the first drag engages; a GUI folder with the scale, the clutch and the state; the arm's
    measured configuration is shown at the viewer's scene rate."""

    def __init__(self, viewer: Viewer, arm: Any, scale: float):
        gizmo = viewer.target_controls
        if gizmo is None:
            raise ViewerError("teleoperation needs live control (a model with an arm "
                              "description, not a replay)")
        if tuple(arm.robot.actuated_joint_names) != viewer.robot.actuated_joint_names:
            raise ViewerError("the teleoperated arm is not the viewer's model")
        if not arm.running:
            arm.start()
        self.viewer, self.arm = viewer, arm
        self.teleop = Teleop(arm, scale=scale)
        X = arm.setpoint_cp()
        gizmo.wxyz, gizmo.position = _wxyz(X[:3, :3]), X[:3, 3]
        g = viewer.server.gui
        with g.add_folder("Teleop", order=0.5):
            self.scale_slider = g.add_slider("Scale", 0.05, 1.0, 0.05, float(scale),
                                             hint="tool motion per gizmo motion")
            self.clutch_checkbox = g.add_checkbox("Clutch", False,
                                                  hint="move the gizmo without the tool")
            self.state_markdown = g.add_markdown("Drag the gizmo to engage.")

        @self.scale_slider.on_update
        def _(_event: Any) -> None:
            self._rescale(float(self.scale_slider.value))

        @self.clutch_checkbox.on_update
        def _(_event: Any) -> None:
            self.teleop.clutch(bool(self.clutch_checkbox.value))
            self._state()

        viewer._gizmo_hook = self._master
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sync, daemon=True,
                                        name="rcmarm-view-teleop")
        self._thread.start()

    def _master(self, X: NDArray[np.float64]) -> None:
        tele = self.teleop
        try:
            if not tele.engaged:
                tele.engage(X)
            tele.update(X)
        except RcmarmError as e:  # misaligned, refused target, disabled arm: shown, kept
            self.state_markdown.content = f"**refused**: {e}"
            return
        self._state()

    def _rescale(self, scale: float) -> None:
        # a new scale applies from the current master and tool poses (no jump)
        self.teleop.scale = scale
        self.teleop.clutch(True)
        self.teleop.clutch(False)

    def _state(self) -> None:
        t = self.teleop
        s = "clutched" if t.clutched else "engaged" if t.engaged else "not engaged"
        self.state_markdown.content = f"{s}; scale {t.scale:g}"

    def _sync(self) -> None:
        period = 1.0 / self.viewer.scene_rate
        # a gizmo at rest still masters the arm: its pose is streamed again at 50 Hz (the
        # arm ends a stream that sends nothing for its stream_timeout and holds where it is)
        beat = min(period, 0.02)
        shown = 0.0
        while not self._stop.wait(beat) and not self.viewer.closed:
            t = self.teleop
            if self.arm.running and t.engaged and t._master is not None:
                try:
                    t.update(t._master)
                except RcmarmError:
                    pass  # shown by the gizmo's own update
            now = time.monotonic()
            if self.arm.running and now - shown >= period:
                shown = now
                self.viewer._show_measured(self.arm.measured_q())
