"""ROS bags in and out, with the dVRK's topic names (docs/ros.md): no ROS installation needed.

* :func:`write_run` records an rcmarm run (:class:`~rcmarm.sim.SimResult`) as a bag with the
  topics a dVRK arm publishes (``/PSM1/measured_js``, ``/PSM1/measured_cp``, ...): a ROS 2
  bag in MCAP (a ``.mcap`` file, or a bag folder) or a ROS 1 ``.bag``.
* :func:`read_bag` reads a dVRK recording (ROS 1 ``.bag``, ROS 2 ``.mcap``, ``.db3`` or a bag
  folder) into arrays; :func:`replay` recomputes the forward kinematics of its ``measured_js``
  and compares them with its ``measured_cp``, and checks the joint limits and velocities and
  the instrument line's distance from the RCM.

Bags are read and written with the ``rosbags`` package (pure Python; the ``ros`` extra).
A file is checked before ``rosbags`` parses it: every record's declared size must lie within
the file, a chunk must not declare more than :data:`MAX_CHUNK` bytes once uncompressed; a
bag that is truncated, hostile or of the wrong types is refused with a :class:`BagError`.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._optional import require
from ..exceptions import BagError
from ..kinematics.so3 import rotation_angle
from ..model.arm import line_distances
from ..outdir import replaced_whole
from .topics import CRTK_MSGS, check_namespace, fields_to_pose, pose_to_fields, ros2_type

__all__ = ["write_run", "write_series", "read_bag", "replay", "plot_replay", "check_available",
           "Recording", "ReplayReport", "MAX_CHUNK", "LIMIT_TOL"]

#: The largest chunk (uncompressed) a bag may declare [bytes]: more is refused as hostile.
MAX_CHUNK = 1 << 30
#: A recorded joint value counts as outside its limit when past it by more than this [rad, m]
#: (a stated tolerance, far above float noise: the decision does not hinge on the last bit).
LIMIT_TOL = 1e-6

_JS, _PS = "sensor_msgs/msg/JointState", "geometry_msgs/msg/PoseStamped"


def check_available() -> None:
    """Raise MissingDependencyError (naming the ``ros`` extra) unless rosbags is installed."""
    with require("ros", "the ROS bag support", needs="rosbags"):
        import rosbags.typesys  # noqa: F401


def _typestores(ros1: bool):
    with require("ros", "the ROS bag support", needs="rosbags"):
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    for name, text in CRTK_MSGS.items():
        ts.register(get_types_from_msg(text, ros2_type(name)))
    return ts


# ---------------------------------------------------------------- writing
class _Msgs:
    """Message objects of one type store (ROS 1 headers have a ``seq``)."""

    def __init__(self, ts, ros1: bool, frame: str):
        self.ts, self.ros1, self.frame = ts, ros1, frame
        T = ts.types
        self.Time, self.Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
        self.JS, self.PS, self.Pose = T[_JS], T[_PS], T["geometry_msgs/msg/Pose"]
        self.Point, self.Quat = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
        self.TS, self.Twist = T["geometry_msgs/msg/TwistStamped"], T["geometry_msgs/msg/Twist"]
        self.V3, self.F64 = T["geometry_msgs/msg/Vector3"], T["std_msgs/msg/Float64"]
        self.OS = T["crtk_msgs/msg/OperatingState"]
        self.seq = 0

    def header(self, ns: int, frame: str = ""):
        s, n = divmod(ns, 1_000_000_000)
        self.seq += 1
        kw = {"seq": self.seq} if self.ros1 else {}
        return self.Header(**kw, stamp=self.Time(sec=int(s), nanosec=int(n)), frame_id=frame)

    def js(self, ns: int, names, p, v):
        return self.JS(header=self.header(ns), name=list(names),
                       position=np.asarray(p, dtype=np.float64),
                       velocity=np.asarray(v, dtype=np.float64),
                       effort=np.zeros(0, dtype=np.float64))

    def pose(self, ns: int, X):
        p, q = pose_to_fields(X)
        return self.PS(header=self.header(ns, self.frame),
                       pose=self.Pose(position=self.Point(x=p[0], y=p[1], z=p[2]),
                                      orientation=self.Quat(x=q[0], y=q[1], z=q[2], w=q[3])))

    def twist(self, ns: int, t):
        return self.TS(header=self.header(ns, self.frame),
                       twist=self.Twist(linear=self.V3(x=t[0], y=t[1], z=t[2]),
                                        angular=self.V3(x=t[3], y=t[4], z=t[5])))

    def state(self, ns: int, state: str, homed: bool, busy: bool):
        return self.OS(header=self.header(ns), state=state, is_homed=homed, is_busy=busy)


def _run_messages(result, robot, namespace: str, start: float, M: _Msgs, states=None):
    """The messages of a run, as (topic, ROS 2 type, time [ns], message), in time order;
    ``states``: the operating_state events (t [s], state, homed, busy), else the run's own."""
    arm = robot.arm
    if arm is None:
        raise BagError("recording a run needs the arm's description (the model's .toml)")
    if tuple(robot.actuated_joint_names) != tuple(result.joint_names):
        raise BagError(f"the run is of joints {', '.join(result.joint_names)}, the model has "
                       f"{', '.join(robot.actuated_joint_names)}")
    grip = list(arm.gripper)
    idx = [i for i in range(robot.n) if i not in grip]
    names = [robot.actuated_joint_names[i] for i in idx]
    gnames = [robot.actuated_joint_names[i] for i in grip]
    q, qd = np.asarray(result.q), np.asarray(result.qd)
    q_des = np.asarray(result.plant_series.get("q_des", q))
    inc = np.asarray(result.incision_distance)
    incision = robot.pose(q[0], arm.rcm_frame)[:3, 3]
    ns0 = int(round(start * 1e9))
    out: list[tuple[str, str, int, Any]] = []
    t_ns = [ns0 + int(round(float(t) * 1e9)) for t in result.t]
    busy = result.status not in ("refused",)
    if states is None:
        states = [(float(result.t[0]), "ENABLED", True, busy)]
        if busy:
            states.append((float(result.t[-1]), "ENABLED", True, False))
    for ts_, st, homed, b in states:
        tn = ns0 + int(round(ts_ * 1e9))
        out.append((f"{namespace}/operating_state", "crtk_msgs/msg/OperatingState", tn,
                    M.state(tn, st, bool(homed), bool(b))))
    for k, tk in enumerate(t_ns):
        qk = q[k]
        out.append((f"{namespace}/measured_js", _JS, tk, M.js(tk, names, qk[idx], qd[k][idx])))
        out.append((f"{namespace}/measured_cp", _PS, tk,
                    M.pose(tk, robot.pose(qk, arm.eef_frame))))
        J = robot.jacobian(qk, arm.eef_frame)
        out.append((f"{namespace}/measured_cv", "geometry_msgs/msg/TwistStamped", tk,
                    M.twist(tk, J @ qd[k])))
        out.append((f"{namespace}/setpoint_js", _JS, tk,
                    M.js(tk, names, q_des[k][idx], np.zeros(0))))
        out.append((f"{namespace}/setpoint_cp", _PS, tk,
                    M.pose(tk, robot.pose(q_des[k], arm.eef_frame))))
        Xr = robot.pose(qk, arm.rcm_frame)
        out.append((f"{namespace}/rcm/measured_cp", _PS, tk, M.pose(tk, Xr)))
        if inc.shape == (len(t_ns),):
            d = float(inc[k])
        else:
            Xi = robot.pose(qk, arm.instrument_frame)
            d = float(line_distances(incision, Xi[None, :3, 3],
                                     (Xi[:3, :3] @ arm.instrument_axis)[None])[0])
        out.append((f"{namespace}/rcm/incision_distance", "std_msgs/msg/Float64", tk,
                    M.F64(data=d)))
        if grip:
            out.append((f"{namespace}/jaw/measured_js", _JS, tk,
                        M.js(tk, gnames, qk[grip], qd[k][grip])))
            out.append((f"{namespace}/jaw/setpoint_js", _JS, tk,
                        M.js(tk, gnames, q_des[k][grip], np.zeros(0))))
    out.sort(key=lambda m: m[2])  # stable: a period's messages keep their order
    return out


