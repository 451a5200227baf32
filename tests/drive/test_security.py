"""The server's ownership (one client controls an arm; the others read), CURVE
authentication and encryption over real sockets on loopback, the refusal to serve the
network without keys, IPv6 loopback, and a client that checks what comes back."""

import os
import signal
import subprocess
import sys
import threading

import msgpack
import numpy as np
import pytest
import zmq

from helpers import wait_for
from rcmarm.drive import Arm, Server, connect
from rcmarm.drive.keys import make_keys
from rcmarm.drive.protocol import ProtocolError
from rcmarm.exceptions import ArmOwned, DriveError, RcmarmError

SHORT = 0.5  # [s] the reply timeout of clients that must not get in


def _goal(client, dz=-0.002):
    X = client.setpoint_cp()
    X[2, 3] += dz
    return X


def test_one_client_controls_the_others_read():
    with Server(Arm(name="psm1"), "tcp://127.0.0.1:0", lease=30.0) as server:
        a, b = connect(server.address, "psm1"), connect(server.address, "psm1")
        try:
            h = a.move_cp(_goal(a))  # the first command takes the free arm
            assert server.owner("psm1") is not None
            for cmd in (lambda: b.move_cp(_goal(b)), b.disable, b.enable, b.hold,
                        lambda: b.servo_jp(b.setpoint_jp()), lambda: b.state_command("pause"),
                        b.acquire, lambda: h.__class__(b, h.id, "move_cp").cancel()):
                with pytest.raises(ArmOwned, match="another client"):
                    cmd()
            # b reads
            np.testing.assert_allclose(b.measured_jp(), a.measured_jp(), atol=0.05)
            assert b.operating_state().state == "ENABLED"
            assert h.wait(20.0), h.reason
            a.release()
            assert server.owner("psm1") is None
            assert b.acquire(5.0) == 5.0
            with pytest.raises(ArmOwned):
                a.disable()
            b.disable()
            assert a.operating_state().state == "DISABLED"
        finally:
            a.close()
            b.close()


def test_a_lease_expires_after_its_owner_goes_silent():
    with Server(Arm(), "tcp://127.0.0.1:0", lease=0.3) as server:
        a, b = connect(server.address), connect(server.address)
        try:
            a.hold()
            with pytest.raises(ArmOwned):
                b.hold()
            assert wait_for(lambda: server.owner("arm") is None, 10.0)
            b.hold()  # a said nothing for a lease: b takes the arm
            with pytest.raises(ArmOwned):
                a.hold()
        finally:
            a.close()
            b.close()
    with pytest.raises(RcmarmError, match="lease"):
        Server(Arm(), "tcp://127.0.0.1:0", lease=0)


def test_curve_authenticates_and_encrypts(tmp_path):
    keys = make_keys(tmp_path / "keys", ["alice"])
    stranger = make_keys(tmp_path / "other", ["alice"])  # a key pair the server never allowed
    with Server(Arm(), "tcp://127.0.0.1:0", keys=keys) as server:
        assert server._sock.getsockopt(zmq.MECHANISM) == zmq.CURVE
        alice = connect(server.address, keys=keys, client="alice", timeout=5.0)
        try:
            assert alice._ch._sock.getsockopt(zmq.MECHANISM) == zmq.CURVE
            h = alice.move_cp(_goal(alice))
            assert h.wait(20.0), h.reason
        finally:
            alice.close()
        # no keys at all: the CURVE server never answers a plain client
        with pytest.raises(DriveError, match="no reply.*CURVE"):
            connect(server.address, timeout=SHORT)
        # a client key the server does not know (with the right server key): refused
        (stranger / "server.key").unlink()
        (stranger / "server.key").write_bytes((keys / "server.key").read_bytes())
        with pytest.raises(DriveError, match="no reply"):
            connect(server.address, keys=stranger, client="alice", timeout=SHORT)
        # the wrong server key: the handshake fails
        with pytest.raises(DriveError, match="no reply"):
            connect(server.address, keys=_other_server(tmp_path, keys), client="alice",
                    timeout=SHORT)
        # a raw plain socket gets nothing either: its request never reaches the server
        answered = server.requests
        s = zmq.Context.instance().socket(zmq.DEALER)
        s.setsockopt(zmq.LINGER, 0)
        s.connect(server.address)
        s.send(msgpack.packb({"id": 1, "arm": "", "cmd": "ping", "args": []}))
        assert not s.poll(int(SHORT * 1000))
        s.close()
        assert server.requests == answered
    with pytest.raises(DriveError, match="no key file"):
        connect("tcp://127.0.0.1:1", keys=tmp_path / "nothing")
    with pytest.raises(DriveError, match="exists"):
        make_keys(keys)


def _other_server(tmp_path, keys):
    """A client directory with alice's real key but another server's public key."""
    d = make_keys(tmp_path / "third", ["x"])
    (d / "alice.key_secret").write_bytes((keys / "alice.key_secret").read_bytes())
    return d


