"""A viewer that follows a live arm: :meth:`rcmarm.viz.viewer.Viewer.follow` (issue 20).

The arm is an :class:`rcmarm.Arm` in this process or a served one (:func:`rcmarm.connect`):
both have the CRTK names this reads, ``joint_names`` and ``measured_jp()`` (the arm's joints
without the gripper) and ``jaw`` (``joint_names``, ``measured_jp()``) or None. Joints are
matched by name into the viewer's model, so a served PSM shows on a PSM model whatever order
its joints come in; a name the model does not have is a
:class:`rcmarm.exceptions.ViewerError`.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import RcmarmError, ViewerError

__all__ = ["Follower"]


def _indices(names: tuple[str, ...], model: tuple[str, ...], what: str) -> NDArray[np.intp]:
    missing = [n for n in names if n not in model]
    if missing:
        raise ViewerError(f"the {what} joints {missing} are not joints of the viewer's model "
                          f"({', '.join(model)}): give the arm's model")
    return np.array([model.index(n) for n in names], dtype=np.intp)


class Follower:
    """Shows ``arm``'s measured joints in ``viewer`` at ``rate`` [Hz] on a daemon thread,
    until :meth:`stop`, the viewer's close, or an error reading the arm (a lost server: the
    error is kept in :attr:`error` and the viewer's status says it).

    Args:
        viewer: the :class:`~rcmarm.viz.viewer.Viewer` (its model is the arm's).
        arm: an :class:`rcmarm.Arm` or a :class:`~rcmarm.drive.client.RemoteArm`.
        rate: how often the arm is read and shown [Hz], in (0, 1000].
    """

    def __init__(self, viewer: Any, arm: Any, rate: float = 30.0):
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) \
                or not (math.isfinite(rate) and 0.0 < rate <= 1000.0):
            raise ViewerError(f"follow: rate must be a number of Hz in (0, 1000], got {rate!r}")
        model = tuple(viewer.robot.actuated_joint_names)
        self.viewer, self.arm, self.rate = viewer, arm, float(rate)
        self._idx = _indices(tuple(arm.joint_names), model, "arm's")
        jaw = getattr(arm, "jaw", None)
        self._jaw = jaw
        self._jaw_idx = (_indices(tuple(jaw.joint_names), model, "jaw's") if jaw is not None
                         else np.zeros(0, dtype=np.intp))
        self.error: RcmarmError | None = None
        self.shown = 0  # samples shown
        self._stop = threading.Event()
        self._show()  # the first sample now: a bad reply fails here, not in the thread
        self._thread = threading.Thread(target=self._run, daemon=True, name="rcmarm-follow")
        self._thread.start()

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def stop(self) -> None:
        """Stop following (the view keeps the last sample)."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)

    def _show(self) -> None:
        q = self.viewer.q  # a copy: the joints the arm does not report keep their value
        q[self._idx] = np.asarray(self.arm.measured_jp(), dtype=float)
        if self._jaw is not None and self._jaw_idx.size:
            q[self._jaw_idx] = np.asarray(self._jaw.measured_jp(), dtype=float)
        if not np.all(np.isfinite(q)):
            raise ViewerError("follow: the arm reported NaN or inf joint positions")
        self.viewer._show_measured(q)
        self.shown += 1

    def _run(self) -> None:
        period = 1.0 / self.rate
        while not self._stop.wait(period) and not self.viewer.closed:
            try:
                self._show()
            except RcmarmError as e:  # a lost server, a malformed reply: said, then stop
                self.error = e
                self.viewer._say("lost", f"following stopped: {e}")
                return
