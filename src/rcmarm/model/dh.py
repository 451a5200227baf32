"""The dVRK's kinematic configuration (DH json) as a model source.

The da Vinci Research Kit (sawIntuitiveResearchKit) describes an arm in
``share/kinematic/<ARM>.json`` and an instrument in ``share/tool/<TOOL>.json``::

    {"DH": {"convention": "modified",          // or "standard"
            "joints": [                        // "links" in older files
              {"name": "yaw", "alpha": 1.5708, "A": 0.0, "theta": 0.0, "D": 0.0,
               "type": "revolute", "mode": "active", "offset": 1.5708,
               "qmin": -1.588, "qmax": 1.588, ...}, ...]},
     "tooltip_offset": [[...4x4...]],         // tool files: the tip in the last DH frame
     "jaw": {"qmin": ..., "qmax": ...}}        // tool files: the gripper's range

:func:`read_dh` turns one arm file (and optionally one tool file, whose DH rows are appended
after the arm's) into the same :class:`~rcmarm.model.urdf.UrdfModel` a URDF gives, so every
part of rcmarm works on it unchanged:

- one link per DH frame: ``base`` (DH frame 0) and ``<name>_link`` (DH frame i) for each row;
  the joint into ``<name>_link`` turns (revolute) or slides (prismatic) along its local z
  axis. Modified DH (Craig): ``T_i = Rx(alpha) Tx(A) Rz(theta) Tz(D)``; standard DH:
  ``T_i = Rz(theta) Tz(D) Tx(A) Rx(alpha)``, which moves about the *previous* frame's z axis,
  so a standard row gives two links: ``<name>_axis`` (moved by the joint) and the fixed
  ``<name>_link`` (the DH frame) after it.
- the joint variable is the dVRK's: ``theta + offset + q`` (revolute) or ``D + offset + q``
  (prismatic); q = 0 is the dVRK's zero, and the limits are ``qmin .. qmax``. Like cisst
  (``robLinkKinematics::fixUpAngle``), an ``alpha`` or ``theta`` written as ±1.5708, ±3.1415 or
  ±0.7854 is read as ±π/2, ±π, ±π/4; offsets are kept as written.
- a tool's ``tooltip_offset`` is a fixed frame ``tool_tip`` after the last DH frame (the dVRK's
  tip pose is ``T_N · tooltip_offset``); its ``jaw`` is a revolute joint ``jaw`` (link
  ``jaw_link``) about the last joint's axis, a side branch that moves no other frame (as in
  the dVRK URDFs). The tool's ``coupling`` matrices (actuator to joint positions) concern the
  motors below the joint space rcmarm works in: they are kept in :attr:`DhModel.coupling`
  and not used.
- when the first three joints are revolute, revolute, prismatic and their axes pass through
  the base origin (the dVRK PSM and ECM: an RCM arm), a fixed frame ``rcm`` is added at the
  base: the remote center.

The files are the dVRK's json dialect: ``//`` and ``/* */`` comments and trailing commas are
accepted (:func:`loads_json_with_comments`); NaN, inf and duplicate keys are refused.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..arm_io import MAX_MODEL_BYTES, read_text_limited
from ..exceptions import UnsupportedJointError, URDFError
from .urdf import UrdfJoint, UrdfLink, UrdfModel

__all__ = ["DhRow", "DhModel", "read_dh", "dh_model", "loads_json_with_comments",
           "dh_transform", "CONVENTIONS"]

CONVENTIONS = ("modified", "standard")
_TYPES = {"revolute": "revolute", "hinge": "revolute", "prismatic": "prismatic",
          "slider": "prismatic"}
_UNSUPPORTED_TYPES = ("universal", "ballsocket")
_MODES = ("active", "passive")
#: cisst's robLinkKinematics::fixUpAngle: angles users round, read at full precision.
_ROUNDED_ANGLES = {1.5708: math.pi / 2, 3.1415: math.pi, 0.7854: math.pi / 4}


# ---------------------------------------------------------------- the json dialect
def _strip_comments(text: str, what: str) -> str:
    """``text`` with comments and trailing commas replaced by blanks (newlines kept, so that
    the json parser's line and column numbers still point into the file)."""
    out = list(text)
    i, n = 0, len(text)
    pending_comma = -1  # index of a ',' not yet followed by a value
    while i < n:
        c = text[i]
        if c == '"':  # a string: copy up to the closing quote, escapes included
            pending_comma = -1
            j = i + 1
            while j < n and text[j] != '"':
                if text[j] == "\\":
                    j += 1
                elif text[j] == "\n":
                    break  # json reports the unterminated string
                j += 1
            i = j + 1
            continue
        if c == "/" and i + 1 < n and text[i + 1] == "/":
            j = text.find("\n", i)
            j = n if j < 0 else j
            for k in range(i, j):
                out[k] = " "
            i = j
            continue
        if c == "/" and i + 1 < n and text[i + 1] == "*":
            j = text.find("*/", i + 2)
            if j < 0:
                line = text.count("\n", 0, i) + 1
                raise URDFError(f"{what}: unterminated /* comment starting on line {line}")
            for k in range(i, j + 2):
                if out[k] != "\n":
                    out[k] = " "
            i = j + 2
            continue
        if c in " \t\r\n":
            i += 1
            continue
        if c in "]}" and pending_comma >= 0:
            out[pending_comma] = " "  # a trailing comma
        pending_comma = i if c == "," else -1
        i += 1
    return "".join(out)


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number json allows")


def loads_json_with_comments(text: str, what: str = "json") -> Any:
    """Parse the dVRK's json: standard json plus ``//`` and ``/* */`` comments and trailing
    commas. Refuses NaN, Infinity and duplicate keys (:class:`URDFError` naming ``what``, the
    line and the column)."""
    def pairs(items: list[tuple[str, Any]]) -> dict[str, Any]:
        d: dict[str, Any] = {}
        for k, v in items:
            if k in d:
                raise ValueError(f"duplicate key {k!r}")
            d[k] = v
        return d

    clean = _strip_comments(text, what)
    try:
        return json.loads(clean, object_pairs_hook=pairs, parse_constant=_no_constant)
    except json.JSONDecodeError as e:
        raise URDFError(f"{what}: malformed json: {e.msg} (line {e.lineno}, column "
                        f"{e.colno})") from None
    except ValueError as e:  # from the hooks: no position, name the problem
        raise URDFError(f"{what}: {e}") from None


# ---------------------------------------------------------------- DH rows
@dataclass(frozen=True)
class DhRow:
    """One DH row as read (angles after cisst's rounding rule, see the module docstring)."""

    name: str
    convention: str  # "modified" | "standard"
    type: str  # "revolute" | "prismatic"
    alpha: float
    a: float
    theta: float
    d: float
    offset: float = 0.0
    qmin: float = -math.inf
    qmax: float = math.inf
    mode: str = "active"


@dataclass(frozen=True)
class DhModel:
    """A dVRK arm (and tool) read from its DH json files, and the model built from them.

    Attributes:
        rows: the arm's DH rows, then the tool's. tooltip_offset: (4, 4) or None. jaw:
        ``(qmin, qmax)`` of the tool's jaw, or None. coupling: the tool's ``coupling``
        matrices as read (not used). rcm: True when a ``rcm`` frame was added.
        urdf: the model, as a URDF would give it.
    """

    rows: tuple[DhRow, ...]
    urdf: UrdfModel
    tooltip_offset: NDArray[np.float64] | None = None
    jaw: tuple[float, float] | None = None
    coupling: dict[str, Any] = field(default_factory=dict)
    rcm: bool = False


def _rx(a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def _rz(a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1]])


