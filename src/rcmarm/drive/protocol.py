"""The messages of rcmarm's arm server (docs/drive.md): msgpack maps over ZeroMQ.

A client sends one request frame and receives one reply frame (a ZeroMQ DEALER talking to
the server's ROUTER, or a REQ socket)::

    request: {"id": 7, "arm": "psm1", "cmd": "servo_cp", "args": [[[1,0,0,x],...,[0,0,0,1]]]}
    reply:   {"id": 7, "ok": true, "result": null}
             {"id": 7, "ok": false, "error": {"type": "TargetRefused", "message": "..."}}

Vectors are lists of floats, poses 4×4 nested lists (row-major), in SI units and the base
frame, as in the Python API. ``id`` is the client's (any integer, echoed back); ``arm`` names
an arm of the server (``""`` for the server's own commands: ``ping``, ``list_arms``).
"""

from __future__ import annotations

import math
from typing import Any

from .._optional import require
from ..exceptions import ProtocolError as ProtocolError

__all__ = ["VERSION", "ARM_COMMANDS", "READ_COMMANDS", "SERVER_COMMANDS", "MAX_MESSAGE_BYTES",
           "pack", "unpack", "to_wire", "ProtocolError"]

#: The protocol's version, in the server's ``ping`` reply.
VERSION = 2

#: Requests longer than this are refused by the transport (ZeroMQ's MAXMSGSIZE: the peer is
#: disconnected), so that a hostile client cannot make the server allocate without bound.
MAX_MESSAGE_BYTES = 1 << 16

#: The commands an arm answers: name -> (number of arguments, what the reply's result is); a
#: range ``(least, most)`` where trailing arguments are optional.
ARM_COMMANDS: dict[str, tuple[int | tuple[int, int], str]] = {
    "info": (0, "map: name, robot, joint_names, jaw_joint_names, lower, upper, "
                "velocity_limit, rate, mode, enabled, plant, state"),
    "operating_state": (0, "map: state, is_homed, is_busy, fault"),
    "is_busy": (0, "bool"),
    "measured_js": (0, "map: name, position, velocity, effort, time"),
    "measured_jp": (0, "vector (m,)"),
    "measured_jv": (0, "vector (m,)"),
    "measured_jf": (0, "vector (m,)"),
    "measured_cp": (0, "pose 4x4"),
    "measured_cv": (0, "vector (6,) [v; w]"),
    "setpoint_js": (0, "map: name, position, velocity, effort, time"),
    "setpoint_jp": (0, "vector (m,)"),
    "setpoint_cp": (0, "pose 4x4"),
    "measured_rcm": (0, "vector (3,)"),
    "incision_distance": (0, "float [m]"),
    "timing_stats": (0, "map (TimingStats)"),
    "reset_timing": (0, "null"),
    "stream_stats": (0, "map: received, applied, timed_out (servo_* set-points)"),
    "servo_jp": ((1, 2), "null (args: q (m,)[, instrument_out])"),
    "servo_jr": ((1, 2), "null (args: dq (m,)[, instrument_out])"),
    "servo_jv": ((1, 2), "null (args: v (m,)[, instrument_out])"),
    "servo_cp": ((1, 2), "null (args: pose 4x4[, twist (6,) [v; w] fed forward])"),
    "servo_cr": ((1, 2), "null (args: increment 4x4[, twist (6,)])"),
    "servo_cv": (1, "null (args: twist (6,) [v; w])"),
    "move_jp": ((1, 2), "move id (int) (args: q (m,)[, instrument_out])"),
    "move_jr": ((1, 2), "move id (int) (args: dq (m,)[, instrument_out])"),
    "move_cp": (1, "move id (int)"),
    "move_cr": (1, "move id (int) (args: increment 4x4)"),
    "move_status": (1, "map: status, reason, busy, duration"),
    "move_cancel": (1, "null"),
    "hold": (0, "null"),
    "enable": (0, "null"),
    "disable": (0, "null"),
    "pause": (0, "null"),
    "resume": (0, "null"),
    "home": ((0, 1), "move id (int) (args: [instrument_out])"),
    "unhome": (0, "null"),
    "state_command": (1, "move id (int) for home, else null"),
    "acquire": ((0, 1), "map: lease [s] (args: [lease s])"),
    "release": (0, "null"),
    "jaw.measured_jp": (0, "vector (g,)"),
    "jaw.setpoint_jp": (0, "vector (g,)"),
    "jaw.servo_jp": (1, "null"),
    "jaw.move_jp": (1, "move id (int)"),
}

#: The commands anyone may send (they read); every other arm command moves or configures the
#: arm and needs the arm's lease (:class:`~rcmarm.drive.server.Server`): it takes a free arm's
#: lease, renews its owner's, and is refused (``ArmOwned``) to any other client.
READ_COMMANDS = frozenset({
    "info", "operating_state", "is_busy", "measured_js", "measured_jp", "measured_jv",
    "measured_jf", "measured_cp", "measured_cv", "setpoint_js", "setpoint_jp", "setpoint_cp",
    "measured_rcm", "incision_distance", "timing_stats", "stream_stats", "move_status",
    "jaw.measured_jp", "jaw.setpoint_jp"})

#: The server's own commands (``arm`` is ``""``).
SERVER_COMMANDS: dict[str, tuple[int | tuple[int, int], str]] = {
    "ping": (0, "map: version, arms"),
    "list_arms": (0, "list of arm names"),
}


def _msgpack():
    with require("drive", "the arm server", needs="msgpack"):
        import msgpack
    return msgpack


def to_wire(x: Any) -> Any:
    """A result as plain msgpack types: arrays to (nested) lists, numpy scalars to floats."""
    tolist = getattr(x, "tolist", None)
    if tolist is not None:
        return tolist()
    if isinstance(x, dict):
        return {k: to_wire(v) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return [to_wire(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return x  # msgpack carries inf/nan as IEEE doubles
    return x


def pack(obj: Any) -> bytes:
    return _msgpack().packb(to_wire(obj), use_bin_type=True)


def unpack(data: bytes) -> Any:
    """Decode one message (strict: no trailing bytes, string map keys)."""
    mp = _msgpack()
    try:
        return mp.unpackb(data, raw=False, strict_map_key=True)
    except (ValueError, TypeError, mp.ExtraData, mp.FormatError, mp.StackError) as e:
        raise ProtocolError(f"not a msgpack message ({type(e).__name__}: {e})") from None