def write_series(path: str | os.PathLike, robot, t, q, qd, q_des=None, *,
                 states=None, namespace: str | None = None, start: float = 0.0) -> Path:
    """Record joint series as a bag with the dVRK's topics, as :func:`write_run` does: ``t``
    (N,) [s], ``q``, ``qd``, ``q_des`` (N, n) of every actuated joint (the gripper's
    included); ``states``: operating_state events (t [s], state, is_homed, is_busy)."""
    from types import SimpleNamespace

    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[0] == 0:
        raise BagError("nothing to record (no samples)")
    res = SimpleNamespace(joint_names=tuple(robot.actuated_joint_names), q=q,
                          qd=np.asarray(qd, dtype=float), t=np.asarray(t, dtype=float),
                          plant_series={} if q_des is None else {"q_des": np.asarray(q_des)},
                          incision_distance=np.zeros(0), status="recorded")
    return write_run(res, path, robot, namespace=namespace, start=start,
                     _states=states or [])


def write_run(result, path: str | os.PathLike, robot=None, *, namespace: str | None = None,
              start: float = 0.0, _states=None) -> Path:
    """Record a run as a ROS bag with the dVRK's topics (docs/ros.md's table).

    Args:
        result: a :class:`~rcmarm.sim.SimResult` (``rcmarm simulate``, ``simulate()``).
        path: ``*.bag``: a ROS 1 bag; ``*.mcap``: a ROS 2 bag as one MCAP file (what
            ``ros2 bag``, Foxglove, PlotJuggler and ``rosbags`` open); any other name: a
            ROS 2 bag folder (``metadata.yaml`` and an MCAP file). An existing file or folder
            there is replaced once the new bag is complete.
        robot: the run's :class:`~rcmarm.Robot` with its arm description (default: loaded from
            ``result.robot_name``'s bundled model... pass it: runs of a file model need it).
        namespace: the arm's namespace (default: the robot's name, ``PSM1`` for the bundled
            PSMs).
        start: the bag time of the run's t = 0 [s since the epoch] (default 0: the run's own
            clock, so that a bag is the same for the same run).

    Every logged row k (time ``start + t[k]``) gives ``measured_js`` / ``measured_cp`` /
    ``measured_cv`` (the measured q, its FK and J·q̇), ``setpoint_js`` / ``setpoint_cp``
    (the set-point q_des of a plant, else q), ``rcm/measured_cp``,
    ``rcm/incision_distance``, and for an arm with a gripper ``jaw/measured_js`` and
    ``jaw/setpoint_js``; ``operating_state`` is ENABLED, busy during the run, not at its end.
    Returns the path written.
    """
    if robot is None:
        from ..robot import load_robot

        robot = load_robot(result.robot_name)
    path = Path(path)
    ros1 = path.suffix == ".bag"
    ts = _typestores(ros1)
    ns = check_namespace(namespace or robot.name)
    M = _Msgs(ts, ros1, f"{ns[1:]}_base")
    msgs = _run_messages(result, robot, ns, start, M, _states)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replaced_whole(path) as st:  # the bag (a file, or a rosbag2 folder) whole
        if ros1:
            from rosbags.rosbag1 import Writer as Writer1

            with Writer1(st.path) as w:
                conns: dict[str, Any] = {}
                for topic, typ, tns, msg in msgs:
                    c = conns.get(topic)
                    if c is None:
                        c = conns[topic] = w.add_connection(topic, typ, typestore=ts,
                                                            callerid="/rcmarm")
                    w.write(c, tns, ts.serialize_ros1(msg, typ))
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            folder = st.dir / "bag"
            with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as w:
                conns = {}
                for topic, typ, tns, msg in msgs:
                    c = conns.get(topic)
                    if c is None:
                        c = conns[topic] = w.add_connection(topic, typ, typestore=ts)
                    w.write(c, tns, ts.serialize_cdr(msg, typ))
            st.path = folder / "bag.mcap" if path.suffix == ".mcap" else folder
    return path


