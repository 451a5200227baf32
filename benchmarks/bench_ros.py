"""CRTK over ROS 1: the servo_jp round trip, a 1 kHz servo_cp stream, bag replay throughput.

    python benchmarks/bench_ros.py            # ~40 s
    python benchmarks/bench_ros.py --quick    # ~15 s

Needs Debian's ROS 1 (docs/ros.md); uses the master at ROS_MASTER_URI, else starts a roscore
on a free loopback port. The served arm is ``rcmarm ros dvrk_psm_classic --publish-rate
1000`` (kinematic plant, 1 kHz loop) in a child process; the client is a rospy script under the
system Python, as a dVRK script is:

1. ``servo_jp`` round trip: set-points sent at 1 kHz, each a new value of the first joint;
   the time from publishing one to the first ``measured_js`` that holds it: p50 / p99 / max;
2. ``servo_cp`` streamed at 1 kHz for 5 s: sent, received by the arm, applied by its loop;
3. bag replay: ``read_bag`` + ``replay`` of a 10 s, 1 kHz run (MCAP) in messages/s of
   measured_js + measured_cp, beside rosbags' own read + deserialize of the same messages.

Prints a markdown table (docs/ros.md).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import warnings
import xmlrpc.client
from pathlib import Path

import numpy as np

SRC = str(Path(__file__).resolve().parents[1] / "src")
sys.path.insert(0, SRC)

CLIENT = r'''
import json, sys, threading, time
import rospy, sensor_msgs.msg, geometry_msgs.msg
N, STREAM = int(sys.argv[1]), float(sys.argv[2])
rospy.init_node("bench_client", anonymous=True)
lock = threading.Lock()
sent, lat, state = {}, [], {"js": None, "best": 0}
q0 = None
STEP = 1e-6
def on_js(m):
    now = time.perf_counter()
    with lock:
        state["js"] = m
        if q0 is None:
            return
        k = int(round((m.position[0] - q0[0]) / STEP))
        if k > state["best"] and k in sent:
            for j in range(state["best"] + 1, k + 1):
                if j in sent:
                    lat.append(now - sent[j])
            state["best"] = k
rospy.Subscriber("/PSM1/measured_js", sensor_msgs.msg.JointState, on_js, queue_size=1,
                 tcp_nodelay=True)
cp = {}
rospy.Subscriber("/PSM1/measured_cp", geometry_msgs.msg.PoseStamped,
                 lambda m: cp.__setitem__("m", m), queue_size=1)
pj = rospy.Publisher("/PSM1/servo_jp", sensor_msgs.msg.JointState, queue_size=1,
                     tcp_nodelay=True)
pc = rospy.Publisher("/PSM1/servo_cp", geometry_msgs.msg.PoseStamped, queue_size=1,
                     tcp_nodelay=True)
while (state["js"] is None or "m" not in cp or pj.get_num_connections() == 0
       or pc.get_num_connections() == 0):
    time.sleep(0.01)
time.sleep(0.5)
with lock:
    q0 = list(state["js"].position)
t0 = time.perf_counter()
for k in range(1, N + 1):  # N = 0: no round trips
    m = sensor_msgs.msg.JointState()
    q = list(q0)
    q[0] += k * STEP
    m.position = q
    with lock:
        sent[k] = time.perf_counter()
    pj.publish(m)
    nxt = t0 + k * 1e-3
    while time.perf_counter() < nxt:
        time.sleep(max(0.0, nxt - time.perf_counter() - 2e-4))
time.sleep(0.5)
lost = N - len(lat)
p = cp["m"].pose
n_cp = 0
t0 = time.perf_counter()
while time.perf_counter() - t0 < STREAM:
    n_cp += 1
    m = geometry_msgs.msg.PoseStamped()
    m.pose = p
    m.pose.position.y = p.position.y + 1e-7 * (n_cp % 2)
    pc.publish(m)
    nxt = t0 + n_cp * 1e-3
    while time.perf_counter() < nxt:
        time.sleep(max(0.0, nxt - time.perf_counter() - 2e-4))
time.sleep(0.3)
print(json.dumps({"lat": lat, "lost": lost, "cp_sent": n_cp}))
'''


def _online(uri):
    try:
        return xmlrpc.client.ServerProxy(uri).getPid("/bench")[0] == 1
    except (OSError, xmlrpc.client.Error):
        return False


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bench_bags(quick):
    from rosbags.highlevel import AnyReader

    import rcmarm
    from rcmarm.ros.bags import read_bag, replay, write_run
    from rcmarm.sim import simulate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robot = rcmarm.load_robot("dvrk_psm_classic")
    X = robot.pose(robot.home, robot.arm.eef_frame)
    X[:3, 3] += [0.03, 0.02, -0.02]
    res = simulate(robot, robot.home, X, max_time=2.0 if quick else 10.0)
    with tempfile.TemporaryDirectory() as d:
        path = write_run(res, Path(d) / "run.mcap", robot)
        t = time.perf_counter()
        rep = replay(read_bag(path), robot)
        t_ours = time.perf_counter() - t
        n = rep.summary["measured_js"]["messages"] + rep.summary["measured_cp"]["messages"]
        t = time.perf_counter()
        with AnyReader([path]) as r:
            conns = [c for c in r.connections
                     if c.topic in ("/PSM1/measured_js", "/PSM1/measured_cp")]
            m = sum(1 for c, _, raw in r.messages(conns) if r.deserialize(raw, c.msgtype))
        t_rb = time.perf_counter() - t
    return n, n / t_ours, m / t_rb, len(res.t)


def _run(env, n, stream):
    """One served arm, one client run (n round trips, then a stream of ``stream`` s); the
    client's JSON and the arm's (received, applied) servo counts."""
    srv = subprocess.Popen([sys.executable, "-m", "rcmarm.cli", "ros", "dvrk_psm_classic",
                            "--publish-rate", "1000"], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        for line in srv.stdout:
            if "Ctrl-C" in line:
                break
        c = subprocess.run(["/usr/bin/python3", "-c", CLIENT, str(n), str(stream)], env=env,
                           capture_output=True, text=True, timeout=600)
        if c.returncode:
            sys.exit(c.stderr)
        out = json.loads(c.stdout.strip().splitlines()[-1])
    finally:
        srv.send_signal(signal.SIGINT)
        log, _ = srv.communicate(timeout=60)
    stats = [ln for ln in log.splitlines() if "received" in ln]
    w = stats[-1].replace(",", "").split()
    return out, int(w[w.index("received") + 1]), int(w[w.index("applied") + 1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    env = dict(os.environ, ROS_IP="127.0.0.1", PYTHONPATH=SRC)
    core = None
    if not _online(env.get("ROS_MASTER_URI", "")):
        port = _free_port()
        env["ROS_MASTER_URI"] = f"http://127.0.0.1:{port}"
        core = subprocess.Popen(["roscore", "-p", str(port)], env=env, start_new_session=True,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        while not _online(env["ROS_MASTER_URI"]):
            time.sleep(0.2)
    try:
        out, _, _ = _run(env, 1000 if a.quick else 5000, 0)
        stream, rec, app = _run(env, 0, 2 if a.quick else 5)
    finally:
        if core is not None:
            os.killpg(core.pid, signal.SIGINT)
            core.wait(timeout=30)
    lat = np.asarray(out["lat"]) * 1e3
    nb, ours, theirs, rows = bench_bags(a.quick)
    print("| measure | value |\n|---|---|")
    print(f"| servo_jp → measured_js round trip at 1 kHz (n = {len(lat)}, {out['lost']} "
          f"never seen) | p50 {np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms, "
          f"max {lat.max():.2f} ms |")
    sent = stream["cp_sent"]
    print(f"| servo_cp streamed at 1 kHz: sent / received by the arm / applied by its loop | "
          f"{sent} / {rec} ({rec / sent:.0%}) / {app} ({app / sent:.0%}) |")
    print(f"| bag replay ({rows} rows, {nb} messages): read_bag + replay | {ours:,.0f} msg/s |")
    print(f"| rosbags' own read + deserialize of the same messages | {theirs:,.0f} msg/s |")


if __name__ == "__main__":
    main()
