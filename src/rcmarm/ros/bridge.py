"""``rcmarm ros``: rcmarm arms on a ROS 1 graph with the dVRK's CRTK topics (docs/ros.md).

Each :class:`~rcmarm.Arm` is served under its namespace (``/PSM1``) with the topics of
:data:`rcmarm.ros.topics.TOPICS`: a dVRK script, ``rostopic``, RViz or PlotJuggler sees and
drives it as it would a dVRK arm. The bridge adds transport, not policy: every command goes
to the arm's own method (``servo_jp``, ``move_cp``, ``state_command``, ...), whose states and
guards decide; a refused command is logged (naming the topic and the reason) and the arm
holds as its guard leaves it.

What the bridge itself refuses, before the arm sees it (each with a log line, throttled):
a set-point whose header stamp is older than ``stale`` seconds or in the future (a stamp of 0,
as the dVRK's Python client sends, is "now"); a pose in another frame than ``NS_base``; joint
names that are not the arm's; a second node publishing on a command topic while the first
is still streaming (the first keeps it; the second is ignored until the first has been
silent for ``owner_timeout``). A message of the wrong type is refused by ROS itself (MD5
mismatch, logged by rospy). The ROS master is watched: while it is unreachable the arms hold
(a stream stops), and when it comes back every topic is registered again.

Timing: the state topics are published at ``publish_rate`` (100 Hz, the dVRK's default ROS
period of 10 ms); ``operating_state`` on every change (latched), as the dVRK does: a move
publishes ``is_busy = True`` when it starts and ``False`` when it ends, stamped with ROS time,
so the dVRK client's ``wait_while_busy`` / ``handle.wait()`` works unchanged.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..exceptions import ConfigurationError, RcmarmError
from ..model.arm import line_distances
from .rosenv import check_master, crtk_classes, import_rospy
from .topics import check_namespace, fields_to_pose, pose_to_fields

__all__ = ["RosBridge", "add_ros_parser", "run_ros", "SLOW_RATE"]

#: The rate [Hz] of the state topics other than measured_js, measured_cp and setpoint_js
#: (measured_cv, setpoint_cp, the jaw's, the RCM's) when ``publish_rate`` is higher.
SLOW_RATE = 100.0


class _Owner:
    """Which node streams on one command topic (the first, while it keeps sending)."""

    def __init__(self, timeout: float):
        self.timeout = timeout
        self.node = ""
        self.last = 0.0

    def accept(self, node: str, now: float) -> bool:
        if node == self.node or not self.node or now - self.last > self.timeout:
            self.node, self.last = node, now
            return True
        return False


class _ArmTopics:
    """One served arm: its publishers, subscribers and the state it last published."""

    def __init__(self, bridge: RosBridge, arm, namespace: str):
        self.bridge, self.arm, self.ns = bridge, arm, namespace
        self.frame = f"{namespace[1:]}_base"
        self.pubs: dict[str, Any] = {}
        self.subs: list[Any] = []
        self.last_state: tuple | None = None
        self.owners: dict[str, _Owner] = {}
        self.handles: list[Any] = []
        self.rec: list[tuple[float, Any, Any, Any]] = []  # --record: (t, q, qd, q_des)
        self.rec_states: list[tuple[float, str, bool, bool]] = []
        grip = list(arm.robot.arm.gripper)
        self.grip = grip
        self.idx = [i for i in range(arm.robot.n) if i not in grip]


class RosBridge:
    """Serve arms on a ROS 1 graph.

    Args:
        arms: ``{namespace: Arm}`` (``"PSM1"`` or ``"/PSM1"``); the arms are started by
            :meth:`start` unless already running.
        publish_rate: of the state topics [Hz] (default 100).
        stale: a command whose header stamp is older than this [s] is ignored (0 stamps: now).
        owner_timeout: a command topic's first publisher keeps it while it sends at least
            this often [s].
        node_name: the ROS node's name (default ``rcmarm_`` and the namespaces, e.g.
            ``rcmarm_PSM1``: a second bridge for other arms on the same master is another node;
            one for the same arms replaces this one, as ROS 1 does with a name taken twice).
        record: record each arm's state (the full-rate cycles of at most SLOW_RATE) into
            this bag when the bridge closes (``.mcap``: ROS 2; ``.bag``: ROS 1; several
            arms: one bag each, the namespace added to the name).
    """

    def __init__(self, arms: dict[str, Any], *, publish_rate: float = 100.0, stale: float = 1.0,
                 owner_timeout: float = 1.0, node_name: str | None = None,
                 record: str | None = None):
        if not arms:
            raise ConfigurationError("a ROS bridge needs at least one arm")
        if not 0 < publish_rate <= 10_000:
            raise ConfigurationError(f"publish_rate must be in (0, 10000] Hz, got {publish_rate}")
        self.rospy = import_rospy()
        self.crtk = crtk_classes()
        self.publish_rate = float(publish_rate)
        self.stale = float(stale)
        self.owner_timeout = float(owner_timeout)
        self.node_name = node_name or "rcmarm_" + "_".join(
            check_namespace(ns)[1:].replace("/", "_") for ns in arms)
        self.record = record
        if record:
            from .bags import check_available

            check_available()
        self.arms = {check_namespace(ns): _ArmTopics(self, a, check_namespace(ns))
                     for ns, a in arms.items()}
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._log_last: dict[str, float] = {}
        self.master_up = True
        #: log lines of refused input, the newest last (also sent to rospy's log)
        self.events: list[str] = []
        #: the bags written by close() (``record``)
        self.written: list[str] = []

    # ------------------------------------------------------------------ logging
    def log(self, key: str, text: str, period: float = 1.0) -> None:
        """A warning, at most once per ``period`` for the same ``key``."""
        now = time.monotonic()
        if now - self._log_last.get(key, -1e9) < period:
            return
        self._log_last[key] = now
        self.events.append(text)
        del self.events[:-200]
        self.rospy.logwarn(f"rcmarm: {text}")

    # ------------------------------------------------------------------ life cycle
    def start(self) -> RosBridge:
        rospy = self.rospy
        check_master()
        rospy.init_node(self.node_name, anonymous=False, disable_signals=True)
        for at in self.arms.values():
            if not at.arm.running:
                at.arm.start()
            self._register(at)
        for target, name in ((self._publish_loop, "publish"), (self._master_watch, "master")):
            th = threading.Thread(target=target, name=f"rcmarm-ros-{name}", daemon=True)
            th.start()
            self._threads.append(th)
        return self

    def close(self) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        for at in self.arms.values():
            self._unregister(at)
            at.arm.stop()
        self.rospy.signal_shutdown("rcmarm ros stopped")
        if self.record:
            self.written = self._write_records()

    def _write_records(self) -> list[str]:
        from pathlib import Path

        from .bags import write_series

        out = []
        base = Path(self.record or "")
        for at in self.arms.values():
            if not at.rec:
                continue
            path = base if len(self.arms) == 1 else base.with_name(
                f"{base.stem}_{at.ns[1:].replace('/', '_')}{base.suffix}")
            t0 = at.rec[0][0]
            t = np.array([r[0] for r in at.rec]) - t0
            q = np.array([r[1] for r in at.rec])
            qd = np.array([r[2] for r in at.rec])
            qs = np.array([r[3] for r in at.rec])
            states = [(ts - t0, st, h, b) for ts, st, h, b in at.rec_states if ts >= t0]
            out.append(str(write_series(path, at.arm.robot, t, q, qd, qs, states=states,
                                        namespace=at.ns, start=t0)))
        return out

    def __enter__(self) -> RosBridge:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def spin(self, stop: threading.Event | None = None) -> None:
        """Serve until ``stop`` is set (or forever): Ctrl-C / SIGTERM end it in the CLI.
        Raises DriveError when ROS shuts the node down (another node took its name)."""
        ev = stop or self._stop
        while not ev.wait(0.2):
            if self.rospy.is_shutdown():
                from ..exceptions import DriveError

                raise DriveError(f"ROS shut the node /{self.node_name} down (another node "
                                 "took its name?): the arms are stopped")

    # ------------------------------------------------------------------ topics
    def _register(self, at: _ArmTopics) -> None:
        import geometry_msgs.msg as gm
        import sensor_msgs.msg as sm
        import std_msgs.msg as stdm

        rospy, ns = self.rospy, at.ns
        # a queue of 10 per connection (rospy writes each from its own thread): a slow reader
        # (a recorder under load) loses fewer messages, a stuck one still blocks no one
        P = lambda name, typ, latch=False: rospy.Publisher(  # noqa: E731
            f"{ns}/{name}", typ, queue_size=10, latch=latch, tcp_nodelay=True)
        at.pubs = {
            "measured_js": P("measured_js", sm.JointState),
            "measured_cp": P("measured_cp", gm.PoseStamped),
            "measured_cv": P("measured_cv", gm.TwistStamped),
            "setpoint_js": P("setpoint_js", sm.JointState),
            "setpoint_cp": P("setpoint_cp", gm.PoseStamped),
            "operating_state": P("operating_state", self.crtk["OperatingState"], latch=True),
            "rcm/measured_cp": P("rcm/measured_cp", gm.PoseStamped),
            "rcm/incision_distance": P("rcm/incision_distance", stdm.Float64),
            "error": P("error", stdm.String),
        }
        if at.arm.jaw is not None:
            at.pubs["jaw/measured_js"] = P("jaw/measured_js", sm.JointState)
            at.pubs["jaw/setpoint_js"] = P("jaw/setpoint_js", sm.JointState)
        at.last_state = None
        S = lambda name, typ, fn: rospy.Subscriber(  # noqa: E731
            f"{ns}/{name}", typ, self._guarded(at, name, fn), queue_size=1, tcp_nodelay=True)
        at.subs = [
            S("state_command", self.crtk["StringStamped"], self._on_state_command),
            S("servo_jp", sm.JointState, self._on_servo_jp),
            S("servo_cp", gm.PoseStamped, self._on_servo_cp),
            S("move_jp", sm.JointState, self._on_move_jp),
            S("move_cp", gm.PoseStamped, self._on_move_cp),
        ]
        if hasattr(at.arm, "servo_jv"):
            at.subs.append(S("servo_jv", sm.JointState, self._on_servo_jv))
        if hasattr(at.arm, "servo_cv"):
            at.subs.append(S("servo_cv", gm.TwistStamped, self._on_servo_cv))
        if at.arm.jaw is not None:
            at.subs += [S("jaw/servo_jp", sm.JointState, self._on_jaw_servo_jp),
                        S("jaw/move_jp", sm.JointState, self._on_jaw_move_jp)]

    def _unregister(self, at: _ArmTopics) -> None:
        for s in at.subs:
            s.unregister()
        for p in at.pubs.values():
            p.unregister()
        at.subs, at.pubs = [], {}

    # ------------------------------------------------------------------ input
    def _guarded(self, at: _ArmTopics, topic: str, fn: Callable) -> Callable:
        """The callback of one command topic: the bridge's checks, then the arm's method;
        nothing a peer sends escapes as an exception into rospy (it is logged)."""
        name = f"{at.ns}/{topic}"

        def cb(msg) -> None:
            try:
                node = str((getattr(msg, "_connection_header", None) or {}).get("callerid", ""))
                now = time.monotonic()
                owner = at.owners.setdefault(topic, _Owner(self.owner_timeout))
                if not owner.accept(node, now):
                    self.log(f"{name}:two", f"{name} is published by two nodes ({owner.node}, "
                                            f"{node}): ignoring {node} while {owner.node} "
                                            "streams")
                    return
                if not self.master_up:
                    self.log(f"{name}:master", f"{name} ignored: the ROS master is unreachable "
                                               "(the arm holds)")
                    return
                self._check_stamp(msg, name)
                fn(at, msg)
            except (RcmarmError, ValueError, TypeError, AttributeError, IndexError) as e:
                text = f"{name} refused: {e}"
                self.log(f"{name}:err:{type(e).__name__}", text)
                pub = at.pubs.get("error")
                if pub is not None:
                    pub.publish(text)
                self._publish_state(at, force=True)
            except Exception as e:  # noqa: BLE001 - a peer never crashes the bridge
                self.log(f"{name}:bug", f"{name}: unexpected {type(e).__name__}: {e} "
                                        "(the arm holds)")
        return cb

    def _check_stamp(self, msg, name: str) -> None:
        h = getattr(msg, "header", None)
        if h is None or h.stamp.is_zero():
            return
        age = (self.rospy.Time.now() - h.stamp).to_sec()
        if age > self.stale:
            raise ConfigurationError(f"stale header stamp ({age:.3g} s old, more than "
                                     f"{self.stale:g} s)")
        if age < -self.stale:
            raise ConfigurationError(f"header stamp {-age:.3g} s in the future")

    def _joints(self, at: _ArmTopics, msg, field: str = "position") -> np.ndarray:
        a = np.asarray(getattr(msg, field), dtype=float)
        names = list(msg.name)
        want = list(at.arm.joint_names)
        if names and names != want:
            if sorted(names) != sorted(want) or len(set(names)) != len(names):
                raise ConfigurationError(f"joint names {', '.join(names)} are not the arm's "
                                         f"({', '.join(want)})")
            if a.shape == (len(names),):
                a = a[[names.index(n) for n in want]]
        return a

    def _pose(self, at: _ArmTopics, msg) -> np.ndarray:
        fid = msg.header.frame_id.lstrip("/")
        if fid and fid != at.frame:
            raise ConfigurationError(f"pose in frame {fid!r}, not {at.frame!r} (the arm's base)")
        p, o = msg.pose.position, msg.pose.orientation
        return fields_to_pose([p.x, p.y, p.z], [o.x, o.y, o.z, o.w])

    def _on_state_command(self, at: _ArmTopics, msg) -> None:
        cmd = str(msg.string).strip().lower()
        h = at.arm.state_command(cmd)
        if h is not None:
            self._watch(at, h)
        self._publish_state(at, force=True)

    def _on_servo_jp(self, at: _ArmTopics, msg) -> None:
        at.arm.servo_jp(self._joints(at, msg))

    def _on_servo_jv(self, at: _ArmTopics, msg) -> None:
        at.arm.servo_jv(self._joints(at, msg, "velocity"))

    def _on_servo_cp(self, at: _ArmTopics, msg) -> None:
        at.arm.servo_cp(self._pose(at, msg))

    def _on_servo_cv(self, at: _ArmTopics, msg) -> None:
        fid = msg.header.frame_id.lstrip("/")
        if fid and fid != at.frame:
            raise ConfigurationError(f"twist in frame {fid!r}, not {at.frame!r}")
        v, w = msg.twist.linear, msg.twist.angular
        at.arm.servo_cv(np.array([v.x, v.y, v.z, w.x, w.y, w.z], dtype=float))

    def _on_move_jp(self, at: _ArmTopics, msg) -> None:
        self._watch(at, at.arm.move_jp(self._joints(at, msg)))

    def _on_move_cp(self, at: _ArmTopics, msg) -> None:
        self._watch(at, at.arm.move_cp(self._pose(at, msg)))

    def _jaw_value(self, at: _ArmTopics, msg) -> np.ndarray:
        a = np.asarray(msg.position, dtype=float)
        n = len(at.arm.jaw.joint_names)
        if a.shape == (1,) and n > 1:
            return a[0] * np.ones(n)
        return a

    def _on_jaw_servo_jp(self, at: _ArmTopics, msg) -> None:
        at.arm.jaw.servo_jp(self._jaw_value(at, msg))

    def _on_jaw_move_jp(self, at: _ArmTopics, msg) -> None:
        self._watch(at, at.arm.jaw.move_jp(self._jaw_value(at, msg)), jaw=True)

    def _watch(self, at: _ArmTopics, handle, jaw: bool = False) -> None:
        """Publish ``is_busy`` now, and again when the move ends."""
        at.handles = [h for h in at.handles if h.is_busy()] + [handle]
        self._publish_state(at, force=True)

        def wait() -> None:
            while not handle.wait(0.1):
                if self._stop.is_set():
                    return
            self._publish_state(at, force=True)

        threading.Thread(target=wait, daemon=True, name="rcmarm-ros-move").start()

    # ------------------------------------------------------------------ output
    def _busy(self, at: _ArmTopics) -> bool:
        return bool(at.arm.is_busy() or any(h.is_busy() for h in at.handles))

    def _publish_state(self, at: _ArmTopics, force: bool = False) -> None:
        os_ = at.arm.operating_state()
        key = (os_.state, bool(os_.is_homed), self._busy(at))
        if not force and key == at.last_state:
            return
        pub = at.pubs.get("operating_state")
        if pub is None:
            return
        msg = self.crtk["OperatingState"]()
        msg.header.stamp = self.rospy.Time.now()
        msg.state, msg.is_homed, msg.is_busy = key
        at.last_state = key
        if self.record:
            at.rec_states.append((time.time(), *key))
        pub.publish(msg)
        if os_.fault and os_.state == "FAULT":
            self.log(f"{at.ns}:fault", f"{at.ns} FAULT: {os_.fault}", period=5.0)

    def _publish_arm(self, at: _ArmTopics, full: bool = True) -> None:
        """measured_js, measured_cp and setpoint_js; with ``full`` the other state topics
        too (at most :data:`SLOW_RATE`: the servo topics are what a fast loop needs)."""
        import geometry_msgs.msg as gm
        import sensor_msgs.msg as sm

        arm, rospy = at.arm, self.rospy
        stamp = rospy.Time.now()
        names = list(arm.joint_names)

        def js(pos, vel, eff=(), jn=names):
            m = sm.JointState()
            m.header.stamp = stamp
            m.name = list(jn)
            m.position, m.velocity, m.effort = list(pos), list(vel), list(eff)
            return m

        def ps(X):
            m = gm.PoseStamped()
            m.header.stamp, m.header.frame_id = stamp, at.frame
            p, q = pose_to_fields(X)
            m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, p)
            (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
             m.pose.orientation.w) = map(float, q)
            return m

        # one snapshot: measured_js, measured_cp/cv, the RCM and the incision distance all
        # of the same state (the loop runs on while we publish)
        P = at.pubs
        rob = arm.robot
        desc = rob.arm
        mjs = arm.measured_js()
        q = np.asarray(rob.home, dtype=float).copy()
        q[at.idx] = mjs.position
        qs = q.copy()
        qs[at.idx] = arm.setpoint_jp()
        qd = np.zeros_like(q)
        qd[at.idx] = mjs.velocity
        if arm.jaw is not None:
            jaw_m, jaw_s = arm.jaw.measured_jp(), arm.jaw.setpoint_jp()
            q[at.grip], qs[at.grip] = jaw_m, jaw_s
        P["measured_js"].publish(js(mjs.position, mjs.velocity, mjs.effort))
        P["measured_cp"].publish(ps(rob.pose(q, desc.eef_frame)))
        P["setpoint_js"].publish(js(qs[at.idx], ()))
        if not full:
            self._publish_state(at)
            return
        tw = rob.jacobian(q, desc.eef_frame) @ qd
        m = gm.TwistStamped()
        m.header.stamp, m.header.frame_id = stamp, at.frame
        m.twist.linear.x, m.twist.linear.y, m.twist.linear.z = map(float, tw[:3])
        m.twist.angular.x, m.twist.angular.y, m.twist.angular.z = map(float, tw[3:])
        P["measured_cv"].publish(m)
        if self.record:
            at.rec.append((stamp.to_sec(), q, qd, qs))
        P["setpoint_cp"].publish(ps(rob.pose(qs, desc.eef_frame)))
        P["rcm/measured_cp"].publish(ps(rob.pose(q, desc.rcm_frame)))
        Xi = rob.pose(q, desc.instrument_frame)
        d = line_distances(np.asarray(arm.incision_point, dtype=float), Xi[None, :3, 3],
                           (Xi[:3, :3] @ desc.instrument_axis)[None])[0]
        P["rcm/incision_distance"].publish(float(d))
        if arm.jaw is not None:
            P["jaw/measured_js"].publish(js(jaw_m, (), (), arm.jaw.joint_names))
            P["jaw/setpoint_js"].publish(js(jaw_s, (), (), arm.jaw.joint_names))
        self._publish_state(at)

    def _publish_loop(self) -> None:
        period = 1.0 / self.publish_rate
        every = max(1, round(self.publish_rate / SLOW_RATE))
        nxt = time.perf_counter()
        k = 0
        while not self._stop.is_set():
            full = k % every == 0
            k += 1
            for at in self.arms.values():
                try:
                    if at.pubs:
                        self._publish_arm(at, full)
                except Exception as e:  # noqa: BLE001 - publishing never kills the bridge
                    self.log(f"{at.ns}:publish", f"{at.ns}: publishing failed: "
                                                 f"{type(e).__name__}: {e}")
            nxt += period
            delay = nxt - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                nxt = time.perf_counter()

    def _master_watch(self) -> None:
        """Poll the master (1 Hz): while it is gone the arms hold; when it is back, every
        topic is registered again (rospy does not re-register with a restarted master)."""
        import rosgraph

        master = rosgraph.Master(self.rospy.get_name())
        pid = None
        while not self._stop.wait(1.0):
            try:
                now_pid = master.getPid()
                up = True
            except Exception:  # noqa: BLE001 - any failure to reach it: down
                up, now_pid = False, None
            if not up and self.master_up:
                self.master_up = False
                self.log("master", "the ROS master is unreachable: the arms hold until it is "
                                   "back", period=0)
                for at in self.arms.values():
                    try:
                        at.arm.hold()
                    except RcmarmError:
                        pass
            elif up and (not self.master_up or (pid is not None and now_pid != pid)):
                self.master_up = True
                self.log("master", "the ROS master is back: topics registered again",
                         period=0)
                for at in self.arms.values():
                    self._unregister(at)
                    self._register(at)
            if up:
                pid = now_pid


# ---------------------------------------------------------------- the CLI
def add_ros_parser(sub) -> None:
    p = sub.add_parser(
        "ros", help="serve arms on a ROS 1 graph with the dVRK's CRTK topics (docs/ros.md)",
        description="Run each arm's control loop and serve it on the ROS master "
                    "(ROS_MASTER_URI) under its namespace with the dVRK's topics "
                    "(/PSM1/measured_js, /PSM1/servo_cp, /PSM1/operating_state, ...) until "
                    "Ctrl-C. Needs ROS 1's rospy (Debian: python3-rospy) and a roscore.")
    p.add_argument("model", nargs="?", default="dvrk_psm_classic",
                   help="the arm's model (default: dvrk_psm_classic)")
    p.add_argument("--namespace", help="its namespace (default: the model's name, e.g. PSM1)")
    p.add_argument("--arm", action="append", default=[], metavar="NS=MODEL",
                   help="another arm to serve (repeatable), e.g. PSM2=dvrk_psm_si")
    p.add_argument("--mode", default="spherical", choices=["spherical", "full"],
                   help="control mode of Cartesian commands (default: spherical)")
    p.add_argument("--rate", type=float, default=1000.0,
                   help="control loop rate [Hz] (default 1000)")
    p.add_argument("--publish-rate", type=float, default=100.0,
                   help="rate of the state topics [Hz] (default 100, the dVRK's)")
    p.add_argument("--plant", default="kinematic",
                   help="what the loop drives: kinematic (default) or mujoco")
    p.add_argument("--disabled", action="store_true",
                   help="start DISABLED (a dVRK script enables it with state_command)")
    p.add_argument("--ip", default=None,
                   help="this node's address on the graph (sets ROS_IP; default: ROS_IP from "
                        "the environment, else 127.0.0.1, this machine only)")
    p.add_argument("--record", metavar="BAG",
                   help="record each arm's state topics into BAG when stopped (.mcap: ROS 2, "
                        ".bag: ROS 1; the full-state cycles, at most 100 Hz)")
    p.add_argument("--write-msgs", metavar="DIR",
                   help="only write the Python package crtk_msgs (OperatingState, "
                        "StringStamped) into DIR and exit: PYTHONPATH=DIR lets a dVRK script "
                        "import crtk_msgs.msg without a catkin workspace")
    p.set_defaults(func=run_ros)


def _specs(args: argparse.Namespace) -> list[tuple[str | None, str]]:
    specs: list[tuple[str | None, str]] = [(args.namespace, args.model)]
    for s in args.arm:
        ns, sep, model = s.partition("=")
        if not sep or not ns or not model:
            raise RcmarmError(f"--arm takes NS=MODEL, got {s!r}")
        specs.append((ns, model))
    return specs


def run_ros(args: argparse.Namespace) -> int:
    import warnings

    with warnings.catch_warnings():
        # rospy's own (Debian's, Python 3.11): notifyAll(), sockets left to the GC at shutdown
        warnings.filterwarnings("ignore", category=DeprecationWarning,
                                module=r"(rospy|rosgraph|genpy|roslib)(\..*)?$")
        warnings.simplefilter("ignore", ResourceWarning)
        return _run_ros(args)


def _run_ros(args: argparse.Namespace) -> int:
    import os

    from ..drive.arm import Arm
    from ..robot import load_robot

    if args.write_msgs:
        from .rosenv import write_crtk_msgs

        print(f"rcmarm ros: wrote {write_crtk_msgs(args.write_msgs)}")
        return 0
    if args.ip:
        os.environ["ROS_IP"] = args.ip
    elif not os.environ.get("ROS_HOSTNAME"):
        os.environ.setdefault("ROS_IP", "127.0.0.1")
    from ..hosts import is_loopback

    ip = os.environ.get("ROS_IP") or os.environ.get("ROS_HOSTNAME", "")
    if not is_loopback(ip):
        print(f"rcmarm: warning: the arms on ROS at {ip} are reachable from the network; ROS 1 "
              "has no authentication", file=sys.stderr)
    import_rospy()  # fails here, naming what to install, before anything starts
    check_master()
    arms: dict[str, Any] = {}
    for ns, model in _specs(args):
        robot = load_robot(model)
        name = check_namespace(ns or robot.name)
        if name in arms:
            raise RcmarmError(f"two arms in namespace {name}: give --namespace / NS=MODEL")
        arms[name] = Arm(robot, name=name[1:], mode=args.mode, rate=args.rate,
                         plant=args.plant)
    for a in arms.values():
        a.start(enable=not args.disabled)
    bridge = RosBridge(arms, publish_rate=args.publish_rate, record=args.record)
    try:
        bridge.start()
        uri = os.environ.get("ROS_MASTER_URI", "http://localhost:11311")
        for ns, a in arms.items():
            print(f"rcmarm ros: arm {ns} ({a.robot.name}, {a.controller.name}, {a.rate:g} Hz, "
                  f"{a.plant.name} plant) on {uri}, state topics at {args.publish_rate:g} Hz",
                  flush=True)
        print("rcmarm ros: Ctrl-C to stop", flush=True)
        bridge.spin()
    except KeyboardInterrupt:
        pass
    finally:
        bridge.close()
        for ns, a in arms.items():
            st = a.stream_stats()
            print(f"rcmarm ros: {ns}: servo set-points received {st['received']}, applied "
                  f"{st['applied']}", flush=True)
        for f in bridge.written:
            print(f"rcmarm ros: wrote {f}", flush=True)
    print("rcmarm ros: stopped", flush=True)
    return 0
