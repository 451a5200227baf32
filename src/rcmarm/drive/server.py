"""The arm server: one or more :class:`~rcmarm.Arm` objects behind a ZeroMQ ROUTER socket.

``rcmarm serve`` runs one; :func:`rcmarm.connect` talks to it (docs/drive.md has the messages).
Every request gets a reply — an error reply for a malformed message, an unknown arm or
command, bad arguments or a refused command — and nothing a client sends stops the server or an
arm's loop. A client that disappears leaves its arm holding where it is: a stopped ``servo_*``
stream is ended by the arm's own watchdog (``stream_timeout``).

One client controls an arm at a time: the first command that moves or configures a free arm
takes its lease (``lease`` seconds, renewed by every request of its owner; ``acquire`` /
``release`` explicitly); every other client reads only (``ArmOwned``). With ``keys`` (a
directory written by ``rcmarm keys``) the transport is CURVE: clients are authenticated
against the allowed public keys and every message is encrypted. Binding beyond loopback
without keys is refused unless ``insecure=True``.
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import re
import threading
import time
from collections import OrderedDict
from collections.abc import Iterable, Mapping
from typing import Any

from .._optional import require
from ..exceptions import ArmOwned, RcmarmError, TargetRefused
from ..hosts import is_loopback
from .arm import _RT_PRIORITY, Arm
from .moves import MoveHandle
from .protocol import (
    ARM_COMMANDS,
    MAX_MESSAGE_BYTES,
    READ_COMMANDS,
    SERVER_COMMANDS,
    VERSION,
    ProtocolError,
    pack,
    unpack,
)

__all__ = ["Server", "DEFAULT_ADDRESS", "DEFAULT_LEASE", "address_host"]

log = logging.getLogger(__name__)

#: Where a server binds unless told otherwise: loopback only (no other host can reach it).
DEFAULT_ADDRESS = "tcp://127.0.0.1:5555"

#: How long [s] a client keeps an arm after its last request (it renews with every request).
DEFAULT_LEASE = 2.0
_MAX_LEASE = 3600.0

# Move handles kept for move_status / move_cancel: the newest ones (a client polls its own).
_MAX_HANDLES = 4096

# commands whose last optional argument is the instrument_out flag
_FLAGGED = ("servo_jp", "servo_jr", "servo_jv", "move_jp", "move_jr", "home")

_TCP = re.compile(r"^tcp://(\[[^\]]*\]|[^:/]*):(\*|\d+)$")


def address_host(address: str) -> str | None:
    """The host of a ``tcp://HOST:PORT`` address (``::1`` for ``tcp://[::1]:5555``), or None
    for another transport (ipc://, inproc://: local by nature)."""
    m = _TCP.match(address)
    if m is None:
        if address.startswith("tcp://"):
            raise RcmarmError(f"not a tcp://HOST:PORT address: {address!r}")
        return None
    return m.group(1).strip("[]")


def _zmq():
    with require("drive", "the arm server", needs="pyzmq"):
        import zmq
    return zmq


class Server:
    """Serve ``arms`` (an :class:`Arm`, a list of them, or a mapping name -> Arm) at
    ``address`` (``tcp://HOST:PORT``; port 0 picks a free one: see :attr:`address`).

    ``start()`` binds and serves in a background thread (also started arms that are not);
    ``serve_forever()`` serves in the calling thread until :meth:`stop`; a context manager.
    """

    def __init__(self, arms: Arm | Iterable[Arm] | Mapping[str, Arm],
                 address: str = DEFAULT_ADDRESS, *, keys: str | os.PathLike | None = None,
                 insecure: bool = False, lease: float = DEFAULT_LEASE):
        if isinstance(arms, Arm):
            arms = [arms]
        if isinstance(arms, Mapping):
            table = dict(arms)
        else:
            table = {}
            for a in arms:
                if a.name in table:
                    raise RcmarmError(f"two arms are named {a.name!r}: give each its own name")
                table[a.name] = a
        if not table:
            raise RcmarmError("a server needs at least one arm")
        self.arms: dict[str, Arm] = table
        host = address_host(address)
        if host is not None and not is_loopback(host) and keys is None and not insecure:
            raise RcmarmError(
                f"refusing to serve at {address}: it is reachable from the network and has "
                "no keys; serve with CURVE keys (keys=DIR, `rcmarm keys DIR`), or pass "
                "insecure=True (--insecure) to serve it unauthenticated and unencrypted")
        if not (isinstance(lease, (int, float)) and math.isfinite(lease)
                and 0 < lease <= _MAX_LEASE):
            raise RcmarmError(f"lease must be a number of seconds in (0, {_MAX_LEASE:g}], "
                              f"got {lease!r}")
        self.lease = float(lease)
        self.keys = keys
        self.insecure = bool(insecure)
        self._ipv6 = host is not None and ":" in host
        self._curve: tuple[bytes, bytes] | None = None
        self._allowed = None
        if keys is not None:
            from .keys import allowed_dir, server_keys

            self._curve = server_keys(keys)
            self._allowed = allowed_dir(keys)
        self._auth: Any = None
        # arm name -> (owner's routing id, lease end on time.monotonic())
        self._owners: dict[str, tuple[bytes, float]] = {}
        self.requested_address = address
        self.address = address
        self._zmq = _zmq()
        self._ctx = self._zmq.Context()
        self._sock: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._handles: OrderedDict[int, MoveHandle] = OrderedDict()
        self._ids = itertools.count(1)
        #: Requests answered, and those answered with an error.
        self.requests = 0
        self.errors = 0

    def bind(self) -> str:
        """Bind the socket (and start the arms that are not started); the bound address."""
        if self._sock is not None:
            return self.address
        zmq = self._zmq
        s = self._ctx.socket(zmq.ROUTER)
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.MAXMSGSIZE, MAX_MESSAGE_BYTES)
        s.setsockopt(zmq.ROUTER_MANDATORY, 0)  # a reply to a vanished client is dropped
        if self._ipv6:
            s.setsockopt(zmq.IPV6, 1)
        if self._curve is not None:
            from zmq.auth.thread import ThreadAuthenticator

            if self._auth is None:
                self._auth = ThreadAuthenticator(self._ctx)
                self._auth.start()
                self._auth.configure_curve(domain="*", location=str(self._allowed))
            s.curve_publickey, s.curve_secretkey = self._curve
            s.curve_server = True
        try:
            s.bind(self.requested_address)
        except zmq.ZMQError as e:
            s.close()
            raise RcmarmError(f"cannot serve at {self.requested_address}: {e}") from None
        self._sock = s
        self.address = s.getsockopt_string(zmq.LAST_ENDPOINT)
        for a in self.arms.values():
            if not a.running:
                a.start()
        return self.address

    def start(self) -> Server:
        """Bind and start answering clients on a background thread; returns the server."""
        self.bind()
        self._stop.clear()
        self._thread = threading.Thread(target=self.serve_forever, name="rcmarm-server",
                                        daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Answer requests until :meth:`stop` (polls every 50 ms for it)."""
        zmq = self._zmq
        self.bind()
        sock = self._sock
        poller = zmq.Poller()
        poller.register(sock, zmq.POLLIN)
        arms = list(self.arms.values())
        if any(a.realtime for a in arms):  # (requested: the loop sets realtime_active later)
            _realtime_below_the_loops()

        def window() -> float:
            # Python work only between the loops' periods: wait (without the interpreter
            # lock) while one is due or running; the time left before the next
            return min((a.quiet() for a in arms), default=math.inf)

        while not self._stop.is_set():
            if not poller.poll(50):
                continue
            while window() > 0:
                try:
                    frames = sock.recv_multipart(zmq.NOBLOCK)
                except zmq.Again:
                    break
                reply = self._answer(frames[1:], frames[0])
                try:
                    sock.send_multipart([frames[0], reply], zmq.NOBLOCK)
                except zmq.ZMQError:  # the client is gone or not reading: drop the reply
                    pass

    def stop(self, arms: bool = True) -> None:
        """Stop serving (and the arms, unless ``arms=False``); close the socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._sock is not None:
            self._sock.close(0)
            self._sock = None
        if arms:
            for a in self.arms.values():
                a.stop()

    def close(self) -> None:
        """Stop serving and the arms (:meth:`stop`), then end the authenticator and the ZeroMQ
        context."""
        self.stop()
        if self._auth is not None:
            self._auth.stop()
            self._auth = None
        self._ctx.term()

    def owner(self, arm: str) -> bytes | None:
        """The routing id of the client holding arm ``arm``'s lease, or None (free)."""
        o = self._owners.get(arm)
        return o[0] if o is not None and o[1] > time.monotonic() else None

    def __enter__(self) -> Server:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ requests
    def _answer(self, frames: list[bytes], client: bytes = b"") -> bytes:
        rid = None
        try:
            if len(frames) != 1:
                raise ProtocolError(f"a request is one frame, got {len(frames)}")
            msg = unpack(frames[0])
            if not isinstance(msg, dict):
                raise ProtocolError("a request is a map with id, arm, cmd, args")
            rid = msg.get("id")
            if rid is not None and (not isinstance(rid, int) or isinstance(rid, bool)):
                rid = None
                raise ProtocolError("id must be an integer")
            result = self._dispatch(msg, client)
            self.requests += 1
            return pack({"id": rid, "ok": True, "result": result})
        except Exception as e:  # noqa: BLE001 - every request gets a reply; nothing stops us
            self.requests += 1
            self.errors += 1
            kind = type(e).__name__ if isinstance(e, RcmarmError) else \
                "BadRequest"
            if kind == "BadRequest":
                log.debug("request failed", exc_info=True)
            err: dict[str, Any] = {"type": kind, "message": str(e)[:2000]}
            if isinstance(e, TargetRefused):
                err["reason"] = e.reason
            for attr in ("fault", "state"):
                v = getattr(e, attr, None)
                if isinstance(v, str):
                    err[attr] = v
            return pack({"id": rid, "ok": False, "error": err})

    def _lease(self, name: str, cmd: str, args: list, client: bytes) -> Any:
        """Ownership: a command that moves or configures the arm needs its lease (a free
        arm's is taken); any request of the owner renews it. Returns the reply of
        acquire / release, else None."""
        now = time.monotonic()
        o = self._owners.get(name)
        mine = o is not None and o[0] == client and o[1] > now
        if o is not None and o[1] <= now:
            o = None
            self._owners.pop(name, None)
        if cmd in READ_COMMANDS:
            if mine:
                self._owners[name] = (client, now + self.lease)
            return None
        if o is not None and not mine:
            raise ArmOwned(f"arm {name!r} is controlled by another client (its lease ends "
                           f"{o[1] - now:.1f} s after its last request); this client may only "
                           f"read ({cmd} refused)")
        if cmd == "release":
            self._owners.pop(name, None)
            return None
        lease = self.lease
        if cmd == "acquire" and args:
            x = args[0]
            if (isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
                    or not 0 < x <= _MAX_LEASE):
                raise ProtocolError(f"acquire: lease must be a number of seconds in (0, "
                                    f"{_MAX_LEASE:g}], got {x!r}")
            lease = float(x)
        self._owners[name] = (client, now + lease)
        return {"lease": lease} if cmd == "acquire" else None

    def _dispatch(self, msg: dict, client: bytes = b"") -> Any:
        cmd, args, name = msg.get("cmd"), msg.get("args", []), msg.get("arm", "")
        if not isinstance(cmd, str):
            raise ProtocolError("cmd must be a string")
        if not isinstance(args, list):
            raise ProtocolError("args must be a list")
        if name in ("", None):
            if cmd not in SERVER_COMMANDS:
                raise ProtocolError(f"unknown server command {cmd!r}; valid: "
                                    f"{', '.join(SERVER_COMMANDS)}")
            if cmd == "ping":
                return {"version": VERSION, "arms": list(self.arms)}
            return list(self.arms)
        if not isinstance(name, str) or name not in self.arms:
            raise ProtocolError(f"unknown arm {name!r}; this server has: "
                                f"{', '.join(self.arms)}")
        spec = ARM_COMMANDS.get(cmd)
        if spec is None:
            raise ProtocolError(f"unknown command {cmd!r}; valid: {', '.join(ARM_COMMANDS)}")
        least, most = spec[0] if isinstance(spec[0], tuple) else (spec[0], spec[0])
        if not least <= len(args) <= most:
            what = f"{least}" if least == most else f"{least} to {most}"
            raise ProtocolError(f"{cmd} takes {what} argument(s), got {len(args)}")
        arm = self.arms[name]
        owned = self._lease(name, cmd, args, client)
        if cmd in ("acquire", "release"):
            return owned
        if cmd == "info":
            return _info(arm)
        if cmd in ("measured_js", "setpoint_js"):
            return getattr(arm, cmd)()._asdict()
        if cmd == "operating_state":
            return arm.operating_state()._asdict()
        if cmd == "timing_stats":
            return arm.timing_stats().as_dict()
        if cmd == "stream_stats":
            return arm.stream_stats()
        if cmd in ("move_status", "move_cancel"):
            h = self._handles.get(args[0]) if isinstance(args[0], int) else None
            if h is None:
                raise ProtocolError(f"no move {args[0]!r} on this server")
            if cmd == "move_cancel":
                h.cancel()
                return None
            return {"status": h.status, "reason": h.reason, "busy": h.is_busy(),
                    "duration": h.duration}
        if cmd in _FLAGGED and len(args) == (0 if cmd == "home" else 1) + 1 \
                and not isinstance(args[-1], bool):
            raise ProtocolError(f"{cmd}: instrument_out must be true or false, got {args[-1]!r}")
        if cmd.startswith("jaw."):
            if arm.jaw is None:
                raise ProtocolError(f"arm {name!r} has no gripper")
            result = getattr(arm.jaw, cmd[4:])(*args)
        else:
            result = getattr(arm, cmd)(*args)
        if isinstance(result, MoveHandle):
            return self._keep(result)
        return result

    def _keep(self, h: MoveHandle) -> int:
        i = next(self._ids)
        self._handles[i] = h
        while len(self._handles) > _MAX_HANDLES:
            self._handles.popitem(last=False)
        return i


def _realtime_below_the_loops() -> None:
    """With realtime loops (SCHED_FIFO), serve under SCHED_FIFO too, below them: a server
    thread preempted by an ordinary process while it holds the interpreter lock would stall
    the loop behind it (priority inversion). It still does its Python work only between the
    loops' periods (Arm.quiet)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(_RT_PRIORITY - 10))
    except (OSError, AttributeError):
        pass


def _info(arm: Arm) -> dict:
    idx = arm._idx
    return {"name": arm.name, "robot": arm.robot.name, "joint_names": list(arm.joint_names),
            "jaw_joint_names": list(arm.jaw.joint_names) if arm.jaw else [],
            "lower": arm.robot.lower[idx], "upper": arm.robot.upper[idx],
            "velocity_limit": arm.velocity_limit, "rate": arm.rate,
            "mode": arm.controller.name, "enabled": arm.enabled, "plant": arm.plant.name,
            "state": arm.operating_state().state}
