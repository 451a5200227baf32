"""The client of the arm server: :func:`connect` returns a :class:`RemoteArm` with the methods
of :class:`rcmarm.Arm`, so a script runs unchanged against a local arm or a remote one."""

from __future__ import annotations

import itertools
import math
import os
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import exceptions as _exc
from .._optional import require
from ..exceptions import DriveError, RemoteError
from .protocol import ProtocolError, pack, unpack

__all__ = ["connect", "RemoteArm", "RemoteMoveHandle"]

# Errors re-raised on the client as the same rcmarm class (each takes one message).
_KNOWN = {name: getattr(_exc, name) for name in (
    "ControlError", "ConfigurationError", "ArmDescriptionError", "DriveError",
    "ArmDisabled", "ArmNotReady", "ArmOwned", "MissingDependencyError", "RcmarmError")}


def connect(address: str, arm: str = "arm", timeout: float = 2.0, *,
            keys: str | os.PathLike | None = None, client: str = "client") -> RemoteArm:
    """Connect to arm ``arm`` of the server at ``address`` (``tcp://HOST:PORT``).

    ``timeout`` [s]: how long a request waits for its reply before :class:`DriveError`.
    ``keys``: a directory with the server's public key (``server.key``) and this client's
    secret key (``{client}.key_secret``), as ``rcmarm keys`` writes them, for a server that
    runs with CURVE keys. Raises :class:`DriveError` when no server answers (or it refuses
    the keys: CURVE says nothing to an unknown client), :class:`ProtocolError` when the
    server has no such arm or answers with a malformed reply.
    """
    return RemoteArm(address, arm, timeout, keys=keys, client=client)


class _Channel:
    """One DEALER socket, one request at a time (a lock), replies matched by id."""

    def __init__(self, address: str, timeout: float, keys: str | os.PathLike | None = None,
                 client: str = "client"):
        with require("drive", "the arm client", needs="pyzmq"):
            import zmq
        from .server import address_host

        if not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0):
            raise DriveError(f"timeout must be a positive number of seconds, got {timeout!r}")
        host = address_host(address)
        curve = None
        if keys is not None:
            from .keys import client_keys

            curve = client_keys(keys, client)
        self._zmq = zmq
        self.address = address
        self.timeout = timeout
        self._ctx = zmq.Context()
        self._sock = self._ctx.socket(zmq.DEALER)
        self._sock.setsockopt(zmq.LINGER, 0)
        if host is not None and ":" in host:
            self._sock.setsockopt(zmq.IPV6, 1)
        if curve is not None:
            self._sock.curve_serverkey, self._sock.curve_publickey, \
                self._sock.curve_secretkey = curve
        self.curve = curve is not None
        try:
            self._sock.connect(address)
        except zmq.ZMQError as e:
            self.close()
            raise DriveError(f"cannot connect to {address!r}: {e}") from None
        self._ids = itertools.count(1)
        self._lock = threading.Lock()

    def call(self, arm: str, cmd: str, *args: Any) -> Any:
        zmq = self._zmq
        with self._lock:
            rid = next(self._ids)
            self._sock.send(pack({"id": rid, "arm": arm, "cmd": cmd, "args": list(args)}))
            deadline = time.monotonic() + self.timeout
            while True:
                left = deadline - time.monotonic()
                if left <= 0 or not self._sock.poll(int(left * 1000) + 1, zmq.POLLIN):
                    hint = ("" if self.curve else "; a server with CURVE keys answers only "
                            "clients with its key (keys=DIR)")
                    raise DriveError(f"no reply from the rcmarm server at {self.address} "
                                     f"within {self.timeout:g} s ({cmd}){hint}")
                try:
                    reply = unpack(self._sock.recv())
                except ProtocolError as e:
                    raise ProtocolError(f"malformed reply from {self.address} ({cmd}): {e}"
                                        ) from None
                if isinstance(reply, dict) and reply.get("id") == rid:
                    break  # an older reply (of a request that timed out) is dropped
        ok = reply.get("ok")
        if ok is True and "result" in reply:
            return reply["result"]
        err = reply.get("error")
        if ok is not False or not isinstance(err, dict) or not isinstance(
                err.get("type"), str) or not isinstance(err.get("message"), str):
            raise ProtocolError(f"malformed reply from {self.address} ({cmd}): {reply!r:.200}")
        kind, message = err["type"], err["message"]
        if kind == "TargetRefused":
            raise _exc.TargetRefused(message, reason=str(err.get("reason", "")))
        if kind == "ArmFault":
            raise _exc.ArmFault(message, str(err.get("fault", "")))
        if kind == "ProtocolError":
            raise ProtocolError(message)
        cls = _KNOWN.get(kind)
        raise cls(message) if cls is not None else RemoteError(f"{kind}: {message}", kind)

    def close(self) -> None:
        self._sock.close(0)
        self._ctx.term()


