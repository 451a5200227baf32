"""The ``ros`` plant: an arm that lives on a ROS 1 graph, driven by rcmarm's control loop.

``rcmarm.Arm(robot, plant="ros")`` (or ``plant=RosPlant("/PSM1")``) runs any rcmarm controller
(task priority with virtual fixtures included) against a dVRK arm, or an arm served by
``rcmarm ros``: :meth:`read` is the arm's latest ``measured_js`` (and ``jaw/measured_js``),
:meth:`write` publishes ``servo_jp`` (and ``jaw/servo_jp`` when the jaw's set-point changes).
The plant is paced (the remote arm keeps its own time): rcmarm's loop reads and writes once
a period.

Faults: no ``measured_js`` within ``timeout`` at the start, or none for ``timeout`` later,
or one with the wrong joint count or NaN, raises :class:`~rcmarm.exceptions.DriveError`: the
rcmarm Arm faults and holds (stops writing). ``homed`` is the remote arm's
``operating_state.is_homed``.
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError, DriveError
from ..sim.plant import Plant, PlantState
from .rosenv import check_master, crtk_classes, import_rospy
from .topics import check_namespace

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["RosPlant"]


class RosPlant(Plant):
    """A ROS 1 arm as a plant.

    Args:
        namespace: the arm's namespace (``/PSM1``; default: the robot's name).
        timeout: the longest wait for a ``measured_js`` [s], at the start and between two.
        node_name: the ROS node started here when this process has none yet.
    """

    paced = True
    name = "ros"

    def __init__(self, namespace: str | None = None, timeout: float = 1.0,
                 node_name: str = "rcmarm_plant"):
        if not timeout > 0:
            raise ConfigurationError(f"timeout must be a positive number of seconds, "
                                     f"got {timeout!r}")
        self.namespace = check_namespace(namespace) if namespace else None
        self.timeout = float(timeout)
        self.node_name = node_name
        self.homed = False
        self.remote_state = ""
        self._cond = threading.Condition()
        self._js: Any = None
        self._js_wall = 0.0
        self._jaw: NDArray[np.float64] | None = None
        self._pubs: dict[str, Any] = {}
        self._subs: list[Any] = []
        self._last_jaw: NDArray[np.float64] | None = None
        self._idx: list[int] = []
        self._grip: list[int] = []
        self._q = np.zeros(0)
        self.published = 0

    # ------------------------------------------------------------------ Plant
    def start(self, robot: Robot, q0: ArrayLike) -> None:
        rospy = import_rospy()
        import sensor_msgs.msg as sm

        crtk = crtk_classes()
        if robot.arm is None:
            raise ConfigurationError("the ros plant needs the arm's description")
        ns = self.namespace or check_namespace(robot.name)
        self.namespace = ns
        self._grip = list(robot.arm.gripper)
        self._idx = [i for i in range(robot.n) if i not in self._grip]
        self._q = np.array(robot.check_q(q0), dtype=float)
        if not rospy.core.is_initialized():
            check_master()
            rospy.init_node(self.node_name, anonymous=True, disable_signals=True)
        self._pubs = {"servo_jp": rospy.Publisher(f"{ns}/servo_jp", sm.JointState,
                                                  queue_size=1, tcp_nodelay=True)}
        self._subs = [
            rospy.Subscriber(f"{ns}/measured_js", sm.JointState, self._on_js, queue_size=1,
                             tcp_nodelay=True),
            rospy.Subscriber(f"{ns}/operating_state", crtk["OperatingState"], self._on_state),
        ]
        if self._grip:
            self._pubs["jaw/servo_jp"] = rospy.Publisher(f"{ns}/jaw/servo_jp", sm.JointState,
                                                         queue_size=1, tcp_nodelay=True)
            self._subs.append(rospy.Subscriber(f"{ns}/jaw/measured_js", sm.JointState,
                                               self._on_jaw, queue_size=1))
        self._names = [robot.actuated_joint_names[i] for i in self._idx]
        with self._cond:
            if not self._cond.wait_for(lambda: self._js is not None, self.timeout * 10):
                self.close()
                raise DriveError(f"no {ns}/measured_js within {self.timeout * 10:g} s: is the "
                                 "arm served (rcmarm ros, the dVRK console) on this ROS "
                                 "master?")
        with self._cond:  # latched: it comes at once where the arm publishes it
            self._cond.wait_for(lambda: bool(self.remote_state), self.timeout)
        # the publisher's connection to the arm's subscriber (else the first set-points are lost)
        end = time.monotonic() + self.timeout * 10
        while self._pubs["servo_jp"].get_num_connections() == 0 and time.monotonic() < end:
            time.sleep(0.01)
        self._check(self._js)

    def _on_js(self, msg) -> None:
        with self._cond:
            self._js = msg
            self._js_wall = time.monotonic()
            self._cond.notify_all()

    def _on_jaw(self, msg) -> None:
        p = np.asarray(msg.position, dtype=float)
        if p.shape == (len(self._grip),) and np.isfinite(p).all():
            self._jaw = p

    def _on_state(self, msg) -> None:
        with self._cond:
            self.homed = bool(msg.is_homed)
            self.remote_state = str(msg.state)
            self._cond.notify_all()

    def _check(self, msg) -> NDArray[np.float64]:
        p = np.asarray(msg.position, dtype=float)
        if p.shape != (len(self._idx),):
            raise DriveError(f"{self.namespace}/measured_js has {p.size} positions, the arm "
                             f"has {len(self._idx)} joints ({', '.join(self._names)})")
        if not np.isfinite(p).all():
            raise DriveError(f"{self.namespace}/measured_js holds NaN or inf")
        names = list(msg.name)
        if names and names != self._names:
            if sorted(names) != sorted(self._names):
                raise DriveError(f"{self.namespace}/measured_js names joints "
                                 f"{', '.join(names)}, not the arm's {', '.join(self._names)}")
            p = p[[names.index(n) for n in self._names]]
        return p

    def read(self) -> PlantState:
        with self._cond:
            msg, wall = self._js, self._js_wall
        age = time.monotonic() - wall
        if msg is None or age > self.timeout:
            raise DriveError(f"no {self.namespace}/measured_js for {age:.3g} s (more than "
                             f"{self.timeout:g} s): the arm holds")
        q = self._q.copy()
        q[self._idx] = self._check(msg)
        if self._grip and self._jaw is not None:
            q[self._grip] = self._jaw
        qd = np.zeros_like(q)
        v = np.asarray(msg.velocity, dtype=float)
        if v.shape == (len(self._idx),) and np.isfinite(v).all():
            qd[self._idx] = v
        self._q = q
        return PlantState(float(msg.header.stamp.to_sec()), q, qd)

    def write(self, q_des: NDArray[np.float64], qd_des: NDArray[np.float64]) -> None:
        import sensor_msgs.msg as sm

        q_des = np.asarray(q_des, dtype=float)
        if q_des.shape != self._q.shape or not np.isfinite(q_des).all():
            raise ConfigurationError(f"set-point must be a finite ({self._q.size},) vector")
        m = sm.JointState()
        m.name = self._names
        m.position = q_des[self._idx].tolist()
        self._pubs["servo_jp"].publish(m)
        self.published += 1
        if self._grip:
            g = q_des[self._grip]
            if self._last_jaw is None or np.any(g != self._last_jaw):
                j = sm.JointState()
                j.position = g.tolist()
                self._pubs["jaw/servo_jp"].publish(j)
                self._last_jaw = g.copy()

    def close(self) -> None:
        for s in self._subs:
            s.unregister()
        for p in self._pubs.values():
            p.unregister()
        self._subs, self._pubs = [], {}
