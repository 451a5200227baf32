"""rcmarm beside Pinocchio and the Robotics Toolbox: kinematics, one control step, batches.

    python benchmarks/bench_kinematics.py            # the full run (~3 min, needs ~4 GB RAM)
    python benchmarks/bench_kinematics.py --quick    # smaller N, fewer rounds (~40 s)

Loads the bundled Arm V1.0 URDF into rcmarm, Pinocchio and Robotics Toolbox (optional benchmark
dependencies: ``pip install pin roboticstoolbox-python``; a missing one shows as n/a), checks that
they agree (end-effector pose and coupled 6×11 Jacobian to 1e-9), then times them interleaved in
this one process (blocks of calls, the libraries in rotating order, medians over the blocks) and
prints tables of medians and ratios:

1. per call from Python: end-effector FK, the coupled 6×11 Jacobian, one resolved-rates step
   (rcmarm's fused step vs the same step built on Pinocchio or RTB with numpy's pinv), one
   task-priority step of the default stack (rcmarm's compiled step vs its numpy reference and the
   same stack on Pinocchio's FK and Jacobians with rcmarm's numpy sns solver);
2. batched FK and Jacobian throughput (rcmarm on all cores; Pinocchio and RTB in a Python loop);
3. rcmarm's batch throughput against N (1e3 … 1e7) and all three against chain length (random
   URDF chains of 6 … 60 joints); a chunked reduction over 1e8 configurations in bounded memory;
4. the compute time of a simulated 5 s reach at 1 kHz and the start-up of ``rcmarm fk``.

The URDF has no <mimic> tags (the coupling is in the arm's TOML), so Pinocchio and RTB get the
coupled URDF values q_urdf = A q + b, built once outside their timings (which favours them), and
their Jacobians are multiplied by A. RTB 1.5's URDF import mis-places frames for an axis with CAD
noise (Joint2's axis "0 1 1E-17" comes out rotated by ~57°): RTB loads a copy with such
components (|x| < 1e-12) set to 0, which changes the kinematics by ~1e-16.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
import warnings
from pathlib import Path

import numpy as np

import rcmarm
from rcmarm import Robot, _core
from rcmarm.control import ResolvedRates, TaskPriority
from rcmarm.control.priority import Level
from rcmarm.kinematics.fast import compiled_model, default_threads, fk_reduce, jacobian_chunks
from rcmarm.kinematics.so3 import exp_so3, log_so3, rpy_to_matrix
from rcmarm.model import parse_urdf_string
from rcmarm.sim import simulate

warnings.simplefilter("ignore", DeprecationWarning)
try:
    import pinocchio as pin
except ImportError:  # an optional benchmark dependency
    pin = None
try:
    import roboticstoolbox as rtb
except ImportError:
    rtb = None

EEF = "Link13"
AGREE_TOL = 1e-9


# ---------------------------------------------------------------- timing
class Bench:
    """Interleaved timing: each candidate (a statement) runs in blocks of ~`block` seconds, the
    candidates in rotating order, `rounds` times; the result is the median time per call."""

    def __init__(self, rounds: int, block: float = 0.004):
        self.rounds, self.block = rounds, block

    def run(self, cands: dict[str, tuple[str, dict]]) -> dict[str, float]:
        timers = {k: timeit.Timer(stmt, globals=ns) for k, (stmt, ns) in cands.items()}
        number = {}
        for k, t in timers.items():
            n, dt = 1, 0.0
            while True:
                dt = t.timeit(n)
                if dt > self.block / 4 or n >= 1 << 22:
                    break
                n *= 4
            number[k] = max(1, int(n * self.block / max(dt, 1e-9)))
        samples: dict[str, list[float]] = {k: [] for k in timers}
        keys = list(timers)
        for r in range(self.rounds):
            for k in keys[r % len(keys):] + keys[:r % len(keys)]:
                samples[k].append(timers[k].timeit(number[k]) / number[k])
        return {k: statistics.median(v) for k, v in samples.items()}


def median_wall(fn, repeat: int) -> float:
    fn()  # warm: first-use set-up, page faults of the output
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


# ---------------------------------------------------------------- URDFs for the others
def strip_geometry(text: str) -> str:
    return re.sub(r"<(visual|collision)>.*?</\1>", "", text, flags=re.S)


def snap_axes(text: str) -> str:
    def snap(m):
        v = [0.0 if abs(float(x)) < 1e-12 else float(x) for x in m.group(1).split()]
        return '<axis xyz="' + " ".join(repr(x) for x in v) + '"'
    return re.sub(r'<axis\s+xyz="([^"]*)"', snap, text)


class PinArm:
    """Pinocchio with the coupling applied by hand (q_urdf = A q + b; J = J_urdf A)."""

    def __init__(self, xml: str, robot: Robot, frame: str):
        self.model = pin.buildModelFromXML(xml)
        self.data = self.model.createData()
        self.fid = self.model.getFrameId(frame)
        idx = [self.model.joints[self.model.getJointId(n)].idx_q for n in robot.joint_names]
        self.perm = np.array(idx)
        self.A = np.ascontiguousarray(robot.coupling.A)
        self.robot = robot
        self.same_order = np.array_equal(self.perm, np.arange(self.model.nv))

    def q_pin(self, q):
        out = np.zeros(self.model.nq)
        out[self.perm] = self.robot.q_urdf(q)
        return out

    def pose(self, qp):
        pin.forwardKinematics(self.model, self.data, qp)
        return pin.updateFramePlacement(self.model, self.data, self.fid).homogeneous

    def jacobian(self, qp):
        J = pin.computeFrameJacobian(self.model, self.data, qp, self.fid, pin.LOCAL_WORLD_ALIGNED)
        return (J if self.same_order else J[:, self.perm]) @ self.A


class RtbArm:
    """Robotics Toolbox: the ETS of the chain to the frame (its fastest calls, C extension)."""

    def __init__(self, path: str, robot: Robot, frame: str):
        self.model = rtb.Robot.URDF(path)
        link = next(lk for lk in self.model.links if lk.name == frame)
        self.ets = self.model.ets(end=link)
        order = {}
        for lk in self.model.links:
            if lk.isjoint:
                order[lk.name] = lk.jindex
        # rcmarm's q_urdf order (tree order) to RTB's joint order, by child link name.
        child = {j.name: j.child for j in robot.urdf.joints}
        self.perm = np.array([order[child[n]] for n in robot.joint_names])
        self.A = np.ascontiguousarray(robot.coupling.A)
        self.robot = robot
        # the chain's joints (the ETS reads only those, in its own order)
        self.cols = np.array([lk.jindex for lk in reversed(list(self._chain(link)))])
        self.whole = np.array_equal(self.cols, np.arange(self.model.n))
        self.same_order = np.array_equal(self.perm, np.arange(self.model.n))

    @staticmethod
    def _chain(link):
        while link is not None:
            if link.isjoint:
                yield link
            link = link.parent

    def q_rtb(self, q):
        out = np.zeros(self.model.n)
        out[self.perm] = self.robot.q_urdf(q)
        return out

    def pose(self, qr):
        return self.ets.eval(qr if self.whole else qr[self.cols])

    def jacobian(self, qr):
        if self.whole and self.same_order:  # the arm: no re-indexing
            return self.ets.jacob0(qr) @ self.A
        J = np.zeros((6, self.model.n))
        J[:, self.cols] = self.ets.jacob0(qr[self.cols])
        return J[:, self.perm] @ self.A


# ---------------------------------------------------------------- the step built on the others
def twist_zones(p_e, rv, prm):
    """Eqs. 17, 19 (as rcmarm.control.twist)."""
    d = math.sqrt(p_e @ p_e)
    if d < prm.p_eps:
        v = np.zeros(3)
    elif d < prm.n_t * prm.v_max * prm.dt:
        v = p_e / (prm.n_t * prm.dt)
    else:
        v = prm.v_max * p_e / d
    th = math.sqrt(rv @ rv)
    if th < prm.theta_eps:
        w = np.zeros(3)
    elif th < prm.n_r * prm.w_max * prm.dt:
        w = rv / (prm.n_r * prm.dt)
    else:
        w = prm.w_max * rv / th
    return np.concatenate([v, w])


def make_pinv_step(pose_fn, jac_fn, robot: Robot, joints, prm, log3):
    """FK + J + numpy pinv + velocity scaling + integration, the issue's baseline step."""
    cols = np.array(joints)
    lo, hi, vl = robot.lower[cols], robot.upper[cols], robot.velocity_limit[cols]

    def step(q, qx, X_ref):
        X = pose_fn(qx)
        J = jac_fn(qx)[:, cols]
        t = twist_zones(X_ref[:3, 3] - X[:3, 3], log3(X_ref[:3, :3] @ X[:3, :3].T), prm)
        qd = np.linalg.pinv(J) @ t
        a = np.abs(qd)
        scale = min(1.0, float(np.min(np.where(a > vl, vl / np.maximum(a, 1e-300), 1.0))))
        q_next = q.copy()
        q_next[cols] = np.clip(q[cols] + qd * scale * prm.dt, lo, hi)
        return q_next
    return step