def _tx(a: float) -> NDArray[np.float64]:
    X = np.eye(4)
    X[0, 3] = a
    return X


def _tz(d: float) -> NDArray[np.float64]:
    X = np.eye(4)
    X[2, 3] = d
    return X


def dh_transform(convention: str, alpha: float, a: float, theta: float, d: float
                 ) -> NDArray[np.float64]:
    """``T_i`` of one DH row (joint value already added to theta or d)."""
    if convention == "modified":
        return _rx(alpha) @ _tx(a) @ _rz(theta) @ _tz(d)
    if convention == "standard":
        return _rz(theta) @ _tz(d) @ _tx(a) @ _rx(alpha)
    raise URDFError(f"unknown DH convention {convention!r} (valid: {', '.join(CONVENTIONS)})")


def _number(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise URDFError(f"{what} must be a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise URDFError(f"{what} is not finite: {v!r}")
    return x


def _angle(v: float) -> float:
    r = _ROUNDED_ANGLES.get(abs(v))
    return v if r is None else math.copysign(r, v)


def _rows(dh: Any, what: str, first: int, convention_default: str | None = None
          ) -> tuple[list[DhRow], str]:
    if not isinstance(dh, dict):
        raise URDFError(f"{what}: \"DH\" must be an object, got {type(dh).__name__}")
    conv = dh.get("convention", convention_default)
    if conv is None:
        raise URDFError(f"{what}: \"DH\" has no \"convention\" (valid: "
                        f"{', '.join(CONVENTIONS)})")
    if not isinstance(conv, str) or conv.lower() not in CONVENTIONS:
        raise URDFError(f"{what}: unknown DH convention {conv!r} (valid: "
                        f"{', '.join(CONVENTIONS)})")
    conv = conv.lower()
    if "joints" in dh and "links" in dh:
        raise URDFError(f"{what}: \"DH\" has both \"joints\" and \"links\"; give one")
    key = "joints" if "joints" in dh else "links"
    raw = dh.get(key)
    if raw is None:
        raise URDFError(f"{what}: \"DH\" has no \"joints\" (or \"links\") array")
    if not isinstance(raw, list) or not raw:
        raise URDFError(f"{what}: \"DH\".{key} must be a non-empty array of joints")
    rows = []
    for i, r in enumerate(raw):
        where = f"{what}: DH joint {i + 1}"
        if not isinstance(r, dict):
            raise URDFError(f"{where} must be an object, got {r!r}")
        name = r.get("name", f"joint{first + i + 1}")
        if not isinstance(name, str) or not name.strip():
            raise URDFError(f"{where}: \"name\" must be a non-empty string, got {name!r}")
        where = f"{what}: DH joint {i + 1} ({name!r})"
        missing = [k for k in ("alpha", "A", "theta", "D", "type") if k not in r]
        if missing:
            raise URDFError(f"{where}: missing {', '.join(repr(k) for k in missing)}")
        t = r["type"]
        if not isinstance(t, str):
            raise URDFError(f"{where}: \"type\" must be a string, got {t!r}")
        if t.lower() in _UNSUPPORTED_TYPES:
            raise UnsupportedJointError(f"{where}: unsupported joint type {t!r} (supported: "
                                        "revolute, prismatic)")
        if t.lower() not in _TYPES:
            raise URDFError(f"{where}: unknown joint type {t!r} (valid: revolute, "
                            "prismatic)")
        mode = r.get("mode", "active")
        if not isinstance(mode, str) or mode.lower() not in _MODES:
            raise URDFError(f"{where}: \"mode\" must be \"active\" or \"passive\", got "
                            f"{mode!r}")
        c = r.get("convention", conv)  # cisst's older files name it per link
        if not isinstance(c, str) or c.lower() not in CONVENTIONS:
            raise URDFError(f"{where}: unknown DH convention {c!r} (valid: "
                            f"{', '.join(CONVENTIONS)})")
        qmin = _number(r["qmin"], f"{where}: \"qmin\"") if "qmin" in r else -math.inf
        qmax = _number(r["qmax"], f"{where}: \"qmax\"") if "qmax" in r else math.inf
        if qmin > qmax:
            raise URDFError(f"{where}: qmin {qmin} > qmax {qmax}")
        rows.append(DhRow(
            name=name, convention=c.lower(), type=_TYPES[t.lower()],
            alpha=_angle(_number(r["alpha"], f"{where}: \"alpha\"")),
            a=_number(r["A"], f"{where}: \"A\""),
            theta=_angle(_number(r["theta"], f"{where}: \"theta\"")),
            d=_number(r["D"], f"{where}: \"D\""),
            offset=_number(r.get("offset", 0.0), f"{where}: \"offset\""),
            qmin=qmin, qmax=qmax, mode=mode.lower()))
    return rows, conv


def _matrix4(v: Any, what: str) -> NDArray[np.float64]:
    if (not isinstance(v, list) or len(v) != 4
            or not all(isinstance(r, list) and len(r) == 4 for r in v)):
        raise URDFError(f"{what} must be a 4x4 array of numbers")
    M = np.array([[_number(x, what) for x in r] for r in v])
    R = M[:3, :3]
    if (np.abs(M[3] - [0, 0, 0, 1]).max() > 1e-12
            or np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0):
        raise URDFError(f"{what} is not a rigid transform (rotation part not orthonormal "
                        "with determinant +1, or last row not 0 0 0 1)")
    return M


def _read(path: str | os.PathLike, what: str) -> tuple[Any, Path]:
    p = Path(path)
    # a regular file of bounded size (no FIFO, device or 50 GB file is read)
    text = read_text_limited(p, what, MAX_MODEL_BYTES, URDFError)
    data = loads_json_with_comments(text, str(p))
    if not isinstance(data, dict):
        raise URDFError(f"{p}: the top level must be an object")
    return data, p


def _stem(p: Path) -> str:
    name = p.name
    for suffix in (".json", ".dh", ".tool"):
        if name.lower().endswith(suffix):
            name = name[: -len(suffix)]
    return name


def read_dh(path: str | os.PathLike, tool: str | os.PathLike | None = None) -> DhModel:
    """Read a dVRK kinematic json (and a tool json) into a :class:`DhModel`.

    Raises:
        URDFError: a file is missing or malformed (the message names the file, the joint and
            the field); UnsupportedJointError: a universal or ball-socket joint.
    """
    arm, p = _read(path, "DH kinematics file")
    if "DH" not in arm:
        raise URDFError(f"{p}: no \"DH\" object (a dVRK kinematic json has "
                        "{\"DH\": {\"convention\": ..., \"joints\": [...]}})")
    rows, conv = _rows(arm["DH"], str(p), 0)
    name = _stem(p)
    tooltip = None
    jaw = None
    coupling: dict[str, Any] = {}
    if tool is not None:
        t, tp = _read(tool, "DH tool file")
        if "DH" not in t and "tooltip_offset" not in t:
            raise URDFError(f"{tp}: neither \"DH\" nor \"tooltip_offset\": not a dVRK tool "
                            "file")
        if "DH" in t:
            trows, _ = _rows(t["DH"], str(tp), len(rows), conv)
            rows += trows
        if "tooltip_offset" in t:
            tooltip = _matrix4(t["tooltip_offset"], f"{tp}: \"tooltip_offset\"")
        if "jaw" in t:
            j = t["jaw"]
            if not isinstance(j, dict):
                raise URDFError(f"{tp}: \"jaw\" must be an object with qmin and qmax")
            lo = _number(j["qmin"], f"{tp}: jaw \"qmin\"") if "qmin" in j else -math.inf
            hi = _number(j["qmax"], f"{tp}: jaw \"qmax\"") if "qmax" in j else math.inf
            if lo > hi:
                raise URDFError(f"{tp}: jaw qmin {lo} > qmax {hi}")
            jaw = (lo, hi)
        raw_c = t.get("coupling", {})
        if not isinstance(raw_c, dict):
            raise URDFError(f"{tp}: \"coupling\" must be an object")
        coupling = dict(raw_c)
        name = f"{name} + {_stem(tp)}"
    return dh_model(rows, name=name, tooltip_offset=tooltip, jaw=jaw, coupling=coupling,
                    path=p.resolve())


def _axis_passes_origin(X: NDArray[np.float64], tol: float = 1e-9) -> bool:
    """Does the z axis of frame X pass through the base origin?"""
    p, z = X[:3, 3], X[:3, 2]
    return bool(np.linalg.norm(p - (p @ z) * z) <= tol)


def dh_model(rows: list[DhRow] | tuple[DhRow, ...], name: str = "dh",
             tooltip_offset: NDArray[np.float64] | None = None,
             jaw: tuple[float, float] | None = None, coupling: dict[str, Any] | None = None,
             path: Path | None = None) -> DhModel:
    """Build the model of DH ``rows`` (see the module docstring for its links and joints)."""
    rows = tuple(rows)
    names = [r.name for r in rows]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise URDFError(f"{name}: DH joint names used twice: {', '.join(dup)}")
    z = np.array([0.0, 0.0, 1.0])
    links = [UrdfLink("base")]
    joints: list[UrdfJoint] = []
    parent = "base"
    X = np.eye(4)  # pose of the current DH frame at q = 0, base frame
    axes: list[NDArray[np.float64]] = []  # each joint's frame at q = 0 (its axis is z)
    moving = "base"
    for r in rows:
        th, d = (r.theta + r.offset, r.d) if r.type == "revolute" else (r.theta, r.d + r.offset)
        child = f"{r.name}_link"
        if r.convention == "modified":
            origin = _rx(r.alpha) @ _tx(r.a) @ _rz(th) @ _tz(d)
            joints.append(UrdfJoint(r.name, r.type, parent, child, origin, z, r.qmin, r.qmax))
            links.append(UrdfLink(child))
            X = X @ origin
            axes.append(X)
            moving = child
        else:
            ax = f"{r.name}_axis"
            origin = _rz(th) @ _tz(d)
            joints.append(UrdfJoint(r.name, r.type, parent, ax, origin, z, r.qmin, r.qmax))
            links.append(UrdfLink(ax))
            X = X @ origin
            axes.append(X)
            moving = ax
            fixed = _tx(r.a) @ _rx(r.alpha)
            joints.append(UrdfJoint(f"{r.name}_dh", "fixed", ax, child, fixed, z))
            links.append(UrdfLink(child))
            X = X @ fixed
        parent = child
    taken = {lk.name for lk in links}
    if tooltip_offset is not None:
        if "tool_tip" in taken:
            raise URDFError(f"{name}: a DH joint named 'tool' clashes with the tool_tip frame")
        joints.append(UrdfJoint("tool_tip_fixed", "fixed", parent, "tool_tip",
                                np.array(tooltip_offset, dtype=float), z))
        links.append(UrdfLink("tool_tip"))
    if jaw is not None:
        if "jaw" in names or "jaw_link" in taken:
            raise URDFError(f"{name}: the tool's jaw clashes with a DH joint named 'jaw'")
        joints.append(UrdfJoint("jaw", "revolute", moving, "jaw_link", np.eye(4), z,
                                jaw[0], jaw[1]))
        links.append(UrdfLink("jaw_link"))
    rcm = (len(rows) >= 3 and [r.type for r in rows[:3]] == ["revolute", "revolute",
                                                               "prismatic"]
           and all(_axis_passes_origin(A) for A in axes[:3])
           and np.linalg.norm(np.cross(axes[0][:3, 2], axes[1][:3, 2])) > 1e-6
           and "rcm" not in taken)
    if rcm:  # the remote center: where the first axes meet, the base origin
        joints.insert(0, UrdfJoint("rcm_fixed", "fixed", "base", "rcm", np.eye(4), z))
        links.insert(1, UrdfLink("rcm"))
    urdf = UrdfModel(name, tuple(links), tuple(joints), "base", path)
    tt = None if tooltip_offset is None else np.array(tooltip_offset, dtype=float)
    return DhModel(rows, urdf, tt, jaw, dict(coupling or {}), bool(rcm))