# ---------------------------------------------------------------- checking a file
def _refuse(path: Path, why: str) -> BagError:
    return BagError(f"{path}: {why}; not read")


def _check_ros1(path: Path, size: int) -> None:
    """Walk the top-level records of a ROS 1 bag (v2.0): every declared length within the file,
    chunks at most MAX_CHUNK uncompressed."""
    with open(path, "rb") as f:
        if f.read(13) != b"#ROSBAG V2.0\n":
            raise _refuse(path, "not a ROS 1 bag (version 2.0)")
        pos = 13
        index_pos = None
        while pos < size:
            f.seek(pos)
            b = f.read(4)
            if len(b) < 4:
                raise _refuse(path, f"truncated (a record at byte {pos} is cut off)")
            (hlen,) = struct.unpack("<I", b)
            if hlen > size - pos - 8:
                raise _refuse(path, f"a record at byte {pos} declares a {hlen}-byte header, "
                                    f"past the end of the {size}-byte file (truncated or "
                                    "corrupt)")
            header = f.read(hlen)
            fields: dict[bytes, bytes] = {}
            i = 0
            while i + 4 <= len(header):
                (flen,) = struct.unpack_from("<I", header, i)
                if flen > len(header) - i - 4:
                    raise _refuse(path, f"a header field at byte {pos + 4 + i} declares "
                                        f"{flen} bytes, past its header")
                k, _, v = header[i + 4:i + 4 + flen].partition(b"=")
                fields[k] = v
                i += 4 + flen
            (dlen,) = struct.unpack("<I", f.read(4))
            if dlen > size - pos - 8 - hlen:
                raise _refuse(path, f"a record at byte {pos} declares {dlen} data bytes, past "
                                    f"the end of the {size}-byte file (truncated or corrupt)")
            op = fields.get(b"op", b"")
            if op == b"\x03" and len(fields.get(b"index_pos", b"")) == 8:  # the bag header
                (index_pos,) = struct.unpack("<Q", fields[b"index_pos"])
            elif op == b"\x05":  # a chunk
                raw = fields.get(b"size", b"")
                csize = struct.unpack("<I", raw)[0] if len(raw) == 4 else -1
                comp = fields.get(b"compression", b"")
                if csize < 0 or csize > MAX_CHUNK or (comp == b"none" and csize != dlen):
                    raise _refuse(path, f"a chunk at byte {pos} declares {csize} bytes "
                                        f"({comp.decode(errors='replace')}, {dlen} stored)")
            pos += 8 + hlen + dlen
        if index_pos is None or index_pos == 0:
            raise _refuse(path, "the bag has no index (its recording was cut off: "
                                "`rosbag reindex` it)")
        if index_pos > size:
            raise _refuse(path, f"its index is said to start at byte {index_pos}, past the end "
                                f"of the {size}-byte file (truncated)")


