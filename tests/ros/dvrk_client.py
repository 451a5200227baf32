"""A dVRK-style ROS 1 client: only the dVRK's topic names and message types, no rcmarm.

Run under the system Python with Debian's rospy (``/usr/bin/python3 dvrk_client.py /PSM1``),
as a dVRK script would run. It follows crtk_python_client's semantics: ``state_command``
strings, ``operating_state`` events (a move is done when an ``operating_state`` stamped after
the command says ``is_busy = False``), ``measured_js`` / ``measured_cp`` as the latest
messages. It prints one JSON object of what it saw; the test asserts on it.
"""

import json
import math
import sys
import threading
import time

import genpy.dynamic
import geometry_msgs.msg
import rospy
import sensor_msgs.msg
import std_msgs.msg

NS = sys.argv[1]
STEPS = sys.argv[2].split(",") if len(sys.argv) > 2 else ["all"]

# crtk_msgs 1.x, from the definitions (as a dVRK workspace builds them)
_HDR = "\n" + "=" * 80 + "\nMSG: std_msgs/Header\n" + std_msgs.msg.Header._full_text
OperatingState = genpy.dynamic.generate_dynamic(
    "crtk_msgs/OperatingState",
    "std_msgs/Header header\nstring state\nbool is_homed\nbool is_busy\n" + _HDR,
)["crtk_msgs/OperatingState"]
StringStamped = genpy.dynamic.generate_dynamic(
    "crtk_msgs/StringStamped", "std_msgs/Header header\nstring string\n" + _HDR,
)["crtk_msgs/StringStamped"]


class Client:
    def __init__(self, ns):
        self.lock = threading.Condition()
        self.state = None
        self.states = []
        self.js = None
        self.cp = None
        self.inc = []
        self.errors = []
        rospy.Subscriber(ns + "/operating_state", OperatingState, self._on_state)
        rospy.Subscriber(ns + "/measured_js", sensor_msgs.msg.JointState, self._set("js"))
        rospy.Subscriber(ns + "/measured_cp", geometry_msgs.msg.PoseStamped, self._set("cp"))
        rospy.Subscriber(ns + "/rcm/incision_distance", std_msgs.msg.Float64,
                         lambda m: self.inc.append(m.data))
        rospy.Subscriber(ns + "/error", std_msgs.msg.String,
                         lambda m: self.errors.append(m.data))
        # as crtk_python_client: latched, queue of one
        self.p_state = rospy.Publisher(ns + "/state_command", StringStamped, latch=True,
                                       queue_size=1)
        self.p_move_jp = rospy.Publisher(ns + "/move_jp", sensor_msgs.msg.JointState,
                                         latch=True, queue_size=1)
        self.p_move_cp = rospy.Publisher(ns + "/move_cp", geometry_msgs.msg.PoseStamped,
                                         latch=True, queue_size=1)
        self.p_servo_cp = rospy.Publisher(ns + "/servo_cp", geometry_msgs.msg.PoseStamped,
                                          latch=True, queue_size=1)
        self.p_servo_jp = rospy.Publisher(ns + "/servo_jp", sensor_msgs.msg.JointState,
                                          latch=True, queue_size=1)

    def _on_state(self, m):
        with self.lock:
            self.state = m
            self.states.append((m.header.stamp.to_sec(), m.state, m.is_homed, m.is_busy))
            self.lock.notify_all()

    def _set(self, name):
        def cb(m):
            setattr(self, name, m)
        return cb

    def wait(self, pred, timeout=20.0):
        end = time.time() + timeout
        with self.lock:
            while not (self.state is not None and pred(self.state)):
                left = end - time.time()
                if left <= 0:
                    return False
                self.lock.wait(left)
        return True

    def state_command(self, s):
        m = StringStamped()
        m.string = s
        self.p_state.publish(m)

    def wait_done(self, start, timeout=30.0):
        """crtk's handle.wait(): an operating_state after start saying not busy."""
        return self.wait(lambda s: s.header.stamp > start and not s.is_busy, timeout)

    def saw_busy_since(self, start):
        with self.lock:
            return any(t > start.to_sec() and busy for t, _, _, busy in self.states)

    def move_jp(self, q):
        m = sensor_msgs.msg.JointState()
        m.position = list(q)
        start = rospy.Time.now()  # before the command: the arm's busy state can come first
        self.p_move_jp.publish(m)
        return start

    def pose(self, p, quat):
        m = geometry_msgs.msg.PoseStamped()
        m.pose.position.x, m.pose.position.y, m.pose.position.z = p
        (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
         m.pose.orientation.w) = quat
        return m

    def cp_fields(self):
        c = self.cp.pose
        return ([c.position.x, c.position.y, c.position.z],
                [c.orientation.x, c.orientation.y, c.orientation.z, c.orientation.w])