def _vec(x, shape: tuple[int, ...] | None = None, what: str = "vector") -> NDArray[np.float64]:
    """A reply's array, checked: numbers, of ``shape`` where given; else ProtocolError."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ProtocolError(f"malformed reply: {what} must be numbers, got {x!r:.100}") from None
    if shape is not None and a.shape != shape:
        raise ProtocolError(f"malformed reply: {what} must have shape {shape}, got {a.shape}")
    if shape is None and a.ndim != 1:
        raise ProtocolError(f"malformed reply: {what} must be a vector, got shape {a.shape}")
    return a


def _map(x, keys: tuple[str, ...], what: str) -> dict:
    if not isinstance(x, dict) or any(k not in x for k in keys):
        raise ProtocolError(f"malformed reply: {what} must be a map with "
                            f"{', '.join(keys)}, got {x!r:.200}")
    return x


def _num(x, what: str, kind: Callable[[Any], Any] = float) -> Any:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ProtocolError(f"malformed reply: {what} must be a number, got {x!r:.100}")
    return kind(x)


class RemoteMoveHandle:
    """A move running on a server: the methods and statuses of
    :class:`~rcmarm.drive.moves.MoveHandle` (``wait`` polls the server every 5 ms)."""

    def __init__(self, arm: RemoteArm, move_id: int, kind: str):
        self._arm, self.id, self.kind = arm, move_id, kind
        self.status, self.reason, self.duration = "moving", "", 0.0

    def _poll(self) -> dict:
        s = _map(self._arm._call("move_status", self.id),
                 ("status", "reason", "busy", "duration"), "move_status")
        self.status, self.reason = str(s["status"]), str(s["reason"])
        self.duration = _num(s["duration"], "duration")
        return s

    def is_busy(self) -> bool:
        """True while the served move runs (asks the server)."""
        return bool(self._poll()["busy"])

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until the move ends or ``timeout`` [s] passes; True if it ended (as
        :meth:`rcmarm.drive.moves.MoveHandle.wait`)."""
        end = None if timeout is None else time.monotonic() + timeout
        while self.is_busy():
            if end is not None and time.monotonic() >= end:
                break
            time.sleep(0.005)
        return self.status == "done"

    def cancel(self) -> None:
        """Cancel the served move; the arm holds where it is."""
        self._arm._call("move_cancel", self.id)

    def __repr__(self) -> str:
        return f"RemoteMoveHandle({self.kind}, {self.status})"



class RemoteJaw:
    """The gripper of a remote arm (:class:`~rcmarm.drive.arm.Jaw`'s methods)."""

    def __init__(self, arm: RemoteArm, names: tuple[str, ...]):
        self._arm, self.joint_names = arm, names

    def measured_jp(self) -> NDArray[np.float64]:
        """Measured jaw joint positions (k,) [rad] of the served arm."""
        return _vec(self._arm._call("jaw.measured_jp"), (len(self.joint_names),), "jaw")

    def setpoint_jp(self) -> NDArray[np.float64]:
        """The served jaw's set-point (k,) [rad]."""
        return _vec(self._arm._call("jaw.setpoint_jp"), (len(self.joint_names),), "jaw")

    def servo_jp(self, v: float | ArrayLike) -> None:
        """Stream a jaw set-point [rad] (one value or k), as :class:`rcmarm.drive.arm.Jaw`."""
        self._arm._call("jaw.servo_jp", _wire(v))

    def move_jp(self, v: float | ArrayLike) -> RemoteMoveHandle:
        """A smooth jaw move to ``v`` [rad]; returns its :class:`RemoteMoveHandle`."""
        return self._arm._handle("jaw.move_jp", _wire(v))