_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _check_mcap(path: Path, size: int) -> None:
    """Walk the records of an MCAP file: every declared length within the file, chunks at most
    MAX_CHUNK uncompressed, the footer and the closing magic present."""
    with open(path, "rb") as f:
        if f.read(8) != _MCAP_MAGIC:
            raise _refuse(path, "not an MCAP file")
        if size < 8 + 9 + 8:
            raise _refuse(path, "truncated (no footer)")
        f.seek(size - 8)
        if f.read(8) != _MCAP_MAGIC:
            raise _refuse(path, "truncated (the MCAP file does not end with its magic: its "
                                "recording was cut off)")
        pos = 8
        while pos < size - 8:
            f.seek(pos)
            b = f.read(9)
            if len(b) < 9:
                raise _refuse(path, f"truncated (a record at byte {pos} is cut off)")
            op, n = struct.unpack("<BQ", b)
            if n > size - 8 - pos - 9:
                raise _refuse(path, f"a record at byte {pos} declares {n} bytes, past the end "
                                    f"of the {size}-byte file (truncated or corrupt)")
            if op == 0x06:  # chunk: start, end, uncompressed size, crc, compression, records
                head = f.read(min(n, 32))
                if len(head) < 24:
                    raise _refuse(path, f"a chunk at byte {pos} is too short")
                usize = struct.unpack_from("<Q", head, 16)[0]
                if usize > MAX_CHUNK:
                    raise _refuse(path, f"a chunk at byte {pos} declares {usize} bytes "
                                        "uncompressed")
            elif op == 0x02:  # footer: summary start, summary offset start, crc
                foot = f.read(min(n, 20))
                if len(foot) >= 16:
                    s0, s1 = struct.unpack_from("<QQ", foot)
                    if s0 > size or s1 > size:
                        raise _refuse(path, "its footer points past the end of the file")
                return
            pos += 9 + n
        raise _refuse(path, "truncated (no MCAP footer)")


def _check_file(path: Path) -> list[Path]:
    """The files to read (a folder's storage files), each checked; raises BagError."""
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    files = sorted(path.glob("*.mcap")) + sorted(path.glob("*.db3")) if path.is_dir() else [path]
    if path.is_dir() and not files:
        raise BagError(f"{path}: a folder without a bag (.mcap or .db3 files)")
    for f in files:
        size = f.stat().st_size
        if f.suffix == ".bag":
            _check_ros1(f, size)
        elif f.suffix == ".mcap":
            _check_mcap(f, size)
        elif f.suffix == ".db3":
            with open(f, "rb") as fh:
                if fh.read(16) != b"SQLite format 3\x00":
                    raise _refuse(f, "not an SQLite (.db3) file")
        else:
            raise BagError(f"{f}: not a bag (.bag, .mcap, .db3 or a ROS 2 bag folder)")
    return files