def make_tp_step(P: PinArm, robot: Robot, ctrl: TaskPriority, q0):
    """TaskPriority()'s step (rcm > pose > limit_avoidance, the joint limits at every level, sns)
    written in numpy on Pinocchio's FK and Jacobians, with rcmarm's numpy sns solver: what the
    default stack costs without rcmarm's compiled step. The incision point is the RCM at q0."""
    model, data, arm, prm = P.model, P.data, robot.arm, ctrl.params
    ins_f, wf = arm.insertion_frame, arm.depth_frame
    fid = {k: model.getFrameId(robot.frame_names[f])
           for k, f in (("eef", arm.eef_frame), ("rcm", arm.rcm_frame), ("ins", ins_f), ("wr", wf))}
    z_ins = arm.insertion_axis
    rcm_gain, la_gain = ctrl.tasks[0].gain, ctrl.tasks[2].gain
    lo_u, hi_u, vel, n, ins = robot.lower, robot.upper, robot.velocity_limit, robot.n, arm.insertion
    span = hi_u - lo_u
    mid, inv = 0.5 * (lo_u + hi_u), 1.0 / span
    solver, eye = ctrl.solver, np.eye(n)
    p0 = robot.pose(q0, arm.rcm_frame)[:3, 3].copy()

    def jac(f):
        J = pin.getFrameJacobian(model, data, fid[f], pin.LOCAL_WORLD_ALIGNED)
        return (J if P.same_order else J[:, P.perm]) @ P.A

    def step(q, qp, X_ref):
        pin.computeJointJacobians(model, data, qp)  # includes the forward kinematics
        pin.updateFramePlacements(model, data)
        X = {k: data.oMf[i] for k, i in fid.items()}
        Je, Jr = jac("eef"), jac("rcm")[:3]
        p_rcm = X["rcm"].translation
        t = twist_zones(X_ref[:3, 3] - X["eef"].translation,
                        pin.log3(X_ref[:3, :3] @ X["eef"].rotation.T), prm)
        lower = lo_u.copy()  # the minimum insertion depth
        depth = (X["wr"].translation - p_rcm) @ (X["ins"].rotation @ z_ins)
        lower[ins] = max(lower[ins], q[ins] + prm.min_insertion_depth - depth)
        lb = np.minimum(np.maximum(-vel, (lower - q) / prm.dt), 0.0)
        ub = np.maximum(np.minimum(vel, (hi_u - q) / prm.dt), 0.0)
        r = (q - mid) * inv
        levels = [Level("rcm", Jr, -rcm_gain * (p_rcm - p0)), Level("pose", Je, t),
                  Level("limit_avoidance", eye, -la_gain * ((r * inv) / n), True)]
        qd = solver.solve(levels, lb, ub).qd
        return np.clip(q + qd * prm.dt, np.minimum(lower, q), np.maximum(hi_u, q))
    return step


