"""Independent references for the tests: Pinocchio, finite differences, the dVRK DH table.

Nothing here calls rcmarm's kinematics (only its public FK, as the function being
differentiated), so a test comparing rcmarm against these can fail.
"""

from __future__ import annotations

import math
import os
import site
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

import rcmarm

DATA = Path(__file__).parent / "data"
PSM_DIR = DATA / "dvrk_psm"
PSM_TOML = PSM_DIR / "psm.toml"
PSM_URDF = PSM_DIR / "psm.urdf"

ARM_MODELS = ("arm_v1", "psm")  # models with an arm description (RCM arms)
MODELS = (*ARM_MODELS, "panda", "ur5", "kinova")

_ERD_FILES = {
    "panda": "panda_description/urdf/panda.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "kinova": "kinova_description/robots/kinova.urdf",
}


def erd_path(rel: str) -> Path | None:
    """A file of example-robot-data (``cmeel.prefix/share/example-robot-data/robots/<rel>``)."""
    for sp in [*site.getsitepackages(), *sys.path]:
        p = Path(sp) / "cmeel.prefix" / "share" / "example-robot-data" / "robots" / rel
        if p.is_file():
            return p
    return None


def bundled_available() -> bool:
    """True once the bundled Arm V1.0 (src/rcmarm/models/arm_v1/) exists."""
    try:
        rcmarm.model.bundled_model_path()
    except rcmarm.RcmarmError:
        return False
    return True


_CACHE: dict[str, rcmarm.Robot] = {}


def load_model(name: str) -> rcmarm.Robot:
    """Load a named test model once per session (missing meshes are expected: no warning).
    Skips the test when the model is not available."""
    if name not in _CACHE:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
            if name == "arm_v1":
                if not bundled_available():
                    pytest.skip("the bundled Arm V1.0 (src/rcmarm/models/arm_v1/) is missing")
                _CACHE[name] = rcmarm.load_robot()
            elif name == "psm":
                _CACHE[name] = rcmarm.load_robot(PSM_TOML)
            else:
                path = erd_path(_ERD_FILES[name])
                if path is None:
                    pytest.skip(f"example-robot-data file {_ERD_FILES[name]} not found")
                _CACHE[name] = rcmarm.load_robot(path)
    return _CACHE[name]