# ---------------------------------------------------------------- reading
@dataclass
class Recording:
    """One arm's recorded series. Times [s] are the messages' header stamps (their bag time
    where a stamp is zero). ``position``, ``velocity`` (N, m): ``measured_js`` (``velocity``
    None where not recorded); ``cp`` (M, 4, 4) ``measured_cp`` in its frame ``cp_frame``."""

    path: Path
    format: str
    namespace: str
    js_topic: str
    cp_topic: str | None
    names: tuple[str, ...]
    js_t: NDArray[np.float64]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64] | None
    cp_t: NDArray[np.float64]
    cp: NDArray[np.float64]
    cp_frame: str = ""
    topics: dict[str, tuple[str, int]] = field(default_factory=dict)
    jaw_t: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    jaw: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    #: the stamps as integer nanoseconds (``js_t``, ``cp_t`` are float seconds: 0.2 µs
    #: resolution at today's epoch)
    js_ns: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    cp_ns: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


def _stamp(msg, t_bag: int) -> int:
    s = msg.header.stamp
    ns = int(s.sec) * 1_000_000_000 + int(s.nanosec)
    return ns if ns > 0 else int(t_bag)


def _namespace(topics: dict[str, tuple[str, int]], path: Path) -> str:
    cands = sorted(t[: -len("/measured_js")] for t in topics
                   if t.endswith("/measured_js") and not t.endswith("/jaw/measured_js"))
    if not cands:
        raise BagError(f"{path}: no arm's measured_js in the bag (topics: "
                       f"{', '.join(sorted(topics)) or 'none'}); name them with --topics")
    if len(cands) > 1:
        raise BagError(f"{path}: several arms recorded ({', '.join(c or '/' for c in cands)}): "
                       "pick one with --namespace, or name its topics with --topics")
    return cands[0]


def read_bag(path: str | os.PathLike, *, namespace: str | None = None,
             topics: Sequence[str] | None = None) -> Recording:
    """Read one arm's ``measured_js``, ``measured_cp`` and ``jaw/measured_js`` from a bag.

    Args:
        path: a ROS 1 ``.bag``, a ROS 2 ``.mcap`` or ``.db3`` file, or a ROS 2 bag folder.
        namespace: the arm's namespace (``/PSM1``; default: the one arm the bag holds).
        topics: instead, the ``measured_js`` topic and optionally the ``measured_cp`` topic.

    Raises:
        BagError: not a bag, truncated or hostile (see the module's doc), no arm or several,
            a topic of the wrong type, a message that does not fit the arm's series
            (joints changing count, NaN).
    """
    path = Path(path)
    files = _check_file(path)
    with require("ros", "reading ROS bags", needs="rosbags"):
        from rosbags.highlevel import AnyReader
    src = path
    if path.suffix == ".db3" and (path.parent / "metadata.yaml").exists():
        src = path.parent
    fmt = ("ros1" if path.suffix == ".bag" else
           "ros2-sqlite3" if any(f.suffix == ".db3" for f in files) else "ros2-mcap")
    try:
        with AnyReader([src], default_typestore=_typestores(fmt == "ros1")) as r:
            found: dict[str, tuple[str, int]] = {}
            for c in r.connections:
                typ, n = found.get(c.topic, (c.msgtype, 0))
                if typ != c.msgtype:
                    raise BagError(f"{path}: topic {c.topic} is recorded with two types "
                                   f"({typ}, {c.msgtype})")
                found[c.topic] = (c.msgtype, n + c.msgcount)
            if topics:
                if not 1 <= len(topics) <= 2:
                    raise BagError("--topics takes the measured_js topic and optionally the "
                                   "measured_cp topic")
                js_topic = topics[0]
                cp_topic = topics[1] if len(topics) > 1 else None
                ns = js_topic.rsplit("/", 1)[0]
            else:
                ns = check_namespace(namespace) if namespace else _namespace(found, path)
                js_topic = f"{ns}/measured_js"
                cp_topic = f"{ns}/measured_cp" if f"{ns}/measured_cp" in found else None
            jaw_topic = f"{ns}/jaw/measured_js" if f"{ns}/jaw/measured_js" in found else None
            want = {js_topic: _JS}
            if cp_topic:
                want[cp_topic] = _PS
            if jaw_topic:
                want[jaw_topic] = _JS
            for t, typ in want.items():
                if t not in found:
                    raise BagError(f"{path}: no topic {t} in the bag (topics: "
                                   f"{', '.join(sorted(found))})")
                if found[t][0] != typ:
                    raise BagError(f"{path}: topic {t} has type {found[t][0]}, not "
                                   f"{typ.replace('/msg/', '/')}")
            rec = _read_series(r, path, want, js_topic, cp_topic, jaw_topic)
    except BagError:
        raise
    except Exception as e:  # noqa: BLE001 - whatever rosbags raises on a bad file: refused
        raise BagError(f"{path}: not a readable bag ({type(e).__name__}: {e})") from None
    rec.path, rec.format, rec.namespace, rec.topics = path, fmt, ns, found
    return rec


