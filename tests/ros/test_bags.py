"""ROS bags in and out (rcmarm.ros.bags, ``rcmarm replay``, ``rcmarm simulate --bag``).

A bag rcmarm writes is read back by ``rosbags`` itself (not rcmarm's reader) and, for ROS 1,
by Debian's ``rosbag`` under the system Python, message for message against the run's
arrays. ``replay`` is checked on bags built by hand with known errors (a pose offset, a joint
past its limit, a velocity above its limit). Truncated and hostile files are refused with a
BagError naming the problem.
"""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from rcmarm.cli import main
from rcmarm.exceptions import BagError
from rcmarm.sim import simulate

pytest.importorskip("rosbags", reason="ROS bags need rosbags: pip install 'rcmarm[ros]'")

from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from rcmarm.ros.bags import read_bag, replay, write_run  # noqa: E402

SYSTEM_PY = "/usr/bin/python3"


def _quat_matrix(x, y, z, w):
    """Rotation of a unit quaternion, closed form (independent of scipy)."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@pytest.fixture(scope="module")
def psm():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return rcmarm.load_robot("dvrk_psm_classic")


@pytest.fixture(scope="module")
def run(psm):
    X = psm.pose(psm.home, psm.arm.eef_frame)
    X[:3, 3] += [0.01, 0.005, -0.01]
    r = simulate(psm, psm.home, X, max_time=2.0, jaw=0.3)
    assert r.status == "converged"
    return r


def _arm_idx(robot):
    return [i for i in range(robot.n) if i not in robot.arm.gripper]


def _rosbags_messages(path: Path, topic: str):
    with AnyReader([path]) as r:
        conns = [c for c in r.connections if c.topic == topic]
        assert conns, f"no {topic} in {path}"
        types = {c.msgtype for c in conns}
        return types, [(t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages(conns)]


@pytest.mark.parametrize("name", ["run.mcap", "run.bag", "runfolder"])
def test_written_bag_read_back_by_rosbags(tmp_path, psm, run, name):
    path = write_run(run, tmp_path / name, psm)
    idx = _arm_idx(psm)
    types, js = _rosbags_messages(path, "/PSM1/measured_js")
    assert types == {"sensor_msgs/msg/JointState"}
    assert len(js) == len(run.t)
    for k, (t, m) in enumerate(js):
        assert t == round(run.t[k] * 1e9)
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t
        assert list(m.name) == [psm.actuated_joint_names[i] for i in idx]
        np.testing.assert_array_equal(m.position, run.q[k, idx])  # float64 both ways: exact
        np.testing.assert_array_equal(m.velocity, run.qd[k, idx])
    types, cp = _rosbags_messages(path, "/PSM1/measured_cp")
    assert types == {"geometry_msgs/msg/PoseStamped"}
    for k, (_, m) in enumerate(cp):
        o, p = m.pose.orientation, m.pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], run.eef[k, :3, 3], atol=1e-15)
        np.testing.assert_allclose(_quat_matrix(o.x, o.y, o.z, o.w), run.eef[k, :3, :3],
                                   atol=1e-12)
        assert m.header.frame_id == "PSM1_base"
    _, jaw = _rosbags_messages(path, "/PSM1/jaw/measured_js")
    g = list(psm.arm.gripper)
    np.testing.assert_array_equal(np.array([m.position for _, m in jaw]), run.q[:, g])
    assert jaw[-1][1].position[0] > jaw[0][1].position[0]  # the jaw moved toward its command
    _, inc = _rosbags_messages(path, "/PSM1/rcm/incision_distance")
    np.testing.assert_array_equal([m.data for _, m in inc], run.incision_distance)
    _, st = _rosbags_messages(path, "/PSM1/operating_state")
    assert [(m.state, m.is_homed, m.is_busy) for _, m in st] == [
        ("ENABLED", True, True), ("ENABLED", True, False)]


def test_ros1_bag_read_by_debian_rosbag(tmp_path, psm, run):
    if subprocess.run([SYSTEM_PY, "-c", "import rosbag"], capture_output=True).returncode:
        pytest.skip("Debian's rosbag is not installed: apt-get install python3-rosbag")
    path = write_run(run, tmp_path / "run.bag", psm)
    code = (
        "import json, sys, rosbag\n"
        "b = rosbag.Bag(sys.argv[1])\n"
        "info = b.get_type_and_topic_info().topics\n"
        "out = {'types': {t: i.msg_type for t, i in info.items()},\n"
        "       'counts': {t: i.message_count for t, i in info.items()}, 'js': [], 'st': []}\n"
        "for topic, m, t in b.read_messages(topics=['/PSM1/measured_js', "
        "'/PSM1/operating_state']):\n"
        "    if topic.endswith('js'): out['js'].append([t.to_nsec(), list(m.position)])\n"
        "    else: out['st'].append([m.state, m.is_homed, m.is_busy])\n"
        "print(json.dumps(out))\n")
    p = subprocess.run([SYSTEM_PY, "-c", code, str(path)], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["types"]["/PSM1/measured_js"] == "sensor_msgs/JointState"
    assert out["types"]["/PSM1/measured_cp"] == "geometry_msgs/PoseStamped"
    assert out["types"]["/PSM1/operating_state"] == "crtk_msgs/OperatingState"
    assert out["counts"]["/PSM1/measured_js"] == len(run.t)
    idx = _arm_idx(psm)
    np.testing.assert_array_equal(np.array([p for _, p in out["js"]]), run.q[:, idx])
    assert [t for t, _ in out["js"]] == [round(t * 1e9) for t in run.t]
    assert out["st"] == [["ENABLED", True, True], ["ENABLED", True, False]]
    # and `rosbag info` (the command-line tool) reads it
    if shutil.which("rosbag"):
        info = subprocess.run(["rosbag", "info", str(path)], capture_output=True, text=True,
                              timeout=120)
        assert info.returncode == 0, info.stderr
        assert "/PSM1/measured_js" in info.stdout and f"{len(run.t)} msgs" in info.stdout


@pytest.mark.parametrize("name", ["run.mcap", "run.bag"])
def test_replay_of_a_written_bag_is_exact(tmp_path, psm, run, name):
    rep = replay(read_bag(write_run(run, tmp_path / name, psm)), psm)
    s = rep.summary
    assert s["measured_js"]["messages"] == s["measured_cp"]["paired"] == len(run.t)
    assert s["fk_position_error"]["max"] < 1e-15
    assert s["fk_orientation_error"]["max"] < 1e-12
    assert s["incision_distance_max"] < 1e-12
    assert s["outside_limits"] == 0 and s["above_velocity_limit"] == 0
    assert s["joint_order"] == "by name"


# ---------------------------------------------------------------- hand-made dVRK recordings
DVRK_NAMES = ["outer_yaw", "outer_pitch", "outer_insertion", "outer_roll", "outer_wrist_pitch",
              "outer_wrist_yaw"]


def _write_recording(path: Path, Q, t, poses, *, ns="/PSM1", names=DVRK_NAMES, velocity=None,
                     js_type="sensor_msgs/msg/JointState", ros1=None, drop_js=(), cp_shift=0):
    """A recording as the dVRK makes it: measured_js and measured_cp at the same stamps."""
    ros1 = path.suffix == ".bag" if ros1 is None else ros1
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    Time, H = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]

    def hdr(ns_):
        kw = {"seq": 0} if ros1 else {}
        return H(**kw, stamp=Time(sec=ns_ // 10**9, nanosec=ns_ % 10**9), frame_id="PSM1_base")

    def write(w, ser):
        cj = w.add_connection(f"{ns}/measured_js", js_type, typestore=ts)
        cc = w.add_connection(f"{ns}/measured_cp", "geometry_msgs/msg/PoseStamped",
                              typestore=ts)
        for k in range(len(t)):
            tn = int(round(t[k] * 1e9))
            if js_type == "sensor_msgs/msg/JointState":
                m = T[js_type](header=hdr(tn), name=list(names),
                               position=np.ascontiguousarray(Q[k], dtype=float),
                               velocity=np.zeros(0) if velocity is None
                               else np.ascontiguousarray(velocity[k], dtype=float),
                               effort=np.zeros(0))
            else:
                m = T[js_type](data="not joints")
            if k not in drop_js:
                w.write(cj, tn, ser(m, js_type))
            tn += cp_shift
            X = poses[k]
            from scipy.spatial.transform import Rotation

            qx, qy, qz, qw = Rotation.from_matrix(X[:3, :3]).as_quat()
            P = T["geometry_msgs/msg/PoseStamped"](
                header=hdr(tn), pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=X[0, 3], y=X[1, 3], z=X[2, 3]),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)))
            w.write(cc, tn, ser(P, "geometry_msgs/msg/PoseStamped"))

    if ros1:
        with Writer1(path) as w:
            write(w, ts.serialize_ros1)
    else:
        storage = StoragePlugin.SQLITE3 if path.suffix == ".db3" else StoragePlugin.MCAP
        folder = path.with_suffix("") if path.suffix else path
        with Writer(folder, version=9, storage_plugin=storage) as w:
            write(w, ts.serialize_cdr)
        if path.suffix:
            return folder
    return path


def _trajectory(psm, n=50):
    idx = _arm_idx(psm)
    t = 1.0 + 0.01 * np.arange(n)  # 100 Hz, as the dVRK publishes
    Q = np.tile(psm.home[idx], (n, 1))
    Q[:, 0] = 0.2 * np.sin(np.linspace(0, 1, n))
    Q[:, 2] = 0.1 + 0.02 * np.linspace(0, 1, n)
    full = np.tile(psm.home, (n, 1))
    full[:, idx] = Q
    X = np.array([psm.pose(q, psm.arm.eef_frame) for q in full])
    return t, Q, X


@pytest.mark.parametrize("suffix", [".bag", ".mcap", ".db3"])
def test_replay_finds_a_known_pose_offset(tmp_path, psm, suffix):
    t, Q, X = _trajectory(psm)
    Xr = X.copy()
    Xr[20:, 0, 3] += 1e-3  # the recorded pose 1 mm off in x from sample 20 on
    path = _write_recording(tmp_path / f"rec{suffix}", Q, t, Xr)
    if suffix == ".db3":
        path = next(path.glob("*.db3"))
    rep = replay(read_bag(path), psm)
    s = rep.summary
    assert s["format"] == {".bag": "ros1", ".mcap": "ros2-mcap", ".db3": "ros2-sqlite3"}[suffix]
    assert s["joint_order"].startswith("by position")
    np.testing.assert_allclose(rep.position_error[:20], 0, atol=1e-12)
    np.testing.assert_allclose(rep.position_error[20:], 1e-3, rtol=1e-9)
    assert abs(s["fk_position_error"]["max"] - 1e-3) < 1e-12
    assert s["fk_orientation_error"]["max"] < 1e-9
    # no velocity recorded: finite differences; yaw's 0.2 sin(s) over 0.49 s
    assert s["velocity_source"].startswith("finite")
    np.testing.assert_allclose(rep.velocity[:, 0], np.gradient(Q[:, 0], t), rtol=1e-12)


def test_pairing_by_equal_stamps(tmp_path, psm):
    """Lost measured_js messages leave their measured_cp unpaired (never paired with a
    neighbour 10 ms away); without equal stamps, the nearest within half a period."""
    t, Q, X = _trajectory(psm)
    rep = replay(read_bag(_write_recording(tmp_path / "a.bag", Q, t, X, drop_js={5, 6, 30})),
                 psm)
    s = rep.summary["measured_cp"]
    assert (s["paired"], s["unpaired"], s["pairing"]) == (47, 3, "equal stamps")
    assert rep.summary["fk_position_error"]["max"] < 1e-12
    # cp stamped 3 ms after its js (another recorder's clock): nearest within 5 ms
    rep = replay(read_bag(_write_recording(tmp_path / "b.bag", Q, t, X, cp_shift=3_000_000)),
                 psm)
    s = rep.summary["measured_cp"]
    assert (s["paired"], s["unpaired"]) == (50, 0)
    assert s["pairing"].startswith("nearest")
    assert rep.summary["fk_position_error"]["max"] < 1e-12


def test_replay_counts_limits_and_velocities(tmp_path, psm):
    t, Q, X = _trajectory(psm)
    idx = _arm_idx(psm)
    names = [psm.actuated_joint_names[i] for i in idx]
    hi = np.asarray(psm.upper)[idx]
    vlim = np.asarray(psm.velocity_limit)[idx]
    Q[10:13, 1] = hi[1] + 0.01  # pitch 0.01 rad past its upper limit for 3 samples
    Q[30, 1] = hi[1] + 0.5e-6  # within LIMIT_TOL: not counted
    V = np.zeros_like(Q)
    V[5:9, 3] = 1.5 * vlim[3]  # roll at 1.5x its velocity limit for 4 samples
    V[40, 3] = vlim[3]  # at the limit: not above it
    # recorded in another joint order, with the names: matched by name
    path = _write_recording(tmp_path / "rec.bag", Q[:, ::-1], t, X,
                            velocity=V[:, ::-1].copy(), names=names[::-1])
    rep = replay(read_bag(path), psm)
    s = rep.summary
    assert s["joint_order"] == "by name"
    assert s["velocity_source"] == "recorded"
    out = {x["name"]: x["outside_limits"] for x in s["joints"]}
    assert out == {n: (3 if n == "pitch" else 0) for n in names}
    pitch = next(x for x in s["joints"] if x["name"] == "pitch")
    assert abs(pitch["worst_excess"] - 0.01) < 1e-12
    fast = {x["name"]: x["above_velocity_limit"] for x in s["joints"]}
    assert fast == {n: (4 if n == "roll" else 0) for n in names}
    assert s["outside_limits"] == 3 and s["above_velocity_limit"] == 4
    with pytest.raises(BagError, match="has 6 joints, the model's arm has 11"):
        replay(read_bag(path), rcmarm.load_robot())  # the Arm V1.0: the wrong --arm


def test_several_arms_need_a_namespace(tmp_path, psm):
    t, Q, X = _trajectory(psm, 5)
    a = _write_recording(tmp_path / "a.bag", Q, t, X, ns="/PSM1")
    # a second arm in a second bag file is not a second arm; build one bag with two arms
    ts = get_typestore(Stores.ROS1_NOETIC)
    two = tmp_path / "two.bag"
    with AnyReader([a]) as r, Writer1(two) as w:
        for ns in ("/PSM1", "/PSM2"):
            for c in r.connections:
                cw = w.add_connection(c.topic.replace("/PSM1", ns), c.msgtype, typestore=ts)
                for _, tt, raw in r.messages([c]):
                    w.write(cw, tt, raw)
    with pytest.raises(BagError, match="several arms.*/PSM1, /PSM2"):
        read_bag(two)
    assert read_bag(two, namespace="PSM2").js_topic == "/PSM2/measured_js"
    assert read_bag(two, topics=["/PSM1/measured_js"]).cp_topic is None


# ---------------------------------------------------------------- hostile files
def test_wrong_type_is_refused(tmp_path, psm):
    t, Q, X = _trajectory(psm, 5)
    path = _write_recording(tmp_path / "rec.bag", Q, t, X, js_type="std_msgs/msg/String")
    with pytest.raises(BagError, match="/PSM1/measured_js has type std_msgs/msg/String, not "
                                       "sensor_msgs/JointState"):
        read_bag(path)


def test_unknown_type_is_refused(tmp_path, psm):
    """A ROS 1 bag whose measured_js declares a type nobody knows, with its own definition."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "unknown.bag"
    with Writer1(path) as w:
        c = w.add_connection("/PSM1/measured_js", "acme_msgs/msg/Joints",
                             msgdef="float64[] q\n", md5sum="0" * 32)
        w.write(c, 1, struct.pack("<I", 1) + struct.pack("<d", 0.5))
        del ts
    with pytest.raises(BagError, match="unknown.bag: .*acme_msgs/msg/Joints"):
        read_bag(path)