def sample_bounds(robot: rcmarm.Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sampling box (n,) for q: the joint limits, or ±π rad / ±0.5 m where unbounded; wider
    limits are cut to ±2π rad / ±1 m (finite differences need moderate values)."""
    prism = np.array([t == "prismatic" for t in robot.joint_types], dtype=bool)
    span = np.where(prism, 0.5, math.pi)
    cap = np.where(prism, 1.0, 2 * math.pi)
    lo = np.where(np.isfinite(robot.lower), np.maximum(robot.lower, -cap), -span)
    hi = np.where(np.isfinite(robot.upper), np.minimum(robot.upper, cap), span)
    return lo, hi


def random_q(robot: rcmarm.Robot, rng: np.random.Generator, n: int | None = None):
    """Uniform configurations within the limits: (n_act,) if n is None, else (n, n_act)."""
    lo, hi = sample_bounds(robot)
    size = None if n is None else (n, robot.n)
    return rng.uniform(lo, hi, size=size)


# ---------------------------------------------------------------- SO(3) by hand
def vee(S: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def fd_jacobian(pose_fn, q: NDArray[np.float64], h: float = 1e-6) -> NDArray[np.float64]:
    """Central finite differences of a pose function q -> 4×4: rows [d p/dq; vee(dR/dq Rᵀ)]."""
    X = pose_fn(q)
    J = np.zeros((6, q.size))
    for i in range(q.size):
        dq = np.zeros(q.size)
        dq[i] = h
        Xp, Xm = pose_fn(q + dq), pose_fn(q - dq)
        J[:3, i] = (Xp[:3, 3] - Xm[:3, 3]) / (2 * h)
        J[3:, i] = vee((Xp[:3, :3] - Xm[:3, :3]) / (2 * h) @ X[:3, :3].T)
    return J


def fd_point_jacobian(robot: rcmarm.Robot, frame: str, q, point=None, h: float = 1e-6):
    """FD Jacobian of a frame, optionally of a point (frame coordinates) fixed to it."""
    def pose(qq):
        X = robot.pose(qq, frame).copy()
        if point is not None:
            X[:3, 3] = X[:3, :3] @ np.asarray(point) + X[:3, 3]
        return X
    return fd_jacobian(pose, np.asarray(q, dtype=float), h)


def reference_q_urdf(robot: rcmarm.Robot, q, xml: str | bytes | None = None) -> dict[str, float]:
    """Every moving URDF joint's value, by name, resolved here by hand from the file's
    ``<mimic>`` tags and the arm description's ``[coupling]`` table:
    q_mimic = multiplier · q_source + offset, recursively (a mimic of a mimic), or
    Σ multiplier_i · q_source_i + offset for a table entry with ``terms``."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(robot.urdf.path.read_bytes() if xml is None else xml)
    mimic = {}
    for j in root.findall("joint"):
        m = j.find("mimic")
        if m is not None:
            mimic[j.get("name")] = ([(m.get("joint"), float(m.get("multiplier", 1.0)))],
                                    float(m.get("offset", 0.0)))
    if robot.arm is not None:
        for name, m in robot.arm.description.coupling.items():
            terms = m.terms if hasattr(m, "terms") else [(m.joint, m.multiplier)]
            mimic[name] = (list(terms), m.offset)
    q_by_name = dict(zip(robot.actuated_joint_names, np.asarray(q, dtype=float), strict=True))

    def value(name: str, depth: int = 0) -> float:
        assert depth < 50, "mimic cycle"
        if name in mimic:
            terms, off = mimic[name]
            return sum(mult * value(src, depth + 1) for src, mult in terms) + off
        return float(q_by_name[name])

    return {j.get("name"): value(j.get("name")) for j in root.findall("joint")
            if j.get("type") != "fixed"}


# ---------------------------------------------------------------- Pinocchio
class PinRef:
    """A Pinocchio model of the same URDF, loaded with ``mimic=False``.

    The URDF joint values are filled by joint name from ``q_urdf`` (rcmarm's ``A q + b``, or
    the mimic relations computed here by hand when ``mimics`` is given); continuous joints take
    (cos q, sin q).
    """

    def __init__(self, robot: rcmarm.Robot, xml: str | None = None):
        import pinocchio as pin

        self.pin = pin
        self.robot = robot
        if xml is None:
            self.model = pin.buildModelFromUrdf(str(robot.urdf.path), mimic=False)
        else:
            self.model = pin.buildModelFromXML(xml, mimic=False)
        self.data = self.model.createData()
        names = list(self.model.names)
        # Column of each rcmarm URDF joint in Pinocchio's velocity vector.
        self.idx_v = [self.model.joints[names.index(n)].idx_v for n in robot.joint_names]

    def q_pin(self, q_urdf) -> NDArray[np.float64]:
        """Pinocchio's q from URDF joint values: an array in rcmarm's ``joint_names`` order or a
        mapping joint name -> value."""
        if not isinstance(q_urdf, dict):
            q_urdf = dict(zip(self.robot.joint_names, q_urdf, strict=True))
        m = self.model
        qp = self.pin.neutral(m)
        for jid in range(1, m.njoints):
            jm = m.joints[jid]
            v = q_urdf[m.names[jid]]
            if jm.nq == 1:
                qp[jm.idx_q] = v
            else:  # unbounded revolute: (cos, sin)
                assert jm.nq == 2
                qp[jm.idx_q:jm.idx_q + 2] = (math.cos(v), math.sin(v))
        return qp

    def frame_id(self, name: str) -> int:
        return self.model.getFrameId(name, self.pin.BODY)

    def has_frame(self, name: str) -> bool:
        return self.model.existFrame(name, self.pin.BODY)

    def poses(self, q_urdf, names) -> dict[str, NDArray[np.float64]]:
        """World poses (4×4) of the named link frames."""
        pin = self.pin
        pin.framesForwardKinematics(self.model, self.data, self.q_pin(q_urdf))
        return {n: self.data.oMf[self.frame_id(n)].homogeneous for n in names}

    def jacobian(self, q_urdf, name: str, point=None) -> NDArray[np.float64]:
        """(6, n_urdf) LOCAL_WORLD_ALIGNED frame Jacobian [v; ω] in rcmarm's q_urdf order.

        With ``point`` (frame coordinates), a new operational frame is added at that point.
        """
        pin = self.pin
        fid = self.frame_id(name)
        if point is not None:
            f = self.model.frames[fid]
            placement = f.placement * pin.SE3(np.eye(3), np.asarray(point, dtype=float))
            fid = self.model.addFrame(pin.Frame(f"{name}_pt{len(self.model.frames)}",
                                                f.parentJoint, fid, placement,
                                                pin.FrameType.OP_FRAME))
            self.data = self.model.createData()
        J = pin.computeFrameJacobian(self.model, self.data, self.q_pin(q_urdf), fid,
                                     pin.LOCAL_WORLD_ALIGNED)
        return np.asarray(J).reshape(6, -1)[:, self.idx_v]


# ---------------------------------------------------------------- dVRK DH (shared README)
# Modified DH (Craig), T_i = Rx(alpha) Tx(A) Rz(theta) Tz(D); alpha, A, theta, D, type, offset.
PSM_DH = (
    (math.pi / 2, 0.0, 0.0, 0.0, "R", 1.5708),
    (-math.pi / 2, 0.0, 0.0, 0.0, "R", -1.5708),
    (math.pi / 2, 0.0, 0.0, 0.0, "P", -0.4318),
    (0.0, 0.0, 0.0, 0.4162, "R", 0.0),
    (-math.pi / 2, 0.0, 0.0, 0.0, "R", -1.5708),
    (-math.pi / 2, 0.0091, 0.0, 0.0, "R", -1.5708),
)
PSM_DH_LOWER = (-1.588, -0.925025, 0.0, -4.53786, -1.39626, -1.39626)
PSM_DH_UPPER = (1.588, 0.925025, 0.24, 4.53786, 1.39626, 1.39626)
PSM_TOOLTIP_OFFSET = np.array([[0, -1, 0, 0], [0, 0, 1, 0], [-1, 0, 0, 0], [0, 0, 0, 1]],
                              dtype=float)
PSM_Y = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.0102], [0, 0, 0, 1]], dtype=float)