def _read_series(r, path: Path, want: dict[str, str], js_topic: str, cp_topic: str | None,
                 jaw_topic: str | None) -> Recording:
    js_t: list[int] = []
    pos: list[NDArray[np.float64]] = []
    vel: list[NDArray[np.float64]] = []
    names: tuple[str, ...] | None = None
    cp_t: list[int] = []
    cps: list[NDArray[np.float64]] = []
    jaw_t: list[int] = []
    jaw: list[NDArray[np.float64]] = []
    frame = ""
    conns = [c for c in r.connections if c.topic in want]
    for c, t_bag, raw in r.messages(connections=conns):
        msg = r.deserialize(raw, c.msgtype)
        if c.topic == js_topic or c.topic == jaw_topic:
            p = np.asarray(msg.position, dtype=float)
            v = np.asarray(msg.velocity, dtype=float)
            if c.topic == jaw_topic:
                if p.size and np.isfinite(p).all():
                    jaw_t.append(_stamp(msg, t_bag))
                    jaw.append(p)
                continue
            if names is None:
                names = tuple(str(n) for n in msg.name)
                m = p.size
                if m == 0:
                    raise BagError(f"{path}: {js_topic}'s first message has no positions")
            if p.size != m:
                raise BagError(f"{path}: {js_topic} message {len(js_t) + 1} has {p.size} "
                               f"positions, the first had {m}")
            if not np.isfinite(p).all():
                raise BagError(f"{path}: {js_topic} message {len(js_t) + 1} holds NaN or inf")
            js_t.append(_stamp(msg, t_bag))
            pos.append(p)
            vel.append(v if v.size == m and np.isfinite(v).all() else np.full(m, np.nan))
        else:
            ps = msg.pose
            try:
                X = fields_to_pose([ps.position.x, ps.position.y, ps.position.z],
                                   [ps.orientation.x, ps.orientation.y, ps.orientation.z,
                                    ps.orientation.w])
            except Exception as e:  # noqa: BLE001 - the message names what is wrong
                raise BagError(f"{path}: {cp_topic} message {len(cp_t) + 1}: {e}") from None
            frame = str(msg.header.frame_id)
            cp_t.append(_stamp(msg, t_bag))
            cps.append(X)
    if not js_t:
        raise BagError(f"{path}: {js_topic} has no messages")
    def secs(ns: list[int], o) -> NDArray[np.float64]:
        return (np.asarray(ns, dtype=np.int64)[o] * 1e-9).astype(np.float64)

    o = np.argsort(np.asarray(js_t), kind="stable")
    V = np.asarray(vel)[o]
    oc = np.argsort(np.asarray(cp_t, dtype=np.int64), kind="stable")
    oj = np.argsort(np.asarray(jaw_t, dtype=np.int64), kind="stable")
    return Recording(
        path=path, format="", namespace="", js_topic=js_topic, cp_topic=cp_topic,
        names=names or (), js_t=secs(js_t, o),
        position=np.asarray(pos)[o], velocity=None if np.isnan(V).any() else V,
        cp_t=secs(cp_t, oc),
        js_ns=np.asarray(js_t, dtype=np.int64)[o], cp_ns=np.asarray(cp_t, dtype=np.int64)[oc],
        cp=np.asarray(cps).reshape(-1, 4, 4)[oc], cp_frame=frame,
        jaw_t=secs(jaw_t, oj),
        jaw=np.asarray(jaw).reshape(len(jaw_t), -1)[oj] if jaw else np.zeros((0, 0)))