class RemoteArm:
    """An arm on an rcmarm server, with :class:`rcmarm.Arm`'s command names. Arrays come
    back as numpy arrays (checked: a malformed reply is a :class:`ProtocolError`); errors
    raised there are raised here (same rcmarm class). The first command that moves or
    configures the arm takes its lease (:meth:`acquire`); :meth:`close` releases it."""

    def __init__(self, address: str, arm: str = "arm", timeout: float = 2.0, *,
                 keys: str | os.PathLike | None = None, client: str = "client"):
        self._ch = _Channel(address, timeout, keys, client)
        self.name = arm
        try:
            info = _map(self._call("info"), ("joint_names", "jaw_joint_names", "rate"), "info")
            self.joint_names: tuple[str, ...] = tuple(str(n) for n in info["joint_names"])
            self.rate = _num(info["rate"], "rate")
            jaw = tuple(str(n) for n in info["jaw_joint_names"])
        except Exception:
            self._ch.close()
            raise
        self.info = info
        self._m = len(self.joint_names)
        self.jaw = RemoteJaw(self, jaw) if jaw else None

    def _call(self, cmd: str, *args: Any) -> Any:
        return self._ch.call(self.name, cmd, *args)

    def _jv(self, cmd: str) -> NDArray[np.float64]:
        return _vec(self._call(cmd), (self._m,), cmd)

    def _pose(self, cmd: str) -> NDArray[np.float64]:
        return _vec(self._call(cmd), (4, 4), cmd)

    def close(self) -> None:
        """Release the arm (if this client holds it) and close the connection."""
        try:
            self._call("release")
        except Exception:  # noqa: BLE001, S110 - not the owner, or the server is gone
            pass
        self._ch.close()

    def __enter__(self) -> RemoteArm:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ownership
    def acquire(self, lease: float | None = None) -> float:
        """Take the arm (refused, :class:`ArmOwned`, while another client holds it) for
        ``lease`` seconds after this client's last request (default: the server's); the
        lease [s]."""
        r = self._call("acquire") if lease is None else self._call("acquire", float(lease))
        return _num(_map(r, ("lease",), "acquire")["lease"], "lease")

    def release(self) -> None:
        """Give the arm up: another client may take it."""
        self._call("release")

    # queries
    def _js(self, cmd: str):
        from .arm import JointState

        d = _map(self._call(cmd), ("name", "position", "velocity", "effort", "time"), cmd)
        return JointState(_vec(d["position"], (self._m,), "position"),
                          _vec(d["velocity"], (self._m,), "velocity"),
                          _vec(d["effort"], None, "effort"), _num(d["time"], "time"),
                          tuple(str(n) for n in d["name"]))

    def measured_js(self):
        """``position, velocity, effort, time`` (:class:`~rcmarm.drive.arm.JointState`)."""
        return self._js("measured_js")

    def setpoint_js(self):
        """The set-point as a CRTK joint state: as :meth:`rcmarm.Arm.setpoint_js`, on the served
        arm."""
        return self._js("setpoint_js")

    def measured_jp(self) -> NDArray[np.float64]:
        """Measured joint positions (m,) [rad, m]: as :meth:`rcmarm.Arm.measured_jp`, on the served
        arm."""
        return self._jv("measured_jp")

    def measured_jv(self) -> NDArray[np.float64]:
        """Measured joint velocities (m,) [rad/s, m/s]: as :meth:`rcmarm.Arm.measured_jv`, on the
        served arm."""
        return self._jv("measured_jv")

    def measured_jf(self) -> NDArray[np.float64]:
        """Measured joint efforts (m,) [N m, N] (a plant with efforts: MuJoCo): as
        :meth:`rcmarm.Arm.measured_jf`, on the served arm."""
        return self._jv("measured_jf")

    def measured_cp(self) -> NDArray[np.float64]:
        """Measured end-effector pose (4, 4), base frame: as :meth:`rcmarm.Arm.measured_cp`, on the
        served arm."""
        return self._pose("measured_cp")

    def measured_cv(self) -> NDArray[np.float64]:
        """Measured end-effector twist (6,) [v; w], base frame: as :meth:`rcmarm.Arm.measured_cv`,
        on the served arm."""
        return _vec(self._call("measured_cv"), (6,), "measured_cv")

    def setpoint_jp(self) -> NDArray[np.float64]:
        """Joint set-point (m,) [rad, m]: as :meth:`rcmarm.Arm.setpoint_jp`, on the served arm."""
        return self._jv("setpoint_jp")

    def setpoint_cp(self) -> NDArray[np.float64]:
        """End-effector pose (4, 4) of the set-point, base frame: as :meth:`rcmarm.Arm.setpoint_cp`,
        on the served arm."""
        return self._pose("setpoint_cp")

    def measured_rcm(self) -> NDArray[np.float64]:
        """The RCM point (3,) [m] of the measured configuration, base frame: as
        :meth:`rcmarm.Arm.measured_rcm`, on the served arm."""
        return _vec(self._call("measured_rcm"), (3,), "measured_rcm")

    def incision_distance(self) -> float:
        """Distance [m] of the instrument line from the incision point: as
        :meth:`rcmarm.Arm.incision_distance`, on the served arm."""
        return _num(self._call("incision_distance"), "incision_distance")

    def timing_stats(self) -> dict:
        """The loop's period statistics (a dict of :class:`rcmarm.drive.timing.TimingStats`'
        fields): as :meth:`rcmarm.Arm.timing_stats`, on the served arm."""
        return dict(_map(self._call("timing_stats"), ("rate", "p99", "overruns"),
                         "timing_stats"))

    def reset_timing(self) -> None:
        """Forget the loop's period statistics: as :meth:`rcmarm.Arm.reset_timing`, on the served
        arm."""
        self._call("reset_timing")

    def stream_stats(self) -> dict[str, int]:
        """Counts of the servo stream (received, applied, timed out): as
        :meth:`rcmarm.Arm.stream_stats`, on the served arm."""
        d = _map(self._call("stream_stats"), ("received", "applied"), "stream_stats")
        return {k: _num(v, k, int) for k, v in d.items()}

    def operating_state(self):
        """CRTK's ``(state, is_homed, is_busy, fault)``
        (:class:`~rcmarm.drive.arm.OperatingState`)."""
        from .arm import OperatingState

        d = _map(self._call("operating_state"), ("state", "is_homed", "is_busy", "fault"),
                 "operating_state")
        return OperatingState(str(d["state"]), bool(d["is_homed"]), bool(d["is_busy"]),
                              str(d["fault"]))

    def is_busy(self) -> bool:
        """True while a move runs: as :meth:`rcmarm.Arm.is_busy`, on the served arm."""
        return bool(self._call("is_busy"))

    @property
    def enabled(self) -> bool:
        """True in the CRTK ``ENABLED`` state: as :meth:`rcmarm.Arm.enabled`, on the served arm."""
        return bool(_map(self._call("info"), ("enabled",), "info")["enabled"])

    # commands
    def servo_jp(self, q: ArrayLike, instrument_out: bool = False) -> None:
        """Stream a joint set-point (m,) [rad, m]: as :meth:`rcmarm.Arm.servo_jp`, on the served
        arm."""
        self._call("servo_jp", _wire(q), bool(instrument_out))

    def servo_jr(self, dq: ArrayLike, instrument_out: bool = False) -> None:
        """Stream a joint set-point relative to the current one (m,): as
        :meth:`rcmarm.Arm.servo_jr`, on the served arm."""
        self._call("servo_jr", _wire(dq), bool(instrument_out))

    def servo_jv(self, v: ArrayLike, instrument_out: bool = False) -> None:
        """Stream joint velocities (m,) [rad/s, m/s]: as :meth:`rcmarm.Arm.servo_jv`, on the served
        arm."""
        self._call("servo_jv", _wire(v), bool(instrument_out))

    def servo_cp(self, X: ArrayLike, twist: ArrayLike | None = None) -> None:
        """Stream an end-effector pose (4, 4) (and its twist (6,)): as :meth:`rcmarm.Arm.servo_cp`,
        on the served arm."""
        if twist is None:
            self._call("servo_cp", _wire(X))
        else:
            self._call("servo_cp", _wire(X), _wire(twist))

    def servo_cr(self, dX: ArrayLike, twist: ArrayLike | None = None) -> None:
        """Stream a pose relative to the current set-point (4, 4): as :meth:`rcmarm.Arm.servo_cr`,
        on the served arm."""
        if twist is None:
            self._call("servo_cr", _wire(dX))
        else:
            self._call("servo_cr", _wire(dX), _wire(twist))

    def servo_cv(self, twist: ArrayLike) -> None:
        """Stream an end-effector twist (6,) [v; w]: as :meth:`rcmarm.Arm.servo_cv`, on the served
        arm."""
        self._call("servo_cv", _wire(twist))

    def _handle(self, kind: str, *args: Any) -> RemoteMoveHandle:
        return RemoteMoveHandle(self, _num(self._call(kind, *args), "move id", int), kind)

    def move_jp(self, q: ArrayLike, instrument_out: bool = False) -> RemoteMoveHandle:
        """A smooth joint move; returns its :class:`RemoteMoveHandle`: as
        :meth:`rcmarm.Arm.move_jp`, on the served arm."""
        return self._handle("move_jp", _wire(q), bool(instrument_out))

    def move_jr(self, dq: ArrayLike, instrument_out: bool = False) -> RemoteMoveHandle:
        """A smooth joint move relative to the set-point; returns its handle: as
        :meth:`rcmarm.Arm.move_jr`, on the served arm."""
        return self._handle("move_jr", _wire(dq), bool(instrument_out))

    def move_cp(self, X: ArrayLike) -> RemoteMoveHandle:
        """A smooth Cartesian move (goal checked first); returns its handle: as
        :meth:`rcmarm.Arm.move_cp`, on the served arm."""
        return self._handle("move_cp", _wire(X))

    def move_cr(self, dX: ArrayLike) -> RemoteMoveHandle:
        """A smooth Cartesian move relative to the set-point; returns its handle: as
        :meth:`rcmarm.Arm.move_cr`, on the served arm."""
        return self._handle("move_cr", _wire(dX))

    def home(self, instrument_out: bool = False) -> RemoteMoveHandle:
        """Move to home and mark the arm homed; returns the move's handle: as
        :meth:`rcmarm.Arm.home`, on the served arm."""
        return self._handle("home", bool(instrument_out))

    def state_command(self, command: str) -> RemoteMoveHandle | None:
        """A CRTK state command (``enable``, ``disable``, ``pause``, ``resume``, ``home``,
        ``unhome``): as :meth:`rcmarm.Arm.state_command`, on the served arm."""
        r = self._call("state_command", str(command))
        return None if r is None else RemoteMoveHandle(self, _num(r, "move id", int), "home")

    def hold(self) -> None:
        """Hold where the arm is (ends a stream or a move): as :meth:`rcmarm.Arm.hold`, on the
        served arm."""
        self._call("hold")

    def enable(self) -> None:
        """Enable the arm (CRTK ``ENABLED``): as :meth:`rcmarm.Arm.enable`, on the served arm."""
        self._call("enable")

    def disable(self) -> None:
        """Disable the arm (it holds; clears a fault): as :meth:`rcmarm.Arm.disable`, on the served
        arm."""
        self._call("disable")

    def pause(self) -> None:
        """Pause the arm (CRTK ``PAUSED``: it holds, commands are refused): as
        :meth:`rcmarm.Arm.pause`, on the served arm."""
        self._call("pause")

    def resume(self) -> None:
        """Resume a paused arm: as :meth:`rcmarm.Arm.resume`, on the served arm."""
        self._call("resume")

    def unhome(self) -> None:
        """Mark the arm not homed: as :meth:`rcmarm.Arm.unhome`, on the served arm."""
        self._call("unhome")

    def __repr__(self) -> str:
        return f"RemoteArm({self.name!r} at {self._ch.address})"


def _wire(x: ArrayLike) -> Any:
    try:
        return np.asarray(x, dtype=float).tolist()
    except (TypeError, ValueError):
        raise _exc.ConfigurationError(f"expected numbers, got {x!r}") from None