# ---------------------------------------------------------------- random chains
def random_chain(n: int, seed: int) -> str:
    rng = np.random.default_rng(seed)
    links = "".join(f'<link name="L{i}"/>' for i in range(n + 1))
    joints = []
    for i in range(1, n + 1):
        kind = "prismatic" if rng.random() < 0.25 else "revolute"
        axis = np.zeros(3)
        axis[rng.integers(3)] = rng.choice([-1.0, 1.0])
        xyz = " ".join(repr(float(v)) for v in rng.uniform(-0.1, 0.1, 3))
        rpy = " ".join(repr(float(v)) for v in rng.uniform(-math.pi, math.pi, 3))
        ax = " ".join(repr(float(v)) for v in axis)
        joints.append(f'<joint name="J{i}" type="{kind}"><parent link="L{i - 1}"/>'
                      f'<child link="L{i}"/><origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{ax}"/>'
                      f'<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')
    return f'<?xml version="1.0"?><robot name="chain{n}">{links}{"".join(joints)}</robot>'


# ---------------------------------------------------------------- report helpers
def machine() -> str:
    cpu = "?"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        cpu = platform.processor() or "?"
    blas = {k: os.environ[k] for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE") if k in os.environ}
    return (f"{cpu}, nproc {os.cpu_count()} (this process may use {default_threads()}); "
            f"Python {platform.python_version()}, numpy {np.__version__}, "
            f"Pinocchio {pin.__version__ if pin else 'n/a'}, "
            f"Robotics Toolbox {rtb.__version__ if rtb else 'n/a'}; rcmarm batch kernels: "
            f"{_core.simd()}; OpenBLAS env: {blas or 'none'}")


def fmt_t(x: float | None) -> str:
    if x is None:
        return "n/a"
    return f"{x * 1e6:.3g} µs" if x < 1e-3 else f"{x * 1e3:.3g} ms"


def fmt_r(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3g} M/s"


def ratio(a, b) -> str:
    return "n/a" if a is None or b is None else f"{a / b:.1f}×"


def table(title: str, head: list[str], rows: list[list[str]]) -> None:
    w = [max(len(str(r[i])) for r in [head, *rows]) for i in range(len(head))]
    print(f"\n{title}")
    print("  " + "  ".join(str(h).rjust(w[i]) if i else str(h).ljust(w[i])
                           for i, h in enumerate(head)))
    for r in rows:
        print("  " + "  ".join(str(c).rjust(w[i]) if i else str(c).ljust(w[i])
                               for i, c in enumerate(r)))


# ---------------------------------------------------------------- main
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller N and fewer rounds")
    args = ap.parse_args()
    quick = args.quick
    bench = Bench(rounds=7 if quick else 21)
    print("rcmarm kinematics benchmark")
    print("machine:", machine())

    robot = rcmarm.load_robot()
    arm = robot.arm
    f_eef = robot.frame_id(EEF)
    text = strip_geometry(rcmarm.model.bundled_model_path().with_suffix(".urdf").read_text())
    tmp = Path(tempfile.mkdtemp(prefix="rcmarm_bench_"))
    (tmp / "arm.urdf").write_text(snap_axes(text))
    P = PinArm(text, robot, EEF) if pin else None
    R = RtbArm(str(tmp / "arm.urdf"), robot, EEF) if rtb else None

    # ---- agreement
    rng = np.random.default_rng(0)
    Qc = rng.uniform(robot.lower, robot.upper, (50, robot.n))
    worst = {"Pinocchio": 0.0, "RTB": 0.0}
    for q in Qc:
        X, J = robot.pose(q, EEF), robot.jacobian(q, EEF)
        for name, o, qx in (("Pinocchio", P, P and P.q_pin(q)), ("RTB", R, R and R.q_rtb(q))):
            if o is not None:
                worst[name] = max(worst[name], np.abs(o.pose(qx) - X).max(),
                                  np.abs(o.jacobian(qx) - J).max())
    print("agreement with rcmarm over 50 random q (EEF pose and 6×11 Jacobian): " + ", ".join(
        f"{k} {v:.1e}" for k, v in worst.items()))
    if max(worst.values()) > AGREE_TOL:
        print("FAILED: the libraries disagree", file=sys.stderr)
        return 1

    # ---- a chunked reduction over 1e8 configurations (first: the peak memory is this run's)
    n_big = 10**6 if quick else 10**8
    p_ref = robot.pose(robot.home, "rcm")[:3, 3]

    def sample(start, stop):
        return np.random.default_rng([7, start]).uniform(robot.lower, robot.upper,
                                                          (stop - start, robot.n))

    def far(X):
        return float(np.sqrt(((X[:, :3, 3] - p_ref) ** 2).sum(axis=1)).max())

    t0 = time.perf_counter()
    d_max = fk_reduce(robot, sample, "tip", far, max, n_configs=n_big)
    t_big = time.perf_counter() - t0
    peak = _peak_rss_mb()

    # ---- per call
    q = robot.home.copy()
    q[[5, 6, 7, 9]] = [0.3, 0.2, 0.05, 0.3]
    qp = P.q_pin(q) if P else None
    qr = R.q_rtb(q) if R else None
    ns = dict(robot=robot, q=q, P=P, R=R, qp=qp, qr=qr, f=f_eef)
    res_fk = bench.run({"rcmarm": ("robot.pose(q, 'Link13')", ns),
                        **({"pin": ("P.pose(qp)", ns)} if P else {}),
                        **({"rtb": ("R.pose(qr)", ns)} if R else {})})
    res_j = bench.run({"rcmarm": ("robot.jacobian(q, 'Link13')", ns),
                       **({"pin": ("P.jacobian(qp)", ns)} if P else {}),
                       **({"rtb": ("R.jacobian(qr)", ns)} if R else {})})

    ctrl = ResolvedRates("spherical")
    prm = ctrl.params
    X_ref = robot.pose(q, EEF)
    X_ref[:3, 3] += [0.01, -0.02, 0.015]
    X_ref[:3, :3] = exp_so3([0.1, -0.2, 0.15]) @ X_ref[:3, :3]
    steps = {}
    if P:
        steps["pin"] = make_pinv_step(P.pose, P.jacobian, robot, arm.spherical, prm, pin.log3)
    if R:
        steps["rtb"] = make_pinv_step(R.pose, R.jacobian, robot, arm.spherical, prm, log_so3)
    st = ctrl.step(robot, q, X_ref)
    for k, fn in steps.items():  # the same step: no limits are hit and no damping here
        qx = qp if k == "pin" else qr
        assert st.status == "moving" and st.damping == 0.0
        err = np.abs(fn(q, qx, X_ref) - st.q).max()
        assert err < AGREE_TOL, (k, err)
    ns.update(ctrl=ctrl, X_ref=X_ref, steps=steps)
    res_step = bench.run({"rcmarm": ("ctrl.step(robot, q, X_ref)", ns),
                          **{k: (f"steps['{k}'](q, {'qp' if k == 'pin' else 'qr'}, X_ref)", ns)
                             for k in steps}})
    ns["ref"] = ResolvedRates("spherical", backend="reference")
    t_ref_step = Bench(rounds=5).run({"r": ("ref.step(robot, q, X_ref)", ns)})["r"]

    # the task-priority step: the same target; and the instrument roll at its upper limit with a
    # target that turns it further (sns saturates it and slows the pose task)
    q_lim = q.copy()
    q_lim[arm.instrument_roll] = robot.upper[arm.instrument_roll]
    X_lim = robot.pose(q_lim, EEF)
    X_lim[:3, :3] = exp_so3([0.0, -0.2, 0.0]) @ X_lim[:3, :3]
    res_tp, tp_info = {}, {}
    for key, qq, XX in (("tp", q, X_ref), ("tp_lim", q_lim, X_lim)):
        tp, tp_ref = TaskPriority(), TaskPriority(backend="reference")
        tp.reset(robot, qq)
        tp_ref.reset(robot, qq)
        st = tp.step(robot, qq, XX)
        assert tp._kernel[2] is not None  # the compiled step
        err = np.abs(st.q - tp_ref.step(robot, qq, XX).q).max()
        assert err < 1e-12, err
        tns = dict(robot=robot, q=qq, X=XX, tp=tp, tp_ref=tp_ref, qp=P.q_pin(qq) if P else None)
        cands = {"rcmarm": ("tp.step(robot, q, X)", tns)}
        if P:
            tns["tp_pin"] = make_tp_step(P, robot, tp, qq)
            err = np.abs(tns["tp_pin"](qq, tns["qp"], XX) - st.q).max()
            assert err < AGREE_TOL, ("pin tp", err)
            cands["pin"] = ("tp_pin(q, qp, X)", tns)
        res_tp[key] = bench.run(cands)
        res_tp[key]["ref"] = Bench(rounds=5).run({"r": ("tp_ref.step(robot, q, X)", tns)})["r"]
        tp_info[key] = (st.status, [f"{r.scale:.2f}" for r in st.tasks[:3]])

    # ---- batches
    n_fast = 10**5 if quick else 10**6
    n_loop = 2000 if quick else 10000
    Q = rng.uniform(robot.lower, robot.upper, (n_fast, robot.n))
    out_X, out_J = np.empty((n_fast, 4, 4)), np.empty((n_fast, 6, robot.n))
    Qp = np.array([P.q_pin(x) for x in Q[:n_loop]]) if P else None
    Qr = np.array([R.q_rtb(x) for x in Q[:n_loop]]) if R else None

    def loop(fn, Qx):
        def run():
            for x in Qx:
                fn(x)
        return run

    def rate(fn, n, repeat):
        return n / median_wall(fn, repeat) / 1e6

    rep = 3 if quick else 7
    cm = compiled_model(robot)
    fk_rate = {"rcmarm": rate(lambda: robot.fk_batch(Q, EEF, out=out_X), n_fast, rep),
               "rcmarm1": rate(lambda: cm.fk_batch(Q, f_eef, out=out_X, threads=1),
                               n_fast, rep)}
    j_rate = {"rcmarm": rate(lambda: robot.jacobian_batch(Q, EEF, out=out_J), n_fast, rep),
              "rcmarm1": rate(lambda: cm.jacobian_batch(Q, f_eef, out=out_J, threads=1),
                              n_fast, rep)}
    if P:
        fk_rate["pin"] = rate(loop(P.pose, Qp), n_loop, rep)
        j_rate["pin"] = rate(loop(P.jacobian, Qp), n_loop, rep)
    if R:
        fk_rate["rtb"] = rate(loop(R.pose, Qr), n_loop, rep)
        j_rate["rtb"] = rate(loop(R.jacobian, Qr), n_loop, rep)

    # ---- the 5 s reach and start-up
    X_goal = robot.pose(robot.home, EEF)
    X_goal[:3, 3] += [0.15, 0.10, -0.10]
    X_goal[:3, :3] = rpy_to_matrix([0.2, -0.3, 0.4]) @ X_goal[:3, :3]
    sims, sims_cpu = [], []
    res_sim = None
    for _ in range(5 if quick else 11):
        t0, c0 = time.perf_counter(), time.thread_time()
        res_sim = simulate(robot, robot.home, X_goal, mode="spherical", max_time=5.0)
        sims.append(time.perf_counter() - t0)
        sims_cpu.append(time.thread_time() - c0)
    t_sim, t_sim_cpu = statistics.median(sims), statistics.median(sims_cpu)
    exe = shutil.which("rcmarm") or str(Path(sys.executable).with_name("rcmarm"))
    subprocess.run([exe, "fk"], capture_output=True, check=True)  # warm the OS caches
    t_start = median_wall(lambda: subprocess.run([exe, "fk"], capture_output=True, check=True),
                          5 if quick else 9)

    # ---- print the main table
    def g(d, k):
        return d.get(k)

    print("\nArm V1.0: 11 actuated / 13 URDF joints, 16 frames. Medians of interleaved blocks; "
          "ratio = other / rcmarm (time) or rcmarm / other (throughput).")
    rows = [
        ["EEF FK, 4×4 (per call)", fmt_t(g(res_fk, "rcmarm")), fmt_t(g(res_fk, "pin")),
         fmt_t(g(res_fk, "rtb")), ratio(g(res_fk, "pin"), res_fk["rcmarm"]),
         ratio(g(res_fk, "rtb"), res_fk["rcmarm"])],
        ["6×11 coupled Jacobian", fmt_t(res_j["rcmarm"]), fmt_t(g(res_j, "pin")),
         fmt_t(g(res_j, "rtb")), ratio(g(res_j, "pin"), res_j["rcmarm"]),
         ratio(g(res_j, "rtb"), res_j["rcmarm"])],
        ["resolved-rates step", fmt_t(res_step["rcmarm"]), fmt_t(g(res_step, "pin")),
         fmt_t(g(res_step, "rtb")), ratio(g(res_step, "pin"), res_step["rcmarm"]),
         ratio(g(res_step, "rtb"), res_step["rcmarm"])],
        ["task-priority step (default stack)", fmt_t(res_tp["tp"]["rcmarm"]),
         fmt_t(g(res_tp["tp"], "pin")), "n/a", ratio(g(res_tp["tp"], "pin"),
                                                      res_tp["tp"]["rcmarm"]), ""],
        ["  a joint at its limit: saturated", fmt_t(res_tp["tp_lim"]["rcmarm"]),
         fmt_t(g(res_tp["tp_lim"], "pin")), "n/a", ratio(g(res_tp["tp_lim"], "pin"),
                                                          res_tp["tp_lim"]["rcmarm"]), ""],
        [f"batched FK ({default_threads()} threads; others: loop)", fmt_r(fk_rate["rcmarm"]),
         fmt_r(g(fk_rate, "pin")), fmt_r(g(fk_rate, "rtb")),
         ratio(fk_rate["rcmarm"], g(fk_rate, "pin")), ratio(fk_rate["rcmarm"], g(fk_rate, "rtb"))],
        [f"batched Jacobian ({default_threads()} threads)", fmt_r(j_rate["rcmarm"]),
         fmt_r(g(j_rate, "pin")), fmt_r(g(j_rate, "rtb")),
         ratio(j_rate["rcmarm"], g(j_rate, "pin")), ratio(j_rate["rcmarm"], g(j_rate, "rtb"))],
    ]
    table("per call from Python", ["", "rcmarm", "Pinocchio", "RTB", "Pin/rcmarm",
                                   "RTB/rcmarm"], rows)
    print(f"\n  the step: rcmarm's fused DLS step (spherical mode, limits, insertion depth) vs "
          f"FK + J + numpy pinv + velocity scaling + integration on Pinocchio / RTB; rcmarm's "
          f"numpy reference step: {fmt_t(t_ref_step)}")
    print(f"  the task-priority step: rcmarm's compiled TaskPriority() step (rcm > pose > "
          f"limit_avoidance, joint limits, sns) vs the same stack in numpy on Pinocchio's FK and "
          f"Jacobians with rcmarm's sns solver; rcmarm's numpy reference step: "
          f"{fmt_t(res_tp['tp']['ref'])} ({tp_info['tp'][0]}, task scales "
          f"{', '.join(tp_info['tp'][1])}), {fmt_t(res_tp['tp_lim']['ref'])} with the instrument "
          f"roll at its upper limit ({tp_info['tp_lim'][0]}, task scales "
          f"{', '.join(tp_info['tp_lim'][1])})")
    print(f"  one thread: batched FK {fmt_r(fk_rate['rcmarm1'])}, batched Jacobian "
          f"{fmt_r(j_rate['rcmarm1'])}")
    print(f"  simulate(): 5 s reach at 1 kHz, spherical mode ({res_sim.steps} steps, "
          f"{res_sim.status}): {fmt_t(t_sim_cpu)} of compute (CPU time of the thread; wall "
          f"{fmt_t(t_sim)}, min {fmt_t(min(sims))})")
    print(f"  `rcmarm fk` start-up (warm, whole process): {fmt_t(t_start)}")
    print(f"  fk_reduce over {n_big:.0e} random configurations (max distance of the tip from the "
          f"RCM point: {d_max:.4f} m): {t_big:.2f} s = {n_big / t_big / 1e6:.1f} M/s, peak RSS "
          f"{peak:.0f} MB")

    # ---- scaling with N
    rows = []
    Ns = [10**3, 10**4, 10**5, 10**6] + ([] if quick else [10**7])
    Qbig = rng.uniform(robot.lower, robot.upper, (Ns[-1], robot.n))
    for N in Ns:
        Qn = Qbig[:N]
        outn = np.empty((N, 4, 4))
        r_fk = N / median_wall(lambda Qn=Qn, outn=outn: robot.fk_batch(Qn, EEF, out=outn),
                               3 if N >= 10**6 else 7) / 1e6
        if N <= 10**6:
            outj = np.empty((N, 6, robot.n))
            r_j = N / median_wall(lambda Qn=Qn, outj=outj: robot.jacobian_batch(Qn, EEF, out=outj),
                                  3 if N >= 10**6 else 7) / 1e6
        else:  # 1e7 Jacobians are 5.3 GB: consumed a chunk at a time
            r_j = N / median_wall(lambda Qn=Qn: [None for _ in jacobian_chunks(robot, Qn, EEF)],
                                  3) / 1e6
        rows.append([f"{N:.0e}", fmt_r(r_fk), fmt_r(r_j)])
    del Qbig
    table(f"rcmarm batches against N ({default_threads()} threads)", ["N", "FK", "Jacobian"], rows)

    # ---- scaling with chain length
    rows = []
    for n in (6, 12, 24, 36, 48, 60):
        xml = random_chain(n, seed=n)
        rc = Robot(parse_urdf_string(xml))
        qn = np.random.default_rng(n).uniform(-1, 1, n)
        f = f"L{n}"
        cns = dict(rc=rc, q=qn, fi=rc.frame_id(f))
        cands = {"rcmarm": ("rc.pose(q, fi)", cns), "rcmarm J": ("rc.jacobian(q, fi)", cns)}
        if pin:
            pc = PinArm(xml, rc, f)
            cns.update(pc=pc, qp=pc.q_pin(qn))
            assert np.abs(pc.pose(cns["qp"]) - rc.pose(qn, f)).max() < AGREE_TOL
            cands.update({"pin": ("pc.pose(qp)", cns), "pin J": ("pc.jacobian(qp)", cns)})
        rtb_ok = False
        if rtb:
            (tmp / f"chain{n}.urdf").write_text(xml)
            rr = RtbArm(str(tmp / f"chain{n}.urdf"), rc, f)
            cns.update(rr=rr, qr=rr.q_rtb(qn))
            rtb_ok = np.abs(rr.pose(cns["qr"]) - rc.pose(qn, f)).max() < AGREE_TOL
            if rtb_ok:
                cands.update({"rtb": ("rr.pose(qr)", cns), "rtb J": ("rr.jacobian(qr)", cns)})
        res = Bench(rounds=5 if quick else 11).run(cands)
        Qn = np.random.default_rng(n).uniform(-1, 1, (n_fast // 4, n))
        outn = np.empty((len(Qn), 4, 4))
        r_b = len(Qn) / median_wall(lambda Qn=Qn, outn=outn, rc=rc, f=f:
                                    rc.fk_batch(Qn, f, out=outn), 3) / 1e6
        rows.append([n, fmt_t(res["rcmarm"]), fmt_t(res["rcmarm J"]), fmt_r(r_b),
                     fmt_t(res.get("pin")), fmt_t(res.get("pin J")),
                     fmt_t(res.get("rtb")) if rtb_ok else "n/a",
                     fmt_t(res.get("rtb J")) if rtb_ok else "n/a"])
    table("random URDF chains (coordinate axes, random origins; 25 % prismatic), per call",
          ["joints", "rcmarm FK", "rcmarm J", "rcmarm batch FK", "Pin FK", "Pin J", "RTB FK",
           "RTB J"], rows)
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


def _peak_rss_mb() -> float:
    try:
        for line in open(f"/proc/{os.getpid()}/status"):
            if line.startswith("VmHWM"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


if __name__ == "__main__":
    sys.exit(main())
