"""The arm server and its client: the same commands remotely, and a server that keeps serving
(and arms that keep holding) whatever a client sends or however it ends."""

import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import msgpack
import numpy as np
import pytest
import zmq

import rcmarm
from helpers import wait_for
from rcmarm.drive import Arm, Server, connect
from rcmarm.drive.protocol import ProtocolError
from rcmarm.exceptions import ArmDisabled, DriveError, RemoteError, TargetRefused


@pytest.fixture
def served():
    arm = Arm(name="psm1")
    server = Server(arm, "tcp://127.0.0.1:0").start()
    client = connect(server.address, "psm1")
    yield arm, server, client
    client.close()
    server.close()


def _raw(address):
    ctx = zmq.Context.instance()
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(address)
    return s


def _ask(sock, payload: bytes, timeout=2000):
    sock.send(payload)
    assert sock.poll(timeout), "no reply"
    return msgpack.unpackb(sock.recv())


def test_remote_queries_equal_the_local_arm(served):
    arm, _, client = served
    assert client.joint_names == arm.joint_names and client.rate == 1000.0
    np.testing.assert_allclose(client.measured_cp(), arm.measured_cp(), atol=1e-12)
    np.testing.assert_allclose(client.measured_jp(), arm.measured_jp(), atol=1e-12)
    np.testing.assert_allclose(client.measured_rcm(), arm.measured_rcm(), atol=1e-12)
    js = client.measured_js()
    assert js.name == arm.joint_names
    assert client.enabled
    assert client.jaw is None
    assert client.timing_stats()["rate"] == 1000.0


def test_remote_move_cp_and_move_jp(served):
    arm, _, client = served
    X = client.measured_cp()
    X[:3, 3] += [0.008, -0.004, -0.01]
    h = client.move_cp(X)
    drift = 0.0
    while h.is_busy():
        drift = max(drift, client.incision_distance())
        time.sleep(0.002)
    assert h.status == "done", h.reason
    assert np.linalg.norm(client.measured_cp()[:3, 3] - X[:3, 3]) <= arm.controller.params.p_eps
    assert drift <= 1e-6
    q1 = client.setpoint_jp()
    q1[7] += 0.01  # insertion
    hj = client.move_jp(q1)
    assert hj.wait(10.0), hj.reason
    np.testing.assert_allclose(client.measured_jp(), q1, atol=1e-12)


def test_remote_servo_cp_circle(served):
    """A 1 kHz servo_cp stream of a 1 cm circle with its feedforward twist: the tool stays on
    the circle, close behind the newest set-point, the incision held. The circle runs on the
    arm's clock (measured_js's time), not the wall clock: on a loaded machine the loop runs
    late, and a wall-clock circle ran ahead of an arm that could not have kept up (this failed
    under load: a median 0.526 mm behind for 0.5 mm)."""
    arm, _, client = served
    X0 = client.measured_cp()
    c, r, w = X0[:3, 3] - [0.01, 0, 0], 0.01, 3.1
    errs, path = [], []
    t_arm0 = client.measured_js().time
    t0 = time.perf_counter()
    n = 0
    while (t := client.measured_js().time - t_arm0) < 2.5:
        X = X0.copy()
        X[:3, 3] = c + r * np.array([math.cos(w * t), math.sin(w * t), 0.0])
        tw = [*(r * w * np.array([-math.sin(w * t), math.cos(w * t), 0.0])), 0, 0, 0]
        client.servo_cp(X, tw)
        n += 1
        if t > 0.3:
            p = client.measured_cp()[:3, 3]
            errs.append(np.linalg.norm(p - X[:3, 3]))  # behind the newest set-point
            path.append(np.hypot(abs(np.hypot(*(p - c)[:2]) - r), (p - c)[2]))  # off the circle
        nxt = t0 + n * 1e-3  # at most a 1 kHz stream
        time.sleep(max(0.0, nxt - time.perf_counter()))
    assert len(errs) > 100
    assert np.quantile(path, 0.99) <= 0.5e-3
    assert np.median(errs) <= 0.5e-3
    assert client.incision_distance() <= 1e-6
    assert arm.servo_received == n