def _mdh(alpha: float, a: float, theta: float, d: float) -> NDArray[np.float64]:
    ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
    Rx = np.array([[1, 0, 0, 0], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1]])
    Tx = np.eye(4)
    Tx[0, 3] = a
    Rz = np.array([[ct, -st, 0, 0], [st, ct, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    Tz = np.eye(4)
    Tz[2, 3] = d
    return Rx @ Tx @ Rz @ Tz


def psm_dh_frames(q6) -> list[NDArray[np.float64]]:
    """DH frames 1..6 (base frame = DH frame 0) for the six arm+wrist joints."""
    X = np.eye(4)
    out = []
    for (alpha, a, theta, d, kind, off), qi in zip(PSM_DH, q6, strict=True):
        if kind == "R":
            X = X @ _mdh(alpha, a, theta + off + qi, d)
        else:
            X = X @ _mdh(alpha, a, theta, d + off + qi)
        out.append(X)
    return out


def psm_dh_tip(q6) -> NDArray[np.float64]:
    """URDF tool tip predicted by the DH table: X · T_6 · tooltip_offset · Y with X = I."""
    return psm_dh_frames(q6)[-1] @ PSM_TOOLTIP_OFFSET @ PSM_Y


def distal_frame(robot: rcmarm.Robot) -> str:
    """The frame with the most moving joints between it and the root (first such in order)."""
    depth = [int(np.sum(robot.tree.qidx[robot.tree.chain(i)] >= 0))
             for i in range(len(robot.frame_names))]
    return robot.frame_names[int(np.argmax(depth))]


# ---------------------------------------------------------------- a small synthetic RCM arm
def rcm_arm_urdf(wrist_offset: float = 0.0091, mimic_tags: bool = False) -> str:
    """A 10-joint RCM arm (2 revolute Cartesian joints, roll, a 3-joint parallelogram pitch,
    insertion, instrument roll, 2 wrist joints) built so that the RCM is exact.

    Roll link frame: roll axis x through the origin; pitch pivots P7 = (0.1, 0, 0.2),
    P8 = P7 + a, P9 = P8 + b with a = (0.1, 0, 0.3), b = (0.4, 0, −0.2); the RCM is
    P9 − a = P7 + b = (0.5, 0, 0), on the roll axis; the instrument runs from P9 along −a.
    """
    def mim(src: str, m: float) -> str:
        return f'<mimic joint="{src}" multiplier="{m}"/>' if mimic_tags else ""

    lim = '<limit lower="-1" upper="1" effort="1" velocity="1"/>'
    u = np.array([-0.1, 0.0, -0.3]) / np.linalg.norm([0.1, 0.0, 0.3])  # instrument direction
    w = 0.45 * u  # P9 -> first wrist joint
    o = wrist_offset * u
    links = ["base", "L1", "L2", "L6", "L7", "L8", "L9", "L10", "L11", "L12", "L13", "rcm_link"]
    joints = [
        ("J1", "revolute", "base", "L1", "0 0 0", "0 0 1", lim),
        ("J2", "revolute", "L1", "L2", "0 0 0.2", "0 1 0", lim),
        ("J6", "revolute", "L2", "L6", "0.1 0 0", "1 0 0", lim),
        ("J7", "revolute", "L6", "L7", "0.1 0 0.2", "0 1 0", lim),
        ("J8", "revolute", "L7", "L8", "0.1 0 0.3", "0 1 0", lim + mim("J7", -1.0)),
        ("J9", "revolute", "L8", "L9", "0.4 0 -0.2", "0 1 0", lim + mim("J8", -1.0)),
        ("J10", "prismatic", "L9", "L10", "0 0 0", "-0.1 0 -0.3",
         '<limit lower="-0.1" upper="0.2" effort="1" velocity="1"/>'),
        ("J11", "revolute", "L10", "L11", "0 0 0", "-0.1 0 -0.3", lim),
        ("J12", "revolute", "L11", "L12", " ".join(repr(float(v)) for v in w), "0 1 0", lim),
        ("J13", "revolute", "L12", "L13", " ".join(repr(float(v)) for v in o), "0.3 0 -0.1", lim),
        ("rcm_fixed", "fixed", "L6", "rcm_link", "0.5 0 0", "1 0 0", ""),
    ]
    body = "".join(f'<link name="{n}"/>' for n in links)
    for name, t, p, c, xyz, axis, extra in joints:
        body += (f'<joint name="{name}" type="{t}"><parent link="{p}"/><child link="{c}"/>'
                 f'<origin xyz="{xyz}" rpy="0 0 0"/><axis xyz="{axis}"/>{extra}</joint>')
    return f'<?xml version="1.0"?>\n<robot name="rcm_arm">{body}</robot>\n'


RCM_ARM_TOML = """urdf = "{urdf}"
eef_frame = "L13"
rcm_frame = "{rcm}"
cartesian_joints = ["J1", "J2"]
roll_joint = "J6"
pitch_joint = "J7"
insertion_joint = "J10"
instrument_roll_joint = "J11"
wrist_joints = ["J12", "J13"]
"""
RCM_ARM_COUPLING = """[coupling]
J8 = {{ joint = "J7", multiplier = -1.0 }}
J9 = {{ joint = "J7", multiplier = 1.0, offset = 0.0 }}
"""


def write_rcm_arm(tmp_path: Path, wrist_offset: float = 0.0091, mimic_tags: bool = False,
                  rcm: str = "rcm_link") -> rcmarm.Robot:
    """Write the synthetic arm (URDF + TOML) in tmp_path and load it. Without mimic tags the
    coupling comes from the TOML (q8 = −q7, q9 = q7); with them, J9 mimics J8 (a mimic of a
    mimic: q9 = −q8 = q7)."""
    urdf = tmp_path / "rcm_arm.urdf"
    urdf.write_text(rcm_arm_urdf(wrist_offset, mimic_tags))
    text = RCM_ARM_TOML.format(urdf=urdf.name, rcm=rcm)
    if not mimic_tags:
        text += RCM_ARM_COUPLING.format()
    toml = tmp_path / "rcm_arm.toml"
    toml.write_text(text)
    return rcmarm.load_robot(toml)


# ---------------------------------------------------------------- servers and the browser
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


class ScriptedController(rcmarm.control.Controller):
    """A controller that never moves (tests of the done rule): each step has the given
    status, σ_min (sigma), a position error of 1 cm and, at step ``blocked_at`` (-2: every
    step), the joints ``blocked``."""

    name = "spherical"
    tasks: tuple = ()  # (a scene arm lists its controller's tasks)

    def __init__(self, status="limited", sigma=5e-4, blocked=(), blocked_at=-1, dt=1e-3):
        self.params = rcmarm.control.ResolvedRatesParams(dt=dt)
        self.status, self.sigma, self.blocked, self.blocked_at = status, sigma, blocked, blocked_at
        self.k = 0

    def frame(self, robot):
        return robot.arm.eef_frame

    def reset(self, robot, q=None):
        self.k = 0

    def step(self, robot, q, X_ref, *, feedforward=None):
        k, self.k = self.k, self.k + 1
        blocked = self.blocked if self.blocked_at in (k, -2) else ()
        return rcmarm.control.StepResult(np.array(q, dtype=float), np.zeros(robot.n),
                                         np.full(6, 1e-3), self.status, 0.01, 0.0, self.sigma,
                                         scale=0.5, blocked=blocked)


def manual_arm(model, **kw) -> rcmarm.Arm:
    """An :class:`rcmarm.Arm` started without its thread: the test steps it (``arm.step()``)."""
    return rcmarm.Arm(model, **kw).start(thread=False)


def run_move(arm, h, limit: int = 40000) -> None:
    """Step a manually started ``arm`` until its move ``h`` is done (at most ``limit``
    periods, else AssertionError)."""
    for _ in range(limit):
        if not h.is_busy():
            return
        arm.step()
    raise AssertionError(f"move not done after {limit} periods: {h}")


def cli_run(*argv: str) -> subprocess.CompletedProcess:
    """``rcmarm ARGV...`` in a fresh interpreter (this checkout's src first), captured."""
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    return subprocess.run([sys.executable, "-m", "rcmarm.cli", *argv], capture_output=True,
                          text=True, env=env, timeout=300)


def one_error_line(r: subprocess.CompletedProcess, *words: str) -> str:
    """The CLI failed as a user is told: exit 2, one line ``rcmarm: error: ...`` holding every
    one of ``words``; returns it."""
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rcmarm: error: "), r.stderr[-2000:]
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred, timeout: float = 5.0, period: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return bool(pred())


def browser():
    """Playwright's sync_playwright, with Debian's Chromium (skips where it is missing)."""
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not found (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not importable (pip install playwright)")
    return sync_playwright


def held_joint1_arm(tmp_path: Path) -> rcmarm.Robot:
    """The bundled Arm V1.0 with its first set-up joint on its brake: ``held_joints =
    ["Joint1"]``, the other four Cartesian joints as before."""
    src = rcmarm.model.bundled_model_path()
    text = src.read_text().replace('cartesian_joints = ["Joint1", "Joint2", "Joint3", "Joint4", '
                                   '"Joint5"]', 'cartesian_joints = ["Joint2", "Joint3", '
                                   '"Joint4", "Joint5"]\nheld_joints = ["Joint1"]')
    assert "held_joints" in text
    p = tmp_path / "arm.toml"
    p.write_text(text.replace('urdf = "', f'urdf = "{src.parent}/'))
    return rcmarm.load_robot(p)


def offset_pose(robot: rcmarm.Robot, dp, mode: str = "spherical") -> NDArray[np.float64]:
    """The home pose (4, 4) of the frame a control ``mode`` drives, moved by ``dp`` (3,) [m]
    (base frame): a reach target."""
    from rcmarm.control import make_controller

    X = robot.pose(robot.home, make_controller(mode).frame(robot)).copy()
    X[:3, 3] += dp
    return X


def scaled_model(name: str | None, k: float) -> rcmarm.Robot:
    """A bundled arm with every length times ``k`` (``k = 1000``: the model in mm): the URDF
    joints' origins, a prismatic joint's limits and speed, a mimic's offset of one, the arm
    description's home (prismatic entries), limits and RCM tolerance. Angles unchanged."""
    import dataclasses

    from rcmarm.model.loader import read_model

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        urdf, desc = read_model(name)
    assert desc is not None
    pris = {j.name for j in urdf.joints if j.type == "prismatic"}
    joints = []
    for j in urdf.joints:
        X = j.origin.copy()
        X[:3, 3] *= k
        ch: dict = {"origin": X}
        if j.name in pris:
            ch.update(lower=j.lower * k, upper=j.upper * k, velocity=j.velocity * k)
            if j.mimic is not None:
                ch["mimic"] = dataclasses.replace(j.mimic, offset=j.mimic.offset * k)
        joints.append(dataclasses.replace(j, **ch))
    limits = {n: {f: (v * k if n in pris else v) for f, v in lim.items()}
              for n, lim in desc.limits.items()}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r1 = rcmarm.Robot(urdf, arm=desc)  # the joint order of the home vector
        home = desc.home if desc.home is None else tuple(
            v * k if t == "prismatic" else v for v, t in zip(desc.home, r1.joint_types,
                                                             strict=True))
        desc = dataclasses.replace(desc, home=home, limits=limits,
                                   rcm_tolerance=desc.rcm_tolerance * k)
        return rcmarm.Robot(dataclasses.replace(urdf, joints=tuple(joints)), arm=desc)


def kernel_sigma_min(robot: rcmarm.Robot, spec, Q: NDArray[np.float64]) -> NDArray[np.float64]:
    """σ_min of each row of Q through the compiled workspace fold: a grid of one voxel that
    holds every tip, one row at a time (the voxel keeps the max). ``spec``: a study's
    ``rcmarm.study.workspace._Spec`` (its frame, joints and length scale)."""
    import dataclasses

    from rcmarm.study.workspace import _fold_compiled, _grids

    big = dataclasses.replace(spec, origin=(-1e9, -1e9, -1e9), resolution=2e9, shape=(1, 1, 1),
                              sigma=True)
    out = []
    for q in Q:
        g = _grids(big)
        _fold_compiled(robot, big, q[None, :], np.full((1, len(spec.idx)), 0.5), g)
        out.append(float(g.sigma[0]))
    return np.array(out)


# ---------------------------------------------------------------- meshes (brute force)
def voxel_mesh(mask, pitch: float, origin=(0.0, 0.0, 0.0)):
    """The closed, outward-oriented surface of a voxel set (a boolean (I, J, K) grid, no two
    voxels touching only along an edge or a corner): ``(vertices (V, 3), triangles (T, 3))``,
    voxel (i, j, k) the cube ``origin + pitch [i, i+1] x [j, j+1] x [k, k+1]``. An L or a U of
    voxels is a concave closed mesh."""
    m = np.pad(np.asarray(mask, dtype=bool), 1)
    verts: dict[tuple[int, int, int], int] = {}
    tris = []

    def vid(c):
        return verts.setdefault(c, len(verts))

    # a face of voxel c toward axis a, side s: its corners counter-clockwise seen from outside
    for idx in zip(*np.nonzero(m), strict=True):
        for a in range(3):
            for s in (-1, 1):
                nb = list(idx)
                nb[a] += s
                if m[tuple(nb)]:
                    continue
                b, c = (a + 1) % 3, (a + 2) % 3
                base = list(idx)
                if s > 0:
                    base[a] += 1
                corners = []
                for db, dc in ((0, 0), (1, 0), (1, 1), (0, 1)):
                    p = list(base)
                    p[b] += db
                    p[c] += dc
                    corners.append(vid(tuple(p)))
                if s < 0:
                    corners = corners[::-1]
                tris += [[corners[0], corners[1], corners[2]], [corners[0], corners[2], corners[3]]]
    V = np.array(sorted(verts, key=verts.get), dtype=float) - 1.0
    return np.asarray(origin, dtype=float) + pitch * V, np.array(tris)


def torus_mesh(R: float, r: float, nu: int, nv: int, center=(0.0, 0.0, 0.0), axis_R=None):
    """A closed torus (major radius R, tube radius r; 2 nu nv triangles, outward), axis z
    (or rotated by ``axis_R`` (3, 3)), centred at ``center``."""
    u = 2 * np.pi * np.arange(nu) / nu
    v = 2 * np.pi * np.arange(nv) / nv
    U, W = np.meshgrid(u, v, indexing="ij")
    P = np.stack([(R + r * np.cos(W)) * np.cos(U), (R + r * np.cos(W)) * np.sin(U),
                  r * np.sin(W)], axis=-1).reshape(-1, 3)
    i = np.arange(nu)[:, None]
    j = np.arange(nv)[None, :]
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    T = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                        np.stack([a, c, d], -1).reshape(-1, 3)])
    if axis_R is not None:
        P = P @ np.asarray(axis_R).T
    return P + np.asarray(center, dtype=float), T


def winding_number(vertices, triangles, x) -> NDArray[np.float64]:
    """The generalized winding number (Jacobson et al. 2013) of points ``x`` (k, 3): 1 inside
    an outward closed mesh, 0 outside; van Oosterom & Strackee's solid angle per triangle."""
    P = np.asarray(vertices, dtype=float)[np.asarray(triangles)][None]
    X = np.atleast_2d(np.asarray(x, dtype=float))[:, None]
    A, B, C = P[..., 0, :] - X, P[..., 1, :] - X, P[..., 2, :] - X
    la, lb, lc = (np.linalg.norm(A, axis=-1), np.linalg.norm(B, axis=-1),
                  np.linalg.norm(C, axis=-1))
    num = (A * np.cross(B, C)).sum(axis=-1)
    den = (la * lb * lc + (A * B).sum(axis=-1) * lc + (B * C).sum(axis=-1) * la
           + (C * A).sum(axis=-1) * lb)
    return 2.0 * np.arctan2(num, den).sum(axis=1) / (4.0 * np.pi)


def _point_triangles(p, P):
    """Distances of the points p (..., 3) from the triangles P (..., 3, 3) (Ericson 5.1.5,
    written again here so the brute force shares no code with rcmarm): the projection on
    the plane if it is inside, else the closest point of the three edges."""
    a, b, c = P[..., 0, :], P[..., 1, :], P[..., 2, :]
    n = np.cross(b - a, c - a)

    def dot(x, y):
        return (x * y).sum(axis=-1)

    t = dot(p - a, n) / dot(n, n)
    q = p - t[..., None] * n
    inside = ((dot(np.cross(b - q, c - q), n) >= 0) & (dot(np.cross(c - q, a - q), n) >= 0)
              & (dot(np.cross(a - q, b - q), n) >= 0))
    bd = np.where(inside, dot(p - q, p - q), np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        s = np.clip(dot(p - u, e) / dot(e, e), 0, 1)
        y = u + s[..., None] * e
        bd = np.where(inside, bd, np.minimum(bd, dot(p - y, p - y)))
    return np.sqrt(bd)


def brute_segments_mesh(vertices, triangles, A, B) -> NDArray[np.float64]:
    """Unsigned distances (S,) of the segments [A_s, B_s] ((S, 3) each) from the mesh surface,
    by brute force over every triangle: the end points against each triangle, the segment
    against each triangle edge (closed-form segment–segment, clamped), 0 where it passes
    through a triangle."""
    P = np.asarray(vertices, dtype=float)[np.asarray(triangles)][None]  # (1, T, 3, 3)
    A = np.asarray(A, dtype=float).reshape(-1, 1, 3)
    B = np.asarray(B, dtype=float).reshape(-1, 1, 3)
    shape = (A.shape[0], P.shape[1])
    best = np.minimum(_point_triangles(np.broadcast_to(A, (*shape, 3)), np.broadcast_to(
        P, (*shape, 3, 3))), _point_triangles(np.broadcast_to(B, (*shape, 3)),
                                              np.broadcast_to(P, (*shape, 3, 3))))
    d1 = B - A

    def dot(x, y):
        return (x * y).sum(axis=-1)

    for k in range(3):
        u, v = P[..., k, :], P[..., (k + 1) % 3, :]
        d2 = v - u
        r = A - u
        a11, a22, a12 = dot(d1, d1), dot(d2, d2), dot(d2, d1)
        f, c = dot(d2, r), dot(r, d1)
        den = a11 * a22 - a12 * a12
        ok = den > 1e-30
        s = np.where(ok, np.clip((a12 * f - c * a22) / np.where(ok, den, 1.0), 0, 1), 0.0)
        t = np.clip((a12 * s + f) / a22, 0, 1)
        s = np.where(a11 > 0, np.clip((a12 * t - c) / np.where(a11 > 0, a11, 1.0), 0, 1), 0.0)
        w = A + s[..., None] * d1 - (u + t[..., None] * d2)
        best = np.minimum(best, np.sqrt(dot(w, w)))
    n = np.cross(P[..., 1, :] - P[..., 0, :], P[..., 2, :] - P[..., 0, :])
    ha, hb = dot(A - P[..., 0, :], n), dot(B - P[..., 0, :], n)
    cross = ha * hb < 0
    if cross.any():
        si, ti = np.nonzero(cross)
        sc = ha[si, ti] / (ha[si, ti] - hb[si, ti])
        x = A[si, 0] + sc[:, None] * d1[si, 0]
        hit = _point_triangles(x, P[0, ti]) <= 1e-12
        best[si[hit], ti[hit]] = 0.0
    return best.min(axis=1)


def brute_segment_mesh(vertices, triangles, a, b) -> float:
    """:func:`brute_segments_mesh` of one segment [a, b]."""
    return float(brute_segments_mesh(vertices, triangles, np.asarray(a)[None],
                                     np.asarray(b)[None])[0])


def brute_signed_segments_mesh(vertices, triangles, A, B) -> NDArray[np.float64]:
    """Signed distances (S,) of segments from a closed outward mesh: the brute-force distance,
    negative where the generalized winding number of the segment's midpoint is 1 (0 where the
    segment touches or crosses the surface)."""
    d = brute_segments_mesh(vertices, triangles, A, B)
    w = winding_number(vertices, triangles, 0.5 * (np.asarray(A) + np.asarray(B)))
    return np.where(w > 0.5, -d, d)


def brute_signed_segment_mesh(vertices, triangles, a, b) -> float:
    """:func:`brute_signed_segments_mesh` of one segment [a, b]."""
    return float(brute_signed_segments_mesh(vertices, triangles, np.asarray(a)[None],
                                            np.asarray(b)[None])[0])


# ---------------------------------------------------------------- the quick tier
#: The slow tier: test functions (all their parametrizations) that took 2.5 s or more on two
#: loaded cores (``pytest --durations=0``). The quick command, ``pytest -m "not slow"``, leaves
#: them out; the full command (CI's) runs everything. One list; tests/test_tiers.py checks that
#: every entry names a test that exists.
SLOW_TESTS: dict[str, tuple[str, ...]] = {
    "tests/plan/test_planning.py": (
        "test_a_larger_clearance_rejects_the_plans_that_come_closer",
        "test_a_plan_on_set_up_joints_puts_each_rcm_on_its_port",
        "test_moving_the_target_moves_the_plan",
        "test_the_first_plan_is_the_known_answer",
        "test_the_result_is_the_same_on_two_workers_and_resumes",
    ),
    "tests/plan/test_plan_output.py": (
        "test_the_cli_writes_the_plan",
        "test_the_figure_and_the_viewer_drawing",
        "test_the_scene_puts_each_rcm_on_its_port_and_runs",
    ),
    "tests/control/test_compiled_safety.py": (
        "test_fast_speeds_and_the_insertion_depth_bound",
        "test_on_the_endoscope_and_the_si_psm",
        "test_on_the_psm_with_its_idle_jaw",
        "test_scene_arms_run_compiled",
        "test_the_compiled_safety_tasks_equal_the_reference",
        "test_the_crossing_reach_is_the_same_compiled",
    ),
    "tests/control/test_compiled_stack.py": (
        "test_any_stack_equals_the_reference_on_the_bundled_arm",
        "test_any_stack_equals_the_reference_on_the_psm",
        "test_fast_speeds_and_the_insertion_depth_bound",
        "test_the_controller_runs_the_compiled_step",
    ),
    "tests/control/test_endoscope.py": (
        "test_spherical_mode_reaches_position_targets",
    ),
    "tests/control/test_fast_task_priority.py": (
        "test_parameters_equal_reference",
        "test_simulations_are_the_same",
    ),
    "tests/control/test_joint_inequalities.py": (
        "test_crossing_scenes_never_below_d_safe",
    ),
    "tests/control/test_limit_decisions.py": (
        "test_decisions_at_every_limit",
    ),
    "tests/control/test_resolved_rates.py": (
        "test_converges_to_reachable_targets",
    ),
    "tests/control/test_safety_reaches.py": (
        "test_crossing_reaches_never_enter",
    ),
    "tests/control/test_mesh_reaches.py": (
        "test_crossing_reaches_past_concave_meshes_never_enter",
    ),
    "tests/control/test_task_priority.py": (
        "test_default_stack_reaches_targets_and_holds_the_rcm",
        "test_every_algorithm_reaches",
    ),
    "tests/drive/test_server.py": (
        "test_a_killed_client_leaves_the_arm_holding",
        "test_rcmarm_serve_command",
        "test_remote_servo_cp_circle",
    ),
    "tests/geometry/test_capsule_fit.py": (
        "test_arm_avoidance_keeps_d_safe_from_the_fitted_capsules",
        "test_bundled_meshes_every_vertex_inside",
        "test_every_point_inside_on_random_clouds",
        "test_nothing_smaller_about_the_axis_holds_the_points",
        "test_the_docs_example_table_works",
        "test_toml_auto_mesh_false_margin_and_explicit_entries",
    ),
    "tests/kinematics/test_random_chains.py": (
        "test_fk_matches_pinocchio",
        "test_jacobian_matches_fd_and_pinocchio",
    ),
    "tests/model/test_compare.py": (
        "test_a_model_against_itself",
        "test_classic_ecm_urdf_against_its_dh_table",
        "test_classic_psm_urdf_against_the_si_dh_geometry",
        "test_cli_compare_table_and_json",
        "test_recovers_a_mirrored_joint_an_offset_and_a_base_transform",
        "test_si_urdf_against_the_dvrk_kinematics",
    ),
    "tests/model/test_hostile.py": (
        "test_cli_refuses_a_deep_toml",
        "test_cli_refuses_a_huge_origin",
        "test_every_bad_model_ends_in_an_rcmarm_error",
    ),
    "tests/scene/test_scene.py": (
        "test_crossing_targets_keep_d_safe",
    ),
    "tests/scene/test_scene_cli.py": (
        "test_simulate_with_a_safety_stack_plots_its_margins",
    ),
    "tests/sim/test_recipe.py": (
        "test_cli_rerun_subprocess_exit_codes",
    ),
    "tests/sim/test_run_folder.py": (
        "test_a_new_run_replaces_the_folder_whole_no_stale_plots",
        "test_a_signal_leaves_the_previous_run_and_no_temp_files",
        "test_concurrent_runs_into_one_folder_leave_one_whole_run",
        "test_view_of_a_zip_bomb_is_one_line_exit_2",
    ),
    "tests/sim/test_simulate.py": (
        "test_cli_target_at_rcm_is_refused",
    ),
    "tests/sim/test_sweep.py": (
        "test_cli_sweep",
        "test_two_workers_write_the_same_parquet",
    ),
    "tests/study/test_design.py": (
        "test_zero_design_is_the_port_study_and_workers_agree",
    ),
    "tests/study/test_dexterity_units.py": (
        "test_a_port_ranking_is_the_same_in_mm",
        "test_the_cli_prints_the_estimate_and_records_l",
    ),
    "tests/study/test_study_cli.py": (
        "test_study_through_an_existing_scheduler",
        "test_workspace_and_ports_on_two_workers_equal_one_process",
    ),
    "tests/study/test_workspace.py": (
        "test_same_map_on_a_local_cluster_of_two_workers",
    ),
    "tests/test_cli.py": (
        "test_bad_input_subprocess",
    ),
    "tests/test_cli_physics.py": (
        "test_simulate_mujoco_reaches_the_readme_target",
    ),
    "tests/test_docs_arms.py": (
        "test_command_runs",
    ),
    "tests/test_docs_physics.py": (
        "test_command_runs",
    ),
    "tests/test_examples.py": (
        "test_example_runs",
    ),
    "tests/test_manners.py": (
        "test_cli_simulation_progress_on_a_terminal_only",
    ),
    "tests/test_optional.py": (
        "test_cli_works_without_extras",
        "test_studies_without_the_study_extra",
    ),
    "tests/test_simd_builds.py": (
        "test_compiled_paths_with_simd_build_forced",
    ),
    "tests/viz/test_figures_for_papers.py": (
        "test_simulate_plot_options",
    ),
    "tests/viz/test_viewer.py": (
        "test_browser_draws_the_arm",
    ),
    "tests/viz/test_viz_figures.py": (
        "test_plot_run_writes_pngs",
    ),
}



# ---------------------------------------------------------------- crossing scenes
def crossing_scene(models, rng: np.random.Generator, d_safe: float = 0.01,
                   radius: tuple[float, float] = (0.022, 0.035), dz: float = 0.004,
                   backend: str = "auto"):
    """A scene of ``models`` (bundled names) whose tips sit on a circle of a random radius
    (in ``radius`` [m]) about the world origin, each arm turned about the vertical so that
    its body points away from the middle (±0.4 rad), heights within ±``dz``; each target is
    the tip's mirror through the vertical axis (plus 3 mm noise): the instruments cross.
    Returns ``(scene, targets)`` (world-frame end-effector poses by arm name)."""
    from rcmarm.scene import Scene

    robots = [rcmarm.load_robot(m) for m in models]
    rad = rng.uniform(*radius)
    phi0 = rng.uniform(0.0, 2.0 * np.pi)
    arms = []
    for i, r in enumerate(robots):
        tip = r.pose(r.home, r.arm.tip_frame)[:3, 3]
        phi = phi0 + 2.0 * np.pi * i / len(robots) + rng.uniform(-0.3, 0.3)
        th = phi + rng.uniform(-0.4, 0.4)
        T = np.eye(4)
        T[:3, :3] = [[np.cos(th), -np.sin(th), 0.0], [np.sin(th), np.cos(th), 0.0],
                     [0.0, 0.0, 1.0]]
        want = rad * np.array([np.cos(phi), np.sin(phi), 0.0]) + [0.0, 0.0,
                                                                   rng.uniform(-dz, dz)]
        T[:3, 3] = want - T[:3, :3] @ tip
        arms.append((f"a{i}", r, T))
    targets = {}
    for name, r, T in arms:
        X = T @ r.pose(r.home, r.arm.eef_frame)
        tip_w = T[:3, :3] @ r.pose(r.home, r.arm.tip_frame)[:3, 3] + T[:3, 3]
        X[:3, 3] += -2.0 * tip_w * np.array([1.0, 1.0, 0.0]) + rng.normal(size=3) * 0.003
        targets[name] = X
    return Scene.from_arms(arms, d_safe=d_safe, backend=backend), targets