def dist(a, b):
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b, strict=True)))


def main():
    rospy.init_node("dvrk_script", anonymous=True)
    c = Client(NS)
    out = {}
    ok = c.wait(lambda s: True, 20)
    end = time.time() + 20
    while (c.js is None or c.cp is None) and time.time() < end:
        time.sleep(0.05)
    out["connected"] = ok and c.js is not None
    if not out["connected"]:
        print(json.dumps(out))
        return
    time.sleep(0.5)  # the publishers' connections to the arm's subscribers
    out["initial_state"] = [c.state.state, c.state.is_homed, c.state.is_busy]
    out["joint_names"] = list(c.js.name)

    # disabled: a move is refused, nothing moves
    c.state_command("disable")
    out["disabled"] = c.wait(lambda s: s.state == "DISABLED")
    q0 = list(c.js.position)
    c.move_jp([q + 0.05 for q in q0])
    time.sleep(1.0)
    out["moved_while_disabled"] = dist(c.js.position, q0)
    out["errors_while_disabled"] = list(c.errors)

    # enable, home (as dvrk's arm.enable(); arm.home())
    c.state_command("enable")
    out["enabled"] = c.wait(lambda s: s.state == "ENABLED")
    start = rospy.Time.now()
    c.state_command("home")
    out["homed"] = c.wait(lambda s: s.header.stamp > start and s.is_homed and not s.is_busy)

    # move_jp: busy, then done at the goal
    q0 = list(c.js.position)
    goal = list(q0)
    goal[0] += 0.1
    goal[2] += 0.01
    start = c.move_jp(goal)
    out["move_jp_done"] = c.wait_done(start)
    out["move_jp_saw_busy"] = c.saw_busy_since(start)
    time.sleep(0.1)
    out["move_jp_goal"] = goal
    out["move_jp_measured"] = list(c.js.position)

    # move_cp: 1 cm in x in the base frame, orientation kept
    p, quat = c.cp_fields()
    goal_p = [p[0] + 0.01, p[1], p[2] - 0.005]
    m = c.pose(goal_p, quat)
    start = rospy.Time.now()
    c.p_move_cp.publish(m)
    out["move_cp_done"] = c.wait_done(start)
    out["move_cp_saw_busy"] = c.saw_busy_since(start)
    time.sleep(0.1)
    out["move_cp_goal"] = goal_p
    out["move_cp_measured"] = c.cp_fields()[0]

    # servo_cp: a 100 Hz stream along 5 mm in y over 1 s
    p, quat = c.cp_fields()
    rate = rospy.Rate(100)
    last = p
    for k in range(101):
        last = [p[0], p[1] + 0.005 * k / 100, p[2]]
        c.p_servo_cp.publish(c.pose(last, quat))
        rate.sleep()
    time.sleep(0.5)
    out["servo_cp_last"] = last
    out["servo_cp_measured"] = c.cp_fields()[0]

    # hostile input: NaN, a far set-point, a stale stamp: the arm holds, errors are published
    n_err = len(c.errors)
    p, quat = c.cp_fields()
    c.p_servo_cp.publish(c.pose([float("nan"), p[1], p[2]], quat))
    time.sleep(0.3)
    c.p_servo_cp.publish(c.pose([p[0] + 0.5, p[1], p[2]], quat))  # 0.5 m away
    time.sleep(0.3)
    m = sensor_msgs.msg.JointState()
    m.header.stamp = rospy.Time.now() - rospy.Duration(30)
    m.position = [q + 0.001 for q in c.js.position]
    c.p_servo_jp.publish(m)
    time.sleep(0.5)
    out["hostile_moved"] = dist(c.cp_fields()[0], p)
    out["hostile_errors"] = c.errors[n_err:]
    out["incision_max"] = max(c.inc) if c.inc else None
    out["incision_samples"] = len(c.inc)
    out["final_state"] = [c.state.state, c.state.is_homed, c.state.is_busy]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