# ---------------------------------------------------------------- replay
@dataclass
class ReplayReport:
    """What :func:`replay` found. Arrays per ``measured_cp`` sample paired with a
    ``measured_js`` sample: ``t`` (K,) [s], ``position_error`` (K,) [m] and
    ``orientation_error`` (K,) [rad] of the FK of the recorded joints against the recorded
    pose; per ``measured_js`` sample ``js_t`` (N,), ``incision_distance`` (N,) [m] of the
    instrument line from the RCM point of the first sample; ``velocity`` (N, m) the recorded
    (else finite-difference) velocities. ``summary`` holds the figures as plain numbers."""

    recording: Recording
    joint_names: tuple[str, ...]
    t: NDArray[np.float64]
    position_error: NDArray[np.float64]
    orientation_error: NDArray[np.float64]
    js_t: NDArray[np.float64]
    incision_distance: NDArray[np.float64]
    velocity: NDArray[np.float64]
    summary: dict[str, Any]


def _joint_order(rec: Recording, names: list[str]) -> tuple[list[int], str]:
    m = rec.position.shape[1]
    if m != len(names):
        raise BagError(f"{rec.path}: {rec.js_topic} has {m} joints, the model's arm has "
                       f"{len(names)} ({', '.join(names)}): is it the right --arm?")
    rn = list(rec.names)
    if sorted(rn) == sorted(names) and len(set(rn)) == m:
        return [rn.index(n) for n in names], "by name"
    return list(range(m)), "by position (the recorded names differ from the model's)"


