"""The dVRK's CRTK topic layout, the crtk_msgs definitions rcmarm ships, and the conversions
between rcmarm's arrays and the ROS messages' fields (transport-independent: no ROS import).

Every topic of an arm lives under its namespace (``/PSM1``): ``/PSM1/measured_js``, ... as the
dVRK's ROS bridge (sawIntuitiveResearchKit, dVRK 2.x) names them. Message types are given in
their ROS 1 spelling (``sensor_msgs/JointState``); the ROS 2 spelling adds ``/msg/``
(:func:`ros2_type`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError

__all__ = ["Topic", "TOPICS", "CRTK_MSGS", "ros2_type", "pose_to_fields", "fields_to_pose",
           "check_namespace"]


class Topic(NamedTuple):
    """One topic of an arm: ``name`` below the namespace, ROS 1 ``type``, ``direction``
    (``out``: the arm publishes it; ``in``: the arm subscribes) and its rcmarm ``meaning``."""

    name: str
    type: str
    direction: str
    meaning: str


#: The topics of a served arm (docs/ros.md's table is made from these).
TOPICS: tuple[Topic, ...] = (
    Topic("measured_js", "sensor_msgs/JointState", "out",
          "arm.measured_js(): the arm's joints (no gripper) [rad, m], velocities; effort empty"),
    Topic("measured_cp", "geometry_msgs/PoseStamped", "out",
          "arm.measured_cp(): the end effector in the base frame (frame_id NS_base)"),
    Topic("measured_cv", "geometry_msgs/TwistStamped", "out",
          "arm.measured_cv(): the end effector's twist, base frame [m/s, rad/s]"),
    Topic("setpoint_js", "sensor_msgs/JointState", "out",
          "arm.setpoint_js(): the joint set-point the loop last sent"),
    Topic("setpoint_cp", "geometry_msgs/PoseStamped", "out",
          "arm.setpoint_cp(): the end-effector pose of that set-point"),
    Topic("operating_state", "crtk_msgs/OperatingState", "out",
          "state DISABLED / ENABLED / FAULT, is_homed, is_busy (a move in progress); "
          "published on every change, latched"),
    Topic("jaw/measured_js", "sensor_msgs/JointState", "out",
          "arm.jaw.measured_jp(): the gripper joint(s) [rad]"),
    Topic("jaw/setpoint_js", "sensor_msgs/JointState", "out", "arm.jaw.setpoint_jp()"),
    Topic("rcm/measured_cp", "geometry_msgs/PoseStamped", "out",
          "rcmarm: the RCM frame at the measured configuration, base frame"),
    Topic("rcm/incision_distance", "std_msgs/Float64", "out",
          "rcmarm: the instrument line's distance from the incision point [m] (0: RCM held)"),
    Topic("state_command", "crtk_msgs/StringStamped", "in",
          "enable, disable, home, unhome, pause, resume (arm's own states and guards)"),
    Topic("servo_jp", "sensor_msgs/JointState", "in", "arm.servo_jp(position)"),
    Topic("servo_cp", "geometry_msgs/PoseStamped", "in", "arm.servo_cp(pose)"),
    Topic("move_jp", "sensor_msgs/JointState", "in", "arm.move_jp(position): is_busy until done"),
    Topic("move_cp", "geometry_msgs/PoseStamped", "in", "arm.move_cp(pose): is_busy until done"),
    Topic("jaw/servo_jp", "sensor_msgs/JointState", "in", "arm.jaw.servo_jp(position[0])"),
    Topic("jaw/move_jp", "sensor_msgs/JointState", "in", "arm.jaw.move_jp(position[0])"),
)

#: crtk_msgs 1.x definitions (the current names; ROS 1 and ROS 2 alike), generated into
#: classes at run time (genpy in ROS 1, rosbags' type store for bags).
CRTK_MSGS: dict[str, str] = {
    "crtk_msgs/OperatingState": (
        "# Standard states include DISABLED, ENABLED, PAUSED and FAULT\n"
        "std_msgs/Header header\n"
        "string state\n"
        "bool is_homed\n"
        "bool is_busy\n"),
    "crtk_msgs/StringStamped": (
        "std_msgs/Header header\n"
        "string string\n"),
}


def ros2_type(t: str) -> str:
    """``pkg/Name`` → ``pkg/msg/Name`` (a ROS 2 type name; one already in that form is kept)."""
    pkg, _, name = t.rpartition("/")
    return t if pkg.endswith("/msg") else f"{pkg}/msg/{name}"


def check_namespace(ns: str) -> str:
    """A namespace such as ``PSM1`` or ``/PSM1`` → ``/PSM1``; raises ConfigurationError on a
    name ROS would refuse."""
    s = "/" + ns.strip("/")
    parts = s[1:].split("/")
    if not all(p and (p[0].isalpha() or p[0] == "_") and all(c.isalnum() or c == "_" for c in p)
               for p in parts):
        raise ConfigurationError(f"{ns!r} is not a ROS namespace (letters, digits and _, "
                                 "starting with a letter, e.g. PSM1)")
    return s


def pose_to_fields(X: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A pose (4, 4) → position (3,) [m] and quaternion (4,) ``x, y, z, w`` (w ≥ 0)."""
    from scipy.spatial.transform import Rotation

    X = np.asarray(X, dtype=float)
    q = Rotation.from_matrix(X[:3, :3]).as_quat()
    if q[3] < 0:
        q = -q
    return X[:3, 3].copy(), q


def fields_to_pose(p: ArrayLike, quat: ArrayLike) -> NDArray[np.float64]:
    """Position (3,) and quaternion ``x, y, z, w`` (4,) → pose (4, 4). Raises
    ConfigurationError on a non-finite value or a quaternion whose norm is not 1 within 1e-3
    (a message that is not a pose: never normalised into one)."""
    from scipy.spatial.transform import Rotation

    p = np.asarray(p, dtype=float)
    q = np.asarray(quat, dtype=float)
    if not (np.isfinite(p).all() and np.isfinite(q).all()):
        raise ConfigurationError("pose holds NaN or inf")
    n = math.sqrt(float(q @ q))
    if abs(n - 1.0) > 1e-3:
        raise ConfigurationError(f"orientation quaternion has norm {n:.6g}, not 1")
    X = np.eye(4)
    X[:3, :3] = Rotation.from_quat(q / n).as_matrix()
    X[:3, 3] = p
    return X
