"""The client of the arm server: :func:`connect` returns a :class:`RemoteArm` with the methods
of :class:`rcmarm.Arm`, so a script runs unchanged against a local arm or a remote one."""

from __future__ import annotations

import itertools
import threading
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import exceptions as _exc
from .._optional import require
from ..exceptions import DriveError, RemoteError
from .protocol import pack, unpack

__all__ = ["connect", "RemoteArm", "RemoteMoveHandle"]

# Errors re-raised on the client as the same rcmarm class (each takes one message).
_KNOWN = {name: getattr(_exc, name) for name in (
    "ControlError", "TargetRefused", "ConfigurationError", "ArmDescriptionError", "DriveError",
    "ArmDisabled", "MissingDependencyError", "RcmarmError")}


def connect(address: str, arm: str = "arm", timeout: float = 2.0) -> RemoteArm:
    """Connect to arm ``arm`` of the server at ``address`` (``tcp://HOST:PORT``).

    ``timeout`` [s]: how long a request waits for its reply before :class:`DriveError`.
    Raises :class:`DriveError` when no server answers, :class:`RemoteError`-like errors when
    the server has no such arm.
    """
    return RemoteArm(address, arm, timeout)


class _Channel:
    """One DEALER socket, one request at a time (a lock), replies matched by id."""

    def __init__(self, address: str, timeout: float):
        with require("drive", "the arm client", needs="pyzmq"):
            import zmq
        self._zmq = zmq
        self.address = address
        self.timeout = timeout
        self._ctx = zmq.Context()
        self._sock = self._ctx.socket(zmq.DEALER)
        self._sock.setsockopt(zmq.LINGER, 0)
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
                    raise DriveError(f"no reply from the rcmarm server at {self.address} "
                                     f"within {self.timeout:g} s ({cmd})")
                reply = unpack(self._sock.recv())
                if isinstance(reply, dict) and reply.get("id") == rid:
                    break  # an older reply (of a request that timed out) is dropped
        if reply.get("ok"):
            return reply.get("result")
        err = reply.get("error") or {}
        kind, message = str(err.get("type", "")), str(err.get("message", ""))
        cls = _KNOWN.get(kind)
        raise cls(message) if cls is not None else RemoteError(f"{kind}: {message}", kind)

    def close(self) -> None:
        self._sock.close(0)
        self._ctx.term()


def _vec(x) -> NDArray[np.float64]:
    return np.asarray(x, dtype=float)


class RemoteMoveHandle:
    """A move running on a server: the methods and statuses of
    :class:`~rcmarm.drive.moves.MoveHandle` (``wait`` polls the server every 5 ms)."""

    def __init__(self, arm: RemoteArm, move_id: int, kind: str):
        self._arm, self.id, self.kind = arm, move_id, kind
        self.status, self.reason, self.duration = "moving", "", 0.0

    def _poll(self) -> dict:
        s = self._arm._call("move_status", self.id)
        self.status, self.reason, self.duration = s["status"], s["reason"], s["duration"]
        return s

    def is_busy(self) -> bool:
        return bool(self._poll()["busy"])

    def wait(self, timeout: float | None = None) -> bool:
        end = None if timeout is None else time.monotonic() + timeout
        while self.is_busy():
            if end is not None and time.monotonic() >= end:
                break
            time.sleep(0.005)
        return self.status == "done"

    def cancel(self) -> None:
        self._arm._call("move_cancel", self.id)

    def __repr__(self) -> str:
        return f"RemoteMoveHandle({self.kind}, {self.status})"



class RemoteJaw:
    """The gripper of a remote arm (:class:`~rcmarm.drive.arm.Jaw`'s methods)."""

    def __init__(self, arm: RemoteArm, names: tuple[str, ...]):
        self._arm, self.joint_names = arm, names

    def measured_jp(self) -> NDArray[np.float64]:
        return _vec(self._arm._call("jaw.measured_jp"))

    def setpoint_jp(self) -> NDArray[np.float64]:
        return _vec(self._arm._call("jaw.setpoint_jp"))

    def servo_jp(self, v: float | ArrayLike) -> None:
        self._arm._call("jaw.servo_jp", np.asarray(v, dtype=float).tolist())

    def move_jp(self, v: float | ArrayLike) -> RemoteMoveHandle:
        i = self._arm._call("jaw.move_jp", np.asarray(v, dtype=float).tolist())
        return RemoteMoveHandle(self._arm, i, "jaw.move_jp")