@pytest.mark.parametrize("name", ["run.mcap", "run.bag"])
def test_truncated_bags_are_refused(tmp_path, psm, run, name):
    path = write_run(run, tmp_path / name, psm)
    data = path.read_bytes()
    for cut in (len(data) // 2, len(data) - 3, 20):
        bad = tmp_path / f"cut{cut}{path.suffix}"
        bad.write_bytes(data[:cut])
        with pytest.raises(BagError, match="truncated|past the end|no index|no MCAP footer"):
            read_bag(bad)


def test_huge_declared_sizes_are_refused(tmp_path, psm, run):
    path = write_run(run, tmp_path / "run.bag", psm)
    data = bytearray(path.read_bytes())
    # the first record after the magic: its header length -> 2^31
    data[13:17] = struct.pack("<I", 2**31)
    (tmp_path / "huge.bag").write_bytes(bytes(data))
    with pytest.raises(BagError, match="declares a 2147483648-byte header"):
        read_bag(tmp_path / "huge.bag")
    mc = bytearray(write_run(run, tmp_path / "run.mcap", psm).read_bytes())
    mc[9:17] = struct.pack("<Q", 2**60)  # the header record's length
    (tmp_path / "huge.mcap").write_bytes(bytes(mc))
    with pytest.raises(BagError, match=f"declares {2**60} bytes"):
        read_bag(tmp_path / "huge.mcap")


def test_chunk_bomb_is_refused(tmp_path, psm, run):
    """A ROS 1 chunk that declares 4 GiB once decompressed."""
    data = bytearray(write_run(run, tmp_path / "run.bag", psm).read_bytes())
    i = data.find(b"size=")
    assert i > 0
    data[i + 5:i + 9] = struct.pack("<I", 2**32 - 1)
    (tmp_path / "bomb.bag").write_bytes(bytes(data))
    with pytest.raises(BagError, match="chunk at byte .* declares 4294967295 bytes"):
        read_bag(tmp_path / "bomb.bag")


def test_not_a_bag(tmp_path):
    for name, content in (("x.bag", b"hello"), ("x.mcap", b"\x00" * 100), ("x.db3", b"x" * 50),
                          ("x.txt", b"")):
        (tmp_path / name).write_bytes(content)
        with pytest.raises(BagError):
            read_bag(tmp_path / name)
    with pytest.raises(BagError, match="no such bag"):
        read_bag(tmp_path / "missing.bag")


# ---------------------------------------------------------------- the CLI
def test_cli_simulate_bag_then_replay(tmp_path, capsys):
    out = tmp_path / "bag.mcap"
    rc = main(["simulate", "dvrk_psm_classic", "--offset", "0.01", "0", "-0.01", "--no-plots",
               "--out", str(tmp_path / "run"), "--bag", str(out), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert str(out.resolve()) in summary["files"]
    assert main(["replay", str(out), "--arm", "dvrk_psm_classic", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["fk_position_error"]["max"] < 1e-15
    assert main(["replay", str(out), "--arm", "dvrk_psm_classic"]) == 0
    text = capsys.readouterr().out
    assert "FK of measured_js vs measured_cp: position max 0 mm" in text


def test_cli_refuses_a_hostile_bag_in_one_line(tmp_path, capsys):
    (tmp_path / "x.bag").write_bytes(b"#ROSBAG V2.0\n" + struct.pack("<I", 2**31))
    assert main(["replay", str(tmp_path / "x.bag"), "--arm", "dvrk_psm_classic"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len([e for e in err if e.startswith("rcmarm: error:")]) == 1
    assert "past the end" in err[-1] or "truncated" in err[-1]