def test_errors_come_back_as_rcmarm_errors(served):
    arm, _, client = served
    X = np.eye(4)
    X[:3, 3] = client.measured_rcm()
    with pytest.raises(TargetRefused, match="RCM"):
        client.move_cp(X)
    with pytest.raises(rcmarm.ControlError, match="4x4"):
        client.servo_cp(np.eye(3))
    client.disable()
    with pytest.raises(ArmDisabled):
        client.servo_jp(client.measured_jp())
    client.enable()
    with pytest.raises(ProtocolError, match="unknown command"):
        client._call("self_destruct")
    with pytest.raises(ProtocolError, match="unknown arm"):
        connect(served[1].address, "ecm")
    with pytest.raises(RemoteError, match="Weird: x"):  # a type the client does not know
        raise_remote(client, {"type": "Weird", "message": "x"})


def raise_remote(client, err):
    """Raise as the client does for the error reply ``err`` (a fake reply)."""
    ch = client._ch
    rid = next(ch._ids) + 1
    fake = rcmarm.drive.protocol.pack({"id": rid, "ok": False, "error": err})
    orig_send, orig_recv, orig_poll = ch._sock.send, ch._sock.recv, ch._sock.poll
    try:
        ch._sock.send = lambda data: None
        ch._sock.poll = lambda *a: True
        ch._sock.recv = lambda: fake
        ch._ids = iter([rid])
        ch.call(client.name, "info")
    finally:
        ch._sock.send, ch._sock.recv, ch._sock.poll = orig_send, orig_recv, orig_poll


@pytest.mark.parametrize("payload, word", [
    (b"\xc1\xff not msgpack", "msgpack"),
    (msgpack.packb([1, 2, 3]), "map"),
    (msgpack.packb({"id": 1, "arm": "psm1", "cmd": 5}), "cmd"),
    (msgpack.packb({"id": 1, "arm": "nope", "cmd": "measured_cp", "args": []}), "unknown arm"),
    (msgpack.packb({"id": 1, "arm": "psm1", "cmd": "servo_cp", "args": []}), "argument"),
    (msgpack.packb({"id": 1, "arm": "psm1", "cmd": "servo_cp", "args": [[[float("nan")] * 4] * 4]}), "NaN"),
    (msgpack.packb({"id": 1, "arm": "psm1", "cmd": "servo_jp", "args": ["abc"]}), "joint set-point"),
    (msgpack.packb({"id": 1, "arm": "psm1", "cmd": "move_status", "args": [999]}), "no move"),
    (msgpack.packb({"id": "x", "arm": "psm1", "cmd": "hold", "args": []}), "id"),
    (msgpack.packb({"id": 1, "arm": "psm1", "cmd": "__init__", "args": []}), "unknown command"),
    (msgpack.packb({"id": 1, "arm": "psm1", "cmd": "move_jp", "args": [[0.0] * 11, "yes"]}),
     "instrument_out must be true or false"),
    (msgpack.packb({"id": 1, "arm": "psm1", "cmd": "acquire", "args": [-1]}), "lease"),
])
def test_malformed_messages_get_error_replies_and_change_nothing(served, payload, word):
    arm, server, client = served
    q = arm.setpoint_jp()
    tick = arm._tick
    s = _raw(server.address)
    reply = _ask(s, payload)
    assert reply["ok"] is False and word in reply["error"]["message"], reply
    assert _ask(s, msgpack.packb({"id": 2, "arm": "", "cmd": "ping", "args": []}))["ok"]
    s.close()
    time.sleep(0.02)
    assert arm.running and arm._tick > tick  # the loop runs on
    np.testing.assert_array_equal(arm.setpoint_jp(), q)  # and holds
    np.testing.assert_allclose(client.measured_jp(), q)


def test_an_oversized_message_drops_that_peer_only(served):
    arm, server, client = served
    s = _raw(server.address)
    s.send(b"\x00" * (1 << 17))  # above MAX_MESSAGE_BYTES: the transport disconnects it
    assert not s.poll(300)
    s.close()
    np.testing.assert_allclose(client.measured_jp(), arm.setpoint_jp())  # others are served


def test_no_server_is_a_clear_error():
    with pytest.raises(DriveError, match="no reply"):
        connect("tcp://127.0.0.1:9", timeout=0.3)  # the discard port: nobody answers
    with pytest.raises(DriveError, match="cannot connect"):
        connect("nonsense://here")