class RemoteArm:
    """An arm on an rcmarm server, with :class:`rcmarm.Arm`'s command names. Arrays come
    back as numpy arrays; errors raised there are raised here (same rcmarm class)."""

    def __init__(self, address: str, arm: str = "arm", timeout: float = 2.0):
        self._ch = _Channel(address, timeout)
        self.name = arm
        try:
            info = self._call("info")
        except Exception:
            self._ch.close()
            raise
        self.info = info
        self.joint_names: tuple[str, ...] = tuple(info["joint_names"])
        self.rate = float(info["rate"])
        jaw = tuple(info["jaw_joint_names"])
        self.jaw = RemoteJaw(self, jaw) if jaw else None

    def _call(self, cmd: str, *args: Any) -> Any:
        return self._ch.call(self.name, cmd, *args)

    def close(self) -> None:
        self._ch.close()

    def __enter__(self) -> RemoteArm:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # queries
    def measured_js(self):
        from .arm import JointState

        d = self._call("measured_js")
        return JointState(_vec(d["position"]), _vec(d["velocity"]), _vec(d["effort"]),
                          float(d["time"]), tuple(d["name"]))

    def measured_jp(self) -> NDArray[np.float64]:
        return _vec(self._call("measured_jp"))

    def measured_jv(self) -> NDArray[np.float64]:
        return _vec(self._call("measured_jv"))

    def measured_cp(self) -> NDArray[np.float64]:
        return _vec(self._call("measured_cp"))

    def measured_cv(self) -> NDArray[np.float64]:
        return _vec(self._call("measured_cv"))

    def setpoint_jp(self) -> NDArray[np.float64]:
        return _vec(self._call("setpoint_jp"))

    def setpoint_cp(self) -> NDArray[np.float64]:
        return _vec(self._call("setpoint_cp"))

    def measured_rcm(self) -> NDArray[np.float64]:
        return _vec(self._call("measured_rcm"))

    def incision_distance(self) -> float:
        return float(self._call("incision_distance"))

    def timing_stats(self) -> dict:
        return dict(self._call("timing_stats"))

    def reset_timing(self) -> None:
        self._call("reset_timing")

    def stream_stats(self) -> dict[str, int]:
        return dict(self._call("stream_stats"))

    @property
    def enabled(self) -> bool:
        return bool(self._call("info")["enabled"])

    # commands
    def servo_jp(self, q: ArrayLike) -> None:
        self._call("servo_jp", _wire(q))

    def servo_cp(self, X: ArrayLike, twist: ArrayLike | None = None) -> None:
        if twist is None:
            self._call("servo_cp", _wire(X))
        else:
            self._call("servo_cp", _wire(X), _wire(twist))

    def move_jp(self, q: ArrayLike) -> RemoteMoveHandle:
        return RemoteMoveHandle(self, self._call("move_jp", _wire(q)), "move_jp")

    def move_cp(self, X: ArrayLike) -> RemoteMoveHandle:
        return RemoteMoveHandle(self, self._call("move_cp", _wire(X)), "move_cp")

    def hold(self) -> None:
        self._call("hold")

    def enable(self) -> None:
        self._call("enable")

    def disable(self) -> None:
        self._call("disable")

    def __repr__(self) -> str:
        return f"RemoteArm({self.name!r} at {self._ch.address})"


def _wire(x: ArrayLike) -> Any:
    try:
        return np.asarray(x, dtype=float).tolist()
    except (TypeError, ValueError):
        raise _exc.ConfigurationError(f"expected numbers, got {x!r}") from None