def test_serving_the_network_without_keys_is_refused():
    with pytest.raises(RcmarmError, match="insecure"):
        Server(Arm(), "tcp://0.0.0.0:0")
    with pytest.raises(RcmarmError, match="insecure"):
        Server(Arm(), "tcp://*:0")
    with Server(Arm(), "tcp://0.0.0.0:0", insecure=True) as server:
        port = server.address.rsplit(":", 1)[1]
        c = connect(f"tcp://127.0.0.1:{port}")
        assert c.operating_state().state == "ENABLED"
        c.close()
    p = subprocess.run([sys.executable, "-m", "rcmarm.cli", "serve", "--host", "0.0.0.0",
                        "--port", "0"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--insecure" in p.stderr


def test_ipv6_loopback_serves():
    with Server(Arm(), "tcp://[::1]:0") as server:
        assert server.address.startswith("tcp://[::1]:")
        c = connect(server.address)
        assert c.operating_state().state == "ENABLED"
        c.close()
    p = subprocess.Popen([sys.executable, "-m", "rcmarm.cli", "serve", "--host", "::1",
                          "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        line = p.stdout.readline()
        assert "tcp://[::1]:" in line, line
        c = connect(line.split(" at ")[1].split()[0].strip(), timeout=10.0)
        np.testing.assert_array_equal(c.measured_jp().shape, (11,))
        c.close()
    finally:
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=20)
    assert p.returncode == 0, err


class _FakeServer:
    """A ROUTER that answers ``info`` well and everything else with ``bad(request)``."""

    def __init__(self, bad):
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.ROUTER)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.bind("tcp://127.0.0.1:0")
        self.address = self.sock.getsockopt_string(zmq.LAST_ENDPOINT)
        self.bad = bad
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        while not self.stop.is_set():
            if not self.sock.poll(20):
                continue
            ident, data = self.sock.recv_multipart()
            req = msgpack.unpackb(data)
            if req["cmd"] == "info":
                rep = {"id": req["id"], "ok": True, "result": {
                    "joint_names": ["a", "b"], "jaw_joint_names": [], "rate": 1000.0}}
                self.sock.send_multipart([ident, msgpack.packb(rep)])
            else:
                self.sock.send_multipart([ident, self.bad(req)])

    def close(self):
        self.stop.set()
        self.thread.join()
        self.sock.close()
        self.ctx.term()


@pytest.mark.parametrize("bad", [
    lambda r: b"\xc1 not msgpack",
    lambda r: msgpack.packb({"id": r["id"]}),  # no ok
    lambda r: msgpack.packb({"id": r["id"], "ok": True}),  # no result
    lambda r: msgpack.packb({"id": r["id"], "ok": False, "error": "boom"}),
    lambda r: msgpack.packb({"id": r["id"], "ok": True, "result": {"x": 1}}),
    lambda r: msgpack.packb({"id": r["id"], "ok": True, "result": [1.0, 2.0, 3.0]}),
    lambda r: msgpack.packb({"id": r["id"], "ok": True, "result": [[1, 2], [3, 4]]}),
])
def test_a_malformed_reply_is_an_rcmarm_error(bad):
    fake = _FakeServer(bad)
    try:
        c = connect(fake.address, timeout=2.0)
        for call in (c.measured_jp, c.measured_cp, c.measured_js, c.operating_state,
                     lambda: c.move_cp(np.eye(4)).is_busy()):
            with pytest.raises(RcmarmError) as e:
                call()
            assert isinstance(e.value, (ProtocolError, DriveError)), e.value
            assert not isinstance(e.value, KeyError)
        c._ch.close()
    finally:
        fake.close()


def test_keys_command(tmp_path):
    env = dict(os.environ)
    p = subprocess.run([sys.executable, "-m", "rcmarm.cli", "keys", str(tmp_path / "k"),
                        "--client", "alice", "--client", "bob"], capture_output=True,
                       text=True, timeout=60, env=env)
    assert p.returncode == 0, p.stderr
    k = tmp_path / "k"
    for f in ("server.key", "server.key_secret", "alice.key_secret", "bob.key_secret",
              "clients/alice.key", "clients/bob.key"):
        assert (k / f).is_file(), f
    assert not (k / "clients" / "alice.key_secret").exists()
    assert (k / "server.key_secret").stat().st_mode & 0o077 == 0
    p = subprocess.run([sys.executable, "-m", "rcmarm.cli", "keys", str(k)],
                       capture_output=True, text=True, timeout=60, env=env)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "exists" in p.stderr


def test_rcmarm_serve_with_keys(tmp_path):
    keys = make_keys(tmp_path / "keys", ["console"])
    p = subprocess.Popen([sys.executable, "-m", "rcmarm.cli", "serve", "--port", "0",
                          "--keys", str(keys)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        line = p.stdout.readline()
        assert "(CURVE)" in line, line
        address = line.split(" at ")[1].split()[0]
        c = connect(address, keys=keys, client="console", timeout=10.0)
        assert c.operating_state().state == "ENABLED"
        c.close()
        with pytest.raises(DriveError, match="no reply"):
            connect(address, timeout=SHORT)
    finally:
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=20)
    assert p.returncode == 0, err