_CLIENT = textwrap.dedent("""
    import math, sys, time
    import numpy as np
    import rcmarm
    arm = rcmarm.connect(sys.argv[1], "psm1")
    X0 = arm.measured_cp()
    print("streaming", flush=True)
    t0 = time.perf_counter()
    while True:  # until killed: a circle at 31 mm/s
        t = time.perf_counter() - t0
        X = X0.copy(); X[:3, 3] += 0.01 * np.array([math.cos(3.1 * t) - 1, math.sin(3.1 * t), 0])
        arm.servo_cp(X, [-0.031 * math.sin(3.1 * t), 0.031 * math.cos(3.1 * t), 0, 0, 0, 0])
        time.sleep(0.001)
""")


def test_a_killed_client_leaves_the_arm_holding(served, tmp_path):
    arm, server, client = served
    script = tmp_path / "client.py"
    script.write_text(_CLIENT)
    p = subprocess.Popen([sys.executable, str(script), server.address], stdout=subprocess.PIPE,
                         text=True)
    try:
        assert p.stdout.readline().strip() == "streaming"
        t_end = time.monotonic() + 10
        while arm.servo_received < 300 and time.monotonic() < t_end:
            time.sleep(0.01)
        assert arm.servo_received >= 300  # it was driving the arm
    finally:
        p.kill()
        p.wait()
    time.sleep(0.5)  # stream_timeout 50 ms: the arm settles on the last set-point
    X1 = client.measured_cp()
    time.sleep(0.3)
    np.testing.assert_array_equal(client.measured_cp(), X1)  # holding
    assert client.incision_distance() <= 1e-6
    # the killed client's lease expires (its last request was its last renewal); then the
    # arm obeys the next client
    assert wait_for(lambda: server.owner("psm1") is None, 10.0)
    X1[2, 3] -= 0.005
    assert client.move_cp(X1).wait(10.0)


def test_rcmarm_serve_command(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "rcmarm.cli", "serve", "--port", "0",
                          "--name", "left", "--arm", "right=dvrk_psm_classic"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = [p.stdout.readline() for _ in range(3)]
        assert "arm 'left'" in lines[0] and "arm 'right'" in lines[1], lines
        address = lines[0].split(" at ")[1].strip()
        left, right = connect(address, "left"), connect(address, "right")
        assert right.jaw is not None and right.joint_names[:3] == ("yaw", "pitch", "insertion")
        X = left.measured_cp()
        X[:3, 3] += [0.0, 0.005, -0.005]
        assert left.move_cp(X).wait(10.0)
        right.jaw.move_jp(0.5).wait(5.0)
        assert right.jaw.measured_jp()[0] == pytest.approx(0.5)
        left.close()
        right.close()
    finally:
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=10)
    assert p.returncode == 0, err
    assert "stopped" in err and "Traceback" not in err


def test_rcmarm_serve_bad_flags():
    p = subprocess.run([sys.executable, "-m", "rcmarm.cli", "serve", "--port", "70000"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--port" in p.stderr
    env = dict(os.environ)
    p = subprocess.run([sys.executable, "-m", "rcmarm.cli", "serve", "--arm", "x"],
                       capture_output=True, text=True, timeout=60, env=env)
    assert p.returncode == 2 and "NAME=MODEL" in p.stderr


def test_rcmarm_serve_a_mujoco_arm():
    p = subprocess.Popen([sys.executable, "-m", "rcmarm.cli", "serve", "--port", "0",
                          "--plant", "mujoco"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        line = p.stdout.readline()
        assert "mujoco plant" in line, line
        arm = connect(line.split(" at ")[1].strip())
        assert arm.info["plant"] == "mujoco"
        X = arm.measured_cp()
        X[:3, 3] += [0.0, 0.005, -0.005]
        h = arm.move_cp(X)
        assert h.wait(20.0), h.reason  # under gravity and servo lag
        assert np.linalg.norm(arm.measured_cp()[:3, 3] - X[:3, 3]) <= 1e-4
        arm.close()
    finally:
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=20)
    assert p.returncode == 0, err
