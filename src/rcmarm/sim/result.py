"""A simulation run as data: :class:`SimResult` (its time series and figures), the recorder
that fills it step by step (:class:`RunRecorder`, what :func:`rcmarm.sim.simulate` logs into)
and :func:`load_result`, a saved run read back as one. The files are :mod:`rcmarm.sim.log`'s
(below: it writes and reads run folders, and knows no SimResult)."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ControlError, RcmarmError
from ..kinematics.fast import compiled_model
from ..kinematics.se3 import pose_error
from ..model.arm import line_distances
from .log import export_log, load_run, save_run

if TYPE_CHECKING:
    from ..control.controller import Controller
    from ..robot import Robot

__all__ = ["SimResult", "RunRecorder", "plant_summary", "load_result"]

# Rows of the log allocated at first, and the growth factor when they are used up: the arrays
# grow in place (ndarray.resize: realloc), so the log never holds more than 1.25x its rows.
_LOG_ROWS0 = 4096
_LOG_GROWTH = 1.25


@dataclass(repr=False)
class SimResult:
    """Time series of a simulation (N samples: the initial state and one per step).

    Arrays: ``t`` (N,) [s]; ``q``, ``qd`` (N, n); ``eef`` (N, 4, 4) end-effector poses and
    ``frame_pose`` (N, 4, 4) poses of the driven frame (the RCM frame in the Cartesian
    modes); ``target`` (N, 4, 4) the target in force; ``position_error`` [m] and
    ``orientation_error`` [rad] (N,) of the driven frame; ``twist`` (N, m) commanded;
    ``sigma_min`` (N,); ``rcm`` (N, 3) RCM point [m] (the ``rcm_frame`` origin);
    ``incision_distance`` (N,) [m] distance of the instrument line (the instrument-roll axis)
    from the incision point, the RCM point at the start; ``waypoint`` (N,) index of the target;
    ``task_errors`` per task of a task-priority controller, its residual ``|J_k q̇ − t_k|``
    (N,) (empty for resolved rates).
    Row k > 0 holds the state after step k; the commanded values of step k sit in row k − 1
    (the last row repeats them). With ``log_every = s > 1`` only every s-th step is a row
    (plus the steps that reach a waypoint, and the last one): ``t`` tells which, and
    ``steps`` is still the number of control steps run. ``step_count``: that number (None:
    ``len(t) − 1``); ``log_every``: the decimation of the run.
    """

    robot_name: str
    mode: str
    joint_names: tuple[str, ...]
    params: dict[str, float]
    status: str
    reason: str
    t: NDArray[np.float64]
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    eef: NDArray[np.float64]
    frame_pose: NDArray[np.float64]
    target: NDArray[np.float64]
    position_error: NDArray[np.float64]
    orientation_error: NDArray[np.float64]
    twist: NDArray[np.float64]
    sigma_min: NDArray[np.float64]
    rcm: NDArray[np.float64]
    waypoint: NDArray[np.intp]
    step_status: tuple[str, ...] = field(default=())
    target_kind: str = "pose"
    task_errors: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    step_count: int | None = None
    log_every: int = 1
    incision_distance: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    #: the plant that ran (``kinematic``, or a Plant's name) and, for any but the plain
    #: kinematic plant, its series per logged row: ``q_des`` (N, n) the set-point in force at
    #: row k (commanded; ``q`` is measured), ``q_true`` (N, n) the true q when the measurement was
    #: noisy or late with ``true_position_error`` (N,) [m] the driven frame's error there,
    #: and the plant's own (:meth:`MujocoPlant.extras`: ``port_force`` [N],
    #: ``shaft_distance`` [m], ``coupling_error``).
    plant: str = "kinematic"
    plant_series: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    recipe: dict | None = field(default=None, repr=False)

    # ---------------------------------------------------------------- files
    def save(self, out_dir: str | os.PathLike) -> dict:
        """Write the run folder ``out_dir`` as a unit (``log.csv``, ``run.npz``,
        ``summary.json`` with the recipe; :func:`rcmarm.sim.log.save_run`). Returns the
        summary."""
        return save_run(self, out_dir)

    @classmethod
    def load(cls, run_dir: str | os.PathLike) -> SimResult:
        """Read a run folder written by :meth:`save` (or ``rcmarm simulate``)
        (:func:`rcmarm.sim.log.load_result`)."""
        return load_result(run_dir)

    def export(self, path: str | os.PathLike, fmt: str | None = None,
               joint_types: Sequence[str] | None = None) -> Path:
        """Write the log as CSV, npz, Parquet or MATLAB ``.mat`` (by the suffix, or ``fmt``;
        with units; :func:`rcmarm.sim.log.export_log`)."""
        return export_log(self, path, fmt, joint_types)

    # ---------------------------------------------------------------- display
    def __repr__(self) -> str:
        return (f"SimResult({self.robot_name!r}, mode={self.mode!r}, status={self.status!r}, "
                f"steps={self.steps}, rows={len(self.t)}, time={float(self.t[-1]):.4g} s, "
                f"position_error={self.final_position_error:.3g} m, "
                f"orientation_error={self.final_orientation_error:.3g} rad, "
                f"rcm_drift={self.rcm_drift:.3g} m)")

    def _repr_html_(self) -> str:
        from ..control.controller import _html_table

        return _html_table("SimResult", [
            ("robot", self.robot_name), ("mode", self.mode), ("status", self.status),
            ("reason", self.reason), ("steps", f"{self.steps} ({len(self.t)} rows)"),
            ("time", f"{float(self.t[-1]):.6g} s"),
            ("final position error", f"{self.final_position_error:.4g} m"),
            ("final orientation error", f"{self.final_orientation_error:.4g} rad"),
            ("RCM drift", f"{self.rcm_drift:.4g} m"),
            ("min σ_min", f"{float(np.min(self.sigma_min)):.4g}")])

    @property
    def steps(self) -> int:
        """Control steps run (``len(t) − 1`` when every step is logged)."""
        return len(self.t) - 1 if self.step_count is None else self.step_count

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def final_position_error(self) -> float:
        return float(self.position_error[-1])

    @property
    def final_orientation_error(self) -> float:
        return float(self.orientation_error[-1])

    @property
    def rcm_drift(self) -> float:
        """Largest distance [m] of the instrument line from the incision point (the RCM point
        at the start): what the tissue at the port sees. A run loaded from an older log
        without it: the largest motion of the RCM point."""
        if self.incision_distance.size:
            return float(self.incision_distance.max())
        return float(np.linalg.norm(self.rcm - self.rcm[0], axis=1).max())

    @property
    def rcm_frame_drift(self) -> float:
        """Largest distance [m] of the RCM point from its start."""
        return float(np.linalg.norm(self.rcm - self.rcm[0], axis=1).max())

    def summary(self) -> dict:
        """JSON-ready summary (the CLI's ``--json`` object, without the log path)."""
        out = {
            "status": self.status,
            "reason": self.reason,
            "converged": self.converged,
            "mode": self.mode,
            "robot": self.robot_name,
            "target_kind": self.target_kind,
            "steps": self.steps,
            "log_every": self.log_every,
            "time": float(self.t[-1]),
            "final_position_error": self.final_position_error,
            "final_orientation_error": self.final_orientation_error,
            "max_rcm_drift": self.rcm_drift,
            "min_sigma": float(np.min(self.sigma_min)),
            "q_final": [float(v) for v in self.q[-1]],
            "joint_names": list(self.joint_names),
            "params": {k: self.params.get(k) for k in ("dt", "v_max", "w_max", "p_eps",
                                                       "theta_eps", "n_t", "n_r")},
        }
        if self.task_errors:
            out["max_task_residual"] = {k: float(np.max(v)) for k, v in
                                        self.task_errors.items()}
        if self.plant_series:
            out.update(plant_summary(self))
        if self.target_kind == "trajectory":
            out["max_tracking_position_error"] = float(np.max(self.position_error))
            out["rms_tracking_position_error"] = float(np.sqrt(np.mean(
                self.position_error ** 2)))
            out["max_tracking_orientation_error"] = float(np.max(self.orientation_error))
        return out


def plant_summary(r: SimResult) -> dict:
    """The plant figures of a run (``plant_series``): ``max_tracking_error`` (largest
    |q_des − q| over the joints and rows, rad or m; against the true q when measured with
    noise or latency; then also ``final_true_position_error`` [m], the driven frame's error at
    the true q), ``max_port_force`` [N], ``max_shaft_distance`` [m] (the RCM drift at
    the shaft line measured in the plant), ``max_coupling_error``."""
    ps = r.plant_series
    out: dict[str, float | str] = {"plant": r.plant}
    if "q_des" in ps:
        q = ps.get("q_true", r.q)
        out["max_tracking_error"] = float(np.max(np.abs(ps["q_des"] - q)))
    if "true_position_error" in ps:
        out["final_true_position_error"] = float(ps["true_position_error"][-1])
    for key, name in (("port_force", "max_port_force"), ("shaft_distance",
                      "max_shaft_distance"), ("coupling_error", "max_coupling_error")):
        if key in ps and ps[key].size:
            out[name] = float(np.max(ps[key]))
    return out


def load_result(run_dir: str | os.PathLike) -> SimResult:
    """A saved run as a :class:`SimResult` (what :meth:`SimResult.load` returns): the figures,
    the viewer's replay and :func:`rcmarm.sim.recipe.rerun` read runs through it."""
    d = Path(run_dir)
    summary, a = load_run(d)
    n = len(a["t"])
    if n == 0:
        raise RcmarmError(f"{d}: the run has no samples")
    names = summary.get("joint_names")
    try:
        joint_names = tuple(str(x) for x in names) if isinstance(names, list) else \
            tuple(f"q{i}" for i in range(a["q"].shape[1]))
        params = summary.get("params_all") or summary.get("params") or {}
        status_arr = a.get("step_status")
        step_status = (tuple(str(x) for x in status_arr.tolist()) if status_arr is not None
                       else ("",) * n)
        tasks = {k[5:]: np.asarray(v, dtype=float) for k, v in a.items()
                 if k.startswith("task_")}
        plant_series = {k[6:]: np.asarray(v, dtype=float) for k, v in a.items()
                        if k.startswith("plant_")}
        zeros = np.zeros(n)
        res = SimResult(
            robot_name=str(summary.get("robot", "")), mode=str(summary.get("mode", "")),
            joint_names=joint_names, params={k: float(v) for k, v in params.items()},
            status=str(summary.get("status", "")), reason=str(summary.get("reason", "")),
            t=np.asarray(a["t"], dtype=float), q=np.asarray(a["q"], dtype=float),
            qd=np.asarray(a.get("qd", np.zeros_like(a["q"])), dtype=float),
            eef=np.asarray(a["eef"], dtype=float),
            frame_pose=np.asarray(a.get("frame_pose", a["eef"]), dtype=float),
            target=np.asarray(a["target"], dtype=float),
            position_error=np.asarray(a.get("position_error", zeros), dtype=float),
            orientation_error=np.asarray(a.get("orientation_error", zeros), dtype=float),
            twist=np.asarray(a.get("twist", np.zeros((n, 6))), dtype=float),
            sigma_min=np.asarray(a.get("sigma_min", zeros), dtype=float),
            rcm=np.asarray(a["rcm"], dtype=float),
            waypoint=np.asarray(a.get("waypoint", np.zeros(n, dtype=np.intp)),
                                dtype=np.intp),
            step_status=step_status, target_kind=str(summary.get("target_kind", "pose")),
            task_errors=tasks, step_count=int(summary.get("steps", n - 1)),
            log_every=int(summary.get("log_every", 1)),
            incision_distance=np.asarray(a.get("incision_distance", np.zeros(0)),
                                         dtype=float),
            recipe=summary.get("recipe"), plant=str(summary.get("plant", "kinematic")),
            plant_series=plant_series)
    except (TypeError, ValueError, AttributeError) as e:
        raise RcmarmError(f"{d}: malformed run: {e}") from None
    if res.q.ndim != 2 or res.eef.shape != (n, 4, 4) or res.target.shape != (n, 4, 4) \
            or res.rcm.shape != (n, 3) or len(res.step_status) != n:
        raise RcmarmError(f"{d / 'run.npz'}: arrays of the wrong shape for {n} samples")
    return res


class RunRecorder:
    """The recorder of a run: its logged rows, in arrays allocated once and grown in place,
    and the :class:`SimResult` they make (:meth:`result`).

    A row costs 8 (t) + 2·8n (q, q̇) + 8m (twist) + 4·8 (errors, σ_min, waypoint) + 1
    (status) bytes, 128 more for a trajectory's target, 8 per task residual: 0.3 KB for the
    bundled arm; the poses (end effector, driven frame, RCM point: 280 bytes) are computed
    from q when the run ends (batch FK), the target of a pose run from the waypoint index.
    The arrays start at ``_LOG_ROWS0`` rows and grow by ``_LOG_GROWTH`` with
    ``ndarray.resize`` (realloc: no second copy of the log) up to ``rows_max``.
    """

    def __init__(self, n: int, rows_max: int, traj: bool):
        c = self.cap = max(1, min(rows_max, _LOG_ROWS0))
        self.rows_max = max(1, rows_max)
        self.i = 0
        self.t = np.empty(c)
        self.q = np.empty((c, n))
        self.qd = np.empty((c, n))
        self.twist: NDArray[np.float64] | None = None  # (c, m) at the first step
        self.perr, self.oerr, self.smin = np.empty(c), np.empty(c), np.empty(c)
        self.wp = np.empty(c, dtype=np.intp)
        self.code = np.empty(c, dtype=np.uint8)
        self.target = np.empty((c, 4, 4)) if traj else None
        self.tasks: dict[str, NDArray[np.float64]] = {}
        self.names: list[str] = []  # step statuses by code
        self.codes: dict[str, int] = {}

    def _arrays(self) -> list[NDArray]:
        out: list[NDArray] = [self.t, self.q, self.qd, self.perr, self.oerr, self.smin,
                              self.wp, self.code, *self.tasks.values()]
        return out + [a for a in (self.twist, self.target) if a is not None]

    def _resize(self, rows: int) -> None:
        for a in self._arrays():  # in place: no views of these arrays exist
            a.resize((rows, *a.shape[1:]), refcheck=False)
        self.cap = rows

    def _row(self) -> int:
        i = self.i
        if i == self.cap:
            if self.cap >= self.rows_max:  # cannot happen: rows_max bounds the logged steps
                raise RcmarmError("simulation log overflow")
            self._resize(min(self.rows_max, max(self.cap + 1,
                                                int(self.cap * _LOG_GROWTH))))
        self.i = i + 1
        return i

    def _code(self, status: str) -> int:
        c = self.codes.get(status)
        if c is None:
            if len(self.names) == 255:
                raise ControlError("more than 255 distinct step statuses")
            c = self.codes[status] = len(self.names)
            self.names.append(status)
        return c

    def add(self, t: float, q, st, wp: int, X_ref) -> None:
        i = self._row()
        self.t[i] = t
        self.q[i] = q
        self.qd[i] = st.qd
        if self.twist is None:
            self.twist = np.zeros((self.cap, len(st.twist)))
        self.twist[i] = st.twist
        self.perr[i] = st.position_error
        self.oerr[i] = st.orientation_error
        self.smin[i] = st.sigma_min
        self.wp[i] = wp
        self.code[i] = self._code(st.status)
        if self.target is not None:
            self.target[i] = X_ref
        for rep in st.tasks:  # per-task residuals of a task-priority controller
            a = self.tasks.get(rep.name)
            if a is None:
                a = self.tasks[rep.name] = np.zeros(self.cap)
            a[i] = rep.residual

    def add_refused(self, q, X_ref) -> None:
        """The one row of a refused run: the state, no command (errors filled in later)."""
        i = self._row()
        self.t[i] = 0.0
        self.q[i] = q
        self.qd[i] = 0.0
        self.perr[i] = self.oerr[i] = self.smin[i] = math.nan
        self.wp[i] = 0
        self.code[i] = self._code("refused")
        if self.target is not None:
            self.target[i] = X_ref

    def result(self, robot: Robot, ctrl: Controller, frame: int, poses, status: str,
               reason: str, kind: str, step_count: int, every: int) -> SimResult:
        N = self.i
        if self.twist is None:
            self.twist = np.zeros((self.cap, 6))
        self._resize(N)  # trimmed in place
        if N > 1:  # the last row's command did not run: show the state, zero rates
            self.qd[-1] = 0.0
        arm = robot.arm
        assert arm is not None  # simulate refuses a robot without one
        model = compiled_model(robot)
        eef, frame_pose = np.empty((N, 4, 4)), np.empty((N, 4, 4))
        model.fk_rows(self.q, (arm.eef_frame,), eef)
        if frame == arm.eef_frame:
            frame_pose[:] = eef
        else:
            model.fk_rows(self.q, (frame,), frame_pose)
        rcm, incision = np.empty((N, 3)), np.empty(N)
        buf = np.empty((min(N, 1024), 2, 4, 4))
        for a in range(0, N, len(buf)):  # the RCM point and the instrument line, 1024 rows a time
            b = min(N, a + len(buf))
            model.fk_rows(self.q[a:b], (arm.rcm_frame, arm.instrument_frame), buf[:b - a])
            rcm[a:b] = buf[:b - a, 0, :3, 3]
            if a == 0:
                p0 = rcm[0].copy()  # the incision point: the RCM point at the start
            X_i = buf[:b - a, 1]
            incision[a:b] = line_distances(p0, X_i[:, :3, 3], X_i[:, :3, :3] @ arm.instrument_axis)
        del buf
        if self.target is None:
            target = np.asarray(poses, dtype=float)[self.wp]
        else:
            target = self.target
        if status == "refused":  # the error to the target; nothing was commanded
            e = pose_error(target[0], frame_pose[0])
            self.perr[0], self.oerr[0] = np.linalg.norm(e[:3]), np.linalg.norm(e[3:])
            self.smin[0] = 0.0
        names = self.names
        step_status = tuple(names[c] for c in self.code.tolist())
        return SimResult(
            robot_name=robot.name, mode=ctrl.name, joint_names=robot.actuated_joint_names,
            params=ctrl.params.as_dict(), status=status, reason=reason, t=self.t, q=self.q,
            qd=self.qd, eef=eef, frame_pose=frame_pose, target=target,
            position_error=self.perr, orientation_error=self.oerr, twist=self.twist,
            sigma_min=self.smin, rcm=rcm, waypoint=self.wp, step_status=step_status,
            incision_distance=incision,
            target_kind=kind, task_errors=self.tasks, step_count=step_count,
            log_every=every)