def replay(rec: Recording, robot) -> ReplayReport:
    """Recompute the forward kinematics of a recording's ``measured_js`` with ``robot`` (an
    :class:`~rcmarm.Robot` with an arm description) and compare them with its
    ``measured_cp``; the instrument line's distance from the RCM; the joint limits (past them
    by more than :data:`LIMIT_TOL`) and velocities (above the URDF's limit).

    A ``measured_cp`` sample is paired with the ``measured_js`` sample of the same stamp where
    the recording has such pairs (both stamped from one sample), else with the one nearest in
    time within half the median ``measured_js`` period; others are counted as unpaired.
    """
    arm = robot.arm
    if arm is None:
        raise BagError("replay needs the arm's description (an arm .toml or a bundled arm)")
    grip = list(arm.gripper)
    idx = [i for i in range(robot.n) if i not in grip]
    names = [robot.actuated_joint_names[i] for i in idx]
    order, how = _joint_order(rec, names)
    P = rec.position[:, order]
    N = len(rec.js_t)
    Q = np.tile(np.asarray(robot.home, dtype=float), (N, 1))
    Q[:, idx] = P
    if grip and len(rec.jaw_t) and rec.jaw.shape[1] == len(grip):
        kj = np.clip(np.searchsorted(rec.jaw_t, rec.js_t), 0, len(rec.jaw_t) - 1)
        Q[:, grip] = rec.jaw[kj]
    # FK of every joint sample: the end effector, the instrument line
    X = np.array([robot.pose(q, arm.eef_frame) for q in Q])
    Xi = np.array([robot.pose(q, arm.instrument_frame) for q in Q])
    incision = robot.pose(Q[0], arm.rcm_frame)[:3, 3]
    u = np.einsum("nij,j->ni", Xi[:, :3, :3], np.asarray(arm.instrument_axis, dtype=float))
    inc = line_distances(incision, Xi[:, :3, 3], u)
    # pair measured_cp with measured_js (integer nanoseconds: no float ties)
    tj = rec.js_ns if len(rec.js_ns) == N else np.round(rec.js_t * 1e9).astype(np.int64)
    tc = (rec.cp_ns if len(rec.cp_ns) == len(rec.cp_t)
          else np.round(rec.cp_t * 1e9).astype(np.int64))
    period = int(np.median(np.diff(tj))) if N > 1 else 0
    tol = max(period // 2, 0)
    # A recorder that stamps both topics from one sample (the dVRK, rcmarm) gives equal
    # stamps: then only those pairs are simultaneous (a message lost on one topic leaves its
    # partner unpaired, not paired with a neighbour); otherwise the nearest within tol.
    exact = bool(np.isin(tc, tj).any())
    t_pair: list[float] = []
    perr: list[float] = []
    oerr: list[float] = []
    unpaired = 0
    for i, tci in enumerate(tc):
        tn = int(tci)
        k = int(np.searchsorted(tj, tn))
        best = min((j for j in (k - 1, k) if 0 <= j < N), key=lambda j: abs(int(tj[j]) - tn))
        if abs(int(tj[best]) - tn) > (0 if exact else tol):
            unpaired += 1
            continue
        Xr, Xf = rec.cp[i], X[best]
        t_pair.append(float(rec.cp_t[i]))
        perr.append(float(np.linalg.norm(Xf[:3, 3] - Xr[:3, 3])))
        oerr.append(rotation_angle(Xf[:3, :3].T @ Xr[:3, :3]))
    # velocities: recorded, else finite differences
    if rec.velocity is not None:
        V = rec.velocity[:, order]
        vsrc = "recorded"
    else:
        V = np.gradient(P, rec.js_t, axis=0) if N > 1 else np.zeros_like(P)
        vsrc = "finite differences of the positions"
    lo = np.asarray(robot.lower, dtype=float)[idx]
    hi = np.asarray(robot.upper, dtype=float)[idx]
    vlim = np.asarray(robot.velocity_limit, dtype=float)[idx]
    joints = []
    for j, n in enumerate(names):
        below = lo[j] - P[:, j]
        above = P[:, j] - hi[j]
        excess = np.maximum(below, above)
        vabs = np.abs(V[:, j])
        fin = bool(np.isfinite(vlim[j]) and vlim[j] > 0)
        joints.append({
            "name": n, "min": float(P[:, j].min()), "max": float(P[:, j].max()),
            "lower": float(lo[j]), "upper": float(hi[j]),
            "outside_limits": int(np.count_nonzero(excess > LIMIT_TOL)),
            "worst_excess": float(max(excess.max(), 0.0)),
            "max_velocity": float(vabs.max()),
            "velocity_limit": float(vlim[j]) if fin else None,
            "above_velocity_limit": int(np.count_nonzero(vabs > vlim[j] * (1 + 1e-6)))
            if fin else 0,
        })
    pe, oe = np.asarray(perr), np.asarray(oerr)
    summary = {
        "bag": str(rec.path), "format": rec.format, "namespace": rec.namespace or "/",
        "measured_js": {"topic": rec.js_topic, "messages": N,
                        "duration": float(rec.js_t[-1] - rec.js_t[0]) if N else 0.0},
        "measured_cp": {"topic": rec.cp_topic, "messages": len(rec.cp_t), "paired": len(pe),
                        "unpaired": unpaired, "frame": rec.cp_frame,
                        "pairing": "equal stamps" if exact else "nearest within half a period"},
        "joint_order": how,
        "fk_position_error": {"max": float(pe.max()) if pe.size else None,
                              "rms": float(np.sqrt(np.mean(pe**2))) if pe.size else None},
        "fk_orientation_error": {"max": float(oe.max()) if oe.size else None,
                                 "rms": float(np.sqrt(np.mean(oe**2))) if oe.size else None},
        "incision_distance_max": float(inc.max()),
        "velocity_source": vsrc,
        "joints": joints,
        "outside_limits": sum(j["outside_limits"] for j in joints),
        "above_velocity_limit": sum(j["above_velocity_limit"] for j in joints),
    }
    return ReplayReport(rec, tuple(names), np.asarray(t_pair), pe, oe, rec.js_t, inc, V,
                        summary)


def plot_replay(rep: ReplayReport, out: str | os.PathLike) -> Path:
    """Plot a replay (FK vs recorded pose, incision distance, joints within their limits,
    velocities against their limits) into the image ``out`` (.png, .pdf, .svg)."""
    with require("viz", "plotting"):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    t0 = rep.js_t[0] if len(rep.js_t) else 0.0
    fig, ax = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    ax[0].plot(rep.t - t0, rep.position_error * 1e3, label="position [mm]")
    ax[0].plot(rep.t - t0, np.degrees(rep.orientation_error), label="orientation [deg]")
    ax[0].set_title("FK of measured_js against measured_cp")
    ax[0].legend()
    ax[1].plot(rep.js_t - t0, rep.incision_distance * 1e3)
    ax[1].set_ylabel("incision distance [mm]")
    P = rep.recording.position
    for j, s in enumerate(rep.summary["joints"]):
        span = s["upper"] - s["lower"]
        if np.isfinite(span) and span > 0:
            ax[2].plot(rep.js_t - t0, (P[:, j] - s["lower"]) / span, label=s["name"])
        if s["velocity_limit"]:
            ax[3].plot(rep.js_t - t0, np.abs(rep.velocity[:, j]) / s["velocity_limit"],
                       label=s["name"])
    ax[2].axhline(0, color="k", lw=0.5)
    ax[2].axhline(1, color="k", lw=0.5)
    ax[2].set_ylabel("joint in its limits [0..1]")
    ax[2].legend(fontsize="small", ncol=3)
    ax[3].axhline(1, color="r", lw=0.5)
    ax[3].set_ylabel("|velocity| / limit")
    ax[3].set_xlabel("t [s]")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
