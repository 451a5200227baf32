"""A simulation run, :class:`SimResult`, and its files: writing and reading a folder of
``log.csv`` (one row per logged step), ``run.npz`` (the arrays) and ``summary.json`` (the
outcome and the run's recipe), written as a unit and read back as a :class:`SimResult`.

A run folder is replaced as a whole (:func:`run_folder`): the files are written into a new
hidden folder beside it, which then takes the run folder's place by rename, so an interrupted
or concurrent run never leaves a folder that mixes two runs, nor stale plots of an earlier one.
Every file is streamed (the log's text is never whole in memory). A reader checks the sizes
the archive declares before it decompresses anything (no decompression bombs).
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import zipfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import RcmarmError
from ..outdir import atomic_file, atomic_write, set_default_mode
from .spec import versions

__all__ = ["SimResult", "MAX_STEPS", "plant_summary", "atomic_file", "atomic_write",
           "set_default_mode", "save_run", "load_run", "load_result", "log_columns", "log_table",
           "run_folder", "write_run", "export_log", "log_units", "mat_names", "MAT_NAME_MAX",
           "EXPORT_FORMATS", "MAX_RUN_BYTES",
           "MAX_SUMMARY_BYTES"]

#: The largest run a reader loads: the arrays' sizes as the archive declares them (checked
#: before anything is decompressed). A run of :data:`~rcmarm.sim.simulate.MAX_LOG_ROWS` rows
#: of the bundled arm is below 3 GB.
MAX_RUN_BYTES = 4 << 30
#: The largest ``summary.json`` a reader parses.
MAX_SUMMARY_BYTES = 16 << 20

_RUN_FILES = ("summary.json", "run.npz", "log.csv")

#: The most control steps one run may take (``max_time / dt``): 1e8 steps are 28 h at 1 kHz,
#: minutes of computing at a few µs per step and, every step logged, tens of GB of log (use
#: ``log_every``). A longer run is refused before it starts (ControlError).
MAX_STEPS = 100_000_000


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
    #: the plant that ran (``kinematic``: the inline integrator, or a Plant's name) and, for a
    #: Plant, its series per logged row: ``q_des`` (N, n) the set-point in force at row k
    #: (commanded; ``q`` is measured), ``q_true`` (N, n) the true q when the measurement was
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


# ---------------------------------------------------------------- the run folder as a unit
@contextmanager
def run_folder(out_dir: str | os.PathLike, kind: str = "run") -> Iterator[Path]:
    """Write a run folder as a unit: the block writes its files into the folder it is given
    (a new hidden stage beside ``out_dir``, its ``rcmarm.json`` marker written first); when
    the block ends, that folder replaces ``out_dir`` whole (an earlier run there is removed,
    stale plots with it); if the block raises (an error, Ctrl-C, SIGTERM under the CLI), the
    new folder is removed and ``out_dir`` is left as it was. ``out_dir`` must be absent,
    empty or a folder of the same kind (its marker): any other folder, a workspace study's,
    or one rcmarm did not write, is not replaced (:class:`~rcmarm.OutputFolderError`,
    checked before the block runs and again under the lock of the swap). Stale stages of
    killed writers beside it are removed (:func:`rcmarm.outdir.clean_stale`)."""
    from ..outdir import check_folder, stage, swap_in

    out = Path(os.path.abspath(out_dir))
    check_folder(out, kind)
    st = None
    try:  # the stage is made inside: a signal right after it leaves no stage behind
        st = stage(out, kind)
        yield st.path
        swap_in(st, out, kind)
    except BaseException:
        if st is not None:
            st.close()
            shutil.rmtree(st.path, ignore_errors=True)
        raise


def log_columns(result: SimResult) -> list[str]:
    """CSV columns: ``t``, one per actuated joint (named after it), their rates ``qd_<joint>``,
    end-effector position, errors, commanded twist, σ_min, RCM point, the residual of each
    task of a task-priority controller ``task_<name>``, waypoint, status."""
    names = list(result.joint_names)
    m = result.twist.shape[1]
    tw = ["v_x", "v_y", "v_z", "w_x", "w_y", "w_z"] if m == 6 else [f"t_{i}" for i in range(m)]
    return (["t", *names, *[f"qd_{n}" for n in names], "eef_x", "eef_y", "eef_z",
             "position_error", "orientation_error", *tw, "sigma_min", "rcm_x", "rcm_y", "rcm_z",
             "incision_distance", *[f"task_{k}" for k in result.task_errors], "waypoint",
             "step_status"])


#: Rows of the CSV formatted at a time (the log is streamed: its text is never whole in memory).
_CSV_CHUNK = 2048


def _write_csv(result: SimResult, f: IO[str]) -> None:
    w = csv.writer(f, lineterminator="\n")
    w.writerow(log_columns(result))
    r = result
    tasks = list(r.task_errors.values())
    for a in range(0, len(r.t), _CSV_CHUNK):
        b = a + _CSV_CHUNK
        num = np.column_stack([r.t[a:b], r.q[a:b], r.qd[a:b], r.eef[a:b, :3, 3],
                               r.position_error[a:b], r.orientation_error[a:b],
                               r.twist[a:b], r.sigma_min[a:b], r.rcm[a:b],
                               _incision(r)[a:b], *[v[a:b] for v in tasks]])
        wp, status = r.waypoint[a:b].tolist(), r.step_status[a:b]
        if len(status) != len(num):
            raise RcmarmError(f"run log: {len(r.step_status)} step statuses for "
                              f"{len(r.t)} rows")
        w.writerows([*map(repr, row), wp[i], status[i]] for i, row in enumerate(num.tolist()))


def _incision(r: SimResult) -> NDArray[np.float64]:
    """The run's incision distance (N,); for a result built without one, the motion of the RCM
    point (what rcm_drift reports for it)."""
    if r.incision_distance.size == len(r.t):
        return r.incision_distance
    return np.linalg.norm(r.rcm - r.rcm[0], axis=1)


def _model_relative(recipe: dict | None, run_dir: Path) -> str | None:
    """The path of the recipe's model relative to the run folder (the summary's
    ``model_relative``), so that a project moved as a whole reruns; None for a bundled model
    or none."""
    if not isinstance(recipe, dict) or not isinstance(recipe.get("model"), dict):
        return None
    path = recipe["model"].get("model")
    if not isinstance(path, str) or not os.path.isabs(path):
        return None
    try:
        return os.path.relpath(path, run_dir)
    except ValueError:  # another drive
        return None


def _summary(result: SimResult, log_path: Path) -> dict:
    extra: dict[str, Any] = {"rows": len(result.t), "log": str(log_path)}
    extra["params_all"] = dict(result.params)
    extra["recipe"] = result.recipe
    rel = _model_relative(result.recipe, log_path.parent)
    if rel is not None:
        extra["model_relative"] = rel
    if result.recipe is None:
        extra["versions"] = versions()
    return {**result.summary(), **extra}


def _arrays(result: SimResult) -> dict[str, Any]:
    """The arrays of ``run.npz``: every per-row array of the result."""
    tasks = {f"task_{k}": v for k, v in result.task_errors.items()}
    tasks.update({f"plant_{k}": v for k, v in result.plant_series.items()})
    return dict(t=result.t, q=result.q, qd=result.qd, eef=result.eef,
                frame_pose=result.frame_pose, target=result.target,
                position_error=result.position_error,
                orientation_error=result.orientation_error, twist=result.twist,
                sigma_min=result.sigma_min, rcm=result.rcm,
                incision_distance=result.incision_distance, waypoint=result.waypoint,
                step_status=np.asarray(result.step_status, dtype=np.str_), **tasks)


def write_run(result: SimResult, d: str | os.PathLike,
              final_dir: str | os.PathLike | None = None) -> dict:
    """Write ``log.csv``, ``run.npz`` and ``summary.json`` into the folder ``d`` (which
    exists; use :func:`run_folder` for a folder written as a unit). ``final_dir``: where the
    folder will be (the summary's ``log`` path). Returns the summary."""
    d = Path(d)
    log = d / "log.csv"
    with atomic_file(log, "w") as f:
        _write_csv(result, f)
    with atomic_file(d / "run.npz", "wb") as f:
        np.savez_compressed(f, **_arrays(result))
    final = Path(os.path.abspath(final_dir if final_dir is not None else d))
    summary = _summary(result, final / "log.csv")
    atomic_write(d / "summary.json", json.dumps(summary, indent=2))
    return summary


def save_run(result: SimResult, out_dir: str | os.PathLike) -> dict:
    """Write the run folder ``out_dir`` as a unit (:func:`run_folder`): ``log.csv``,
    ``summary.json`` (with the run's recipe) and ``run.npz`` with the full arrays. Returns
    the summary, with ``log`` the CSV path."""
    with run_folder(out_dir) as stage:
        return write_run(result, stage, out_dir)


# ---------------------------------------------------------------- reading
def _npz_headers(path: Path | IO[bytes], where: str | os.PathLike | None = None
                 ) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """The shape and dtype of each array of an ``.npz`` (a path, or a file open on it), read
    from the archive's directory and each array's header only, after checking that it is a
    regular file, that the sizes the archive declares add up (an array's declared size is its
    header plus its data; the reader never reads past it) and are not a decompression bomb
    (:func:`rcmarm.arm_io.check_zip`)."""
    from ..arm_io import check_zip, open_regular

    out = {}
    if isinstance(path, (str, os.PathLike)):
        with open_regular(path, "arrays", MAX_RUN_BYTES) as f:
            return _npz_headers(f, path)
    path_name = str(where) if where is not None else "archive"
    check_zip(path, path_name, MAX_RUN_BYTES)
    with zipfile.ZipFile(path) as z:
        total = 0
        for info in z.infolist():
            if not info.filename.endswith(".npy"):
                raise RcmarmError(f"{path_name}: unexpected member {info.filename!r}")
            with z.open(info) as f:
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
                else:
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
                header = f.tell()
            if dtype.hasobject:
                raise RcmarmError(f"{path_name}: array {info.filename[:-4]!r} holds Python "
                                  "objects (not a rcmarm run)")
            nbytes = math.prod(shape) * dtype.itemsize
            if info.file_size != header + nbytes:
                raise RcmarmError(f"{path_name}: array {info.filename[:-4]!r} declares "
                                  f"{info.file_size} bytes for a {shape} {dtype} array")
            total += nbytes
            if total > MAX_RUN_BYTES:
                raise RcmarmError(f"{path_name}: the arrays would take more than "
                                  f"{MAX_RUN_BYTES / 2**30:g} GiB (declared sizes; not "
                                  "loaded)")
            out[info.filename[:-4]] = (tuple(shape), dtype)
    return out


def _read_summary(d: Path) -> dict:
    from ..arm_io import read_bytes_limited

    p = d / "summary.json"
    if not os.path.lexists(p):
        raise RcmarmError(f"{d} is not a rcmarm run: summary.json missing")
    raw = read_bytes_limited(p, "run summary", MAX_SUMMARY_BYTES)
    try:
        summary = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise RcmarmError(f"{p}: malformed JSON: {e}") from None
    except RecursionError:
        raise RcmarmError(f"{p}: JSON nested too deeply") from None
    if not isinstance(summary, dict):
        raise RcmarmError(f"{p}: expected a JSON object")
    return summary


def load_run(run_dir: str | os.PathLike, arrays: bool = True
             ) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a saved run: its summary and its arrays (``arrays=False``: the summary only, and
    an empty dict). Raises RcmarmError naming what is missing or malformed.

    Before anything is decompressed, the sizes ``run.npz`` declares are checked: each array's
    against its header, every array's rows against ``t``'s, the rows against the steps the
    summary reports (a run logs at most one row per step), the total against
    :data:`MAX_RUN_BYTES`."""
    d = Path(run_dir)
    if not d.is_dir():
        raise RcmarmError(f"run folder not found: {d}")
    summary = _read_summary(d)
    if not arrays:
        return summary, {}
    from ..arm_io import open_regular

    npz = d / "run.npz"
    if not os.path.lexists(npz):
        raise RcmarmError(f"{d} is not a complete rcmarm run: run.npz missing")
    with open_regular(npz, "run arrays", MAX_RUN_BYTES) as fz:
        return summary, _load_npz(npz, fz, summary)


def _load_npz(npz: Path, fz: IO[bytes], summary: dict) -> dict[str, np.ndarray]:
    try:
        heads = _npz_headers(fz, npz)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise RcmarmError(f"{npz}: unreadable: {e}") from None
    for k in ("t", "q", "eef", "target", "rcm"):
        if k not in heads:
            raise RcmarmError(f"{npz}: array {k!r} missing")
    rows = heads["t"][0][0] if heads["t"][0] else -1
    steps = summary.get("steps")
    limit = min(steps, MAX_STEPS) if isinstance(steps, int) and steps >= 0 else MAX_STEPS
    if rows > limit + 1:
        raise RcmarmError(f"{npz}: {rows} rows for a run of {limit} steps (at most one row "
                          "per step): not loaded")
    bad = [k for k, (shape, _) in heads.items() if not shape or shape[0] != rows]
    if rows < 0 or bad:
        raise RcmarmError(f"{npz}: arrays {', '.join(bad) or 't'} do not have one row per "
                          f"sample of t ({rows})")
    try:
        fz.seek(0)
        with np.load(fz, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, MemoryError) as e:
        raise RcmarmError(f"{npz}: unreadable: {type(e).__name__}: {e}") from None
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


# ---------------------------------------------------------------- exports
#: The formats of :func:`export_log`, by file suffix.
EXPORT_FORMATS = {"csv": ".csv", "npz": ".npz", "parquet": ".parquet", "mat": ".mat"}


def log_table(result: SimResult) -> dict[str, NDArray]:
    """The log as columns (the CSV's, :func:`log_columns`): name -> array (N,); ``waypoint``
    integers, ``step_status`` strings."""
    r = result
    cols: dict[str, NDArray] = {"t": r.t}
    names = list(r.joint_names)
    for i, n in enumerate(names):
        cols[n] = r.q[:, i]
    for i, n in enumerate(names):
        cols[f"qd_{n}"] = r.qd[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"eef_{ax}"] = r.eef[:, i, 3]
    cols["position_error"] = r.position_error
    cols["orientation_error"] = r.orientation_error
    tw = log_columns(r)[len(cols):len(cols) + r.twist.shape[1]]
    for i, n in enumerate(tw):
        cols[n] = r.twist[:, i]
    cols["sigma_min"] = r.sigma_min
    for i, ax in enumerate("xyz"):
        cols[f"rcm_{ax}"] = r.rcm[:, i]
    cols["incision_distance"] = _incision(r)
    for k, v in r.task_errors.items():
        cols[f"task_{k}"] = v
    cols["waypoint"] = r.waypoint.astype(np.int64)
    cols["step_status"] = np.asarray(r.step_status, dtype=np.str_)
    return cols


def log_units(result: SimResult, joint_types: Sequence[str] | None = None) -> dict[str, str]:
    """The unit of each column of :func:`log_table` (SI): ``s``, ``m``, ``rad``, ``m/s``,
    ``rad/s``, ``1`` (a count or index), ``""`` (text). A joint's column is ``rad`` or ``m``
    by its type (``joint_types``, e.g. ``robot.joint_types``; without them ``rad|m``);
    ``sigma_min`` is ``1|m`` (a singular value of a Jacobian whose rows are m/rad and rad/rad:
    no one unit); a task's residual is in its task's units (``task``)."""
    names = list(result.joint_names)
    types: list[str | None] = list(joint_types) if joint_types is not None else []
    if len(types) != len(names):
        types = [None] * len(names)
    units: dict[str, str] = {"t": "s"}
    q_unit = ["m" if t == "prismatic" else "rad" if t is not None else "rad|m" for t in types]
    for n, u in zip(names, q_unit, strict=True):
        units[n] = u
    for n, u in zip(names, q_unit, strict=True):
        units[f"qd_{n}"] = f"{u}/s" if "|" not in u else "rad/s|m/s"
    for ax in "xyz":
        units[f"eef_{ax}"] = "m"
    units["position_error"] = "m"
    units["orientation_error"] = "rad"
    m = result.twist.shape[1]
    tw = log_columns(result)[len(units):len(units) + m]
    for i, n in enumerate(tw):
        units[n] = ("m/s" if i < 3 else "rad/s") if m == 6 else "task"
    units["sigma_min"] = "1|m"
    for ax in "xyz":
        units[f"rcm_{ax}"] = "m"
    units["incision_distance"] = "m"
    for k in result.task_errors:
        units[f"task_{k}"] = "task"
    units["waypoint"] = "1"
    units["step_status"] = ""
    return units


def _write_parquet(result: SimResult, path: Path,
                   joint_types: Sequence[str] | None = None) -> None:
    from .._optional import require

    with require("data", "the Parquet export"):
        import pyarrow as pa
        import pyarrow.parquet as pq
    cols = log_table(result)
    units = log_units(result, joint_types)
    arrays = [pa.array(v.tolist() if v.dtype.kind == "U" else v) for v in cols.values()]
    fields = [pa.field(k, a.type, metadata={"unit": units.get(k, "")})
              for k, a in zip(cols, arrays, strict=True)]
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    meta = {"rcmarm.summary": json.dumps(_summary(result, path)),
            "rcmarm.units": json.dumps(units)}
    table = table.replace_schema_metadata(meta)
    with atomic_file(path, "wb") as f:
        pq.write_table(table, f)


#: The longest MATLAB name written (MATLAB's namelengthmax).
MAT_NAME_MAX = 63


def mat_names(names: Sequence[str]) -> dict[str, str]:
    """MATLAB names for ``names``, unique and at most :data:`MAT_NAME_MAX` characters, by one
    rule: every character but a letter, digit or underscore becomes ``_``; a name that does
    not start with a letter gets ``c_`` in front; a name that is then longer than 63, or the
    same as an earlier one (``instrument-roll`` after ``instrument_roll``), is cut to 54
    characters and ends in ``_`` and the first 8 hex digits of the SHA-1 of the original
    name. Returns original -> MATLAB name, in order (the first of two that clash keeps the
    plain name)."""
    import hashlib

    out: dict[str, str] = {}
    used: set[str] = set()
    for k in names:
        name = "".join(c if (c.isascii() and c.isalnum()) or c == "_" else "_" for c in k)
        if not name[:1].isalpha():
            name = "c_" + name
        if len(name) > MAT_NAME_MAX or name in used:
            tag = hashlib.sha1(k.encode("utf-8", "surrogatepass")).hexdigest()[:8]
            name = f"{name[:MAT_NAME_MAX - 9]}_{tag}"
            i = 0
            while name in used:  # two originals with the same 8 hex digits: practically never
                i += 1
                name = f"{name[:MAT_NAME_MAX - 9 - len(str(i))]}{i}_{tag}"
        used.add(name)
        out[k] = name
    return out


def _write_mat(result: SimResult, path: Path, joint_types: Sequence[str] | None = None) -> None:
    from scipy.io import savemat

    cols = log_table(result)
    units = log_units(result, joint_types)
    names = mat_names(list(cols))
    log = {names[k]: (v.reshape(-1, 1) if v.dtype.kind != "U" else v.astype(object))
           for k, v in cols.items()}
    full_arrays = {k: v for k, v in _arrays(result).items() if k != "step_status"}
    run_names = mat_names(list(full_arrays))
    full = {run_names[k]: v for k, v in full_arrays.items()}
    table = np.empty((len(cols), 3), dtype=object)  # MATLAB name, column, unit
    for i, k in enumerate(cols):
        table[i] = (names[k], k, units.get(k, ""))
    run_table = np.empty((len(full_arrays), 2), dtype=object)
    for i, k in enumerate(full_arrays):
        run_table[i] = (run_names[k], k)
    data = {"log": log, "run": full,
            "log_columns": table, "run_arrays": run_table,
            "units": {names[k]: units.get(k, "") for k in cols},
            "joint_names": np.asarray(result.joint_names, dtype=object),
            "summary_json": json.dumps(_summary(result, path))}
    with atomic_file(path, "wb") as f:
        savemat(f, data, do_compression=True, oned_as="column", long_field_names=True)


def export_log(result: SimResult, path: str | os.PathLike, fmt: str | None = None,
               joint_types: Sequence[str] | None = None) -> Path:
    """Write the log in one format, whole or not at all, and return its path.

    Args:
        result: the run.
        path: the file; its suffix gives the format unless ``fmt`` does.
        fmt: ``csv`` (the columns of :func:`log_columns`), ``npz`` (every array, as in a run
            folder), ``parquet`` (the CSV's columns, typed, the summary as schema metadata
            ``rcmarm.summary``; needs pyarrow, the ``data`` extra) or ``mat`` (MATLAB 5: a
            struct ``log`` of column vectors named as the CSV's columns, a struct ``run`` of
            the full arrays (N×4×4 poses), ``joint_names`` and ``summary_json``; scipy.io).
        joint_types: the joints' URDF types (``robot.joint_types``): the joint columns' units
            (``rad`` or ``m``; without them ``rad|m``).

    Units (:func:`log_units`): Parquet carries each column's unit in its field metadata
    (``unit``) and all of them as JSON in the schema metadata ``rcmarm.units``; ``.mat``
    carries ``units`` (a struct: MATLAB name -> unit) and ``log_columns`` (a cell array of
    MATLAB name, column name, unit). ``.mat`` names follow :func:`mat_names` (unique, at most
    63 characters), ``run_arrays`` maps the ``run`` struct's names back.
    """
    p = Path(path)
    if fmt is None:
        by_suffix = {v: k for k, v in EXPORT_FORMATS.items()}
        fmt = by_suffix.get(p.suffix.lower())
        if fmt is None:
            raise RcmarmError(f"{p}: unknown log format {p.suffix!r}; valid suffixes: "
                              f"{', '.join(EXPORT_FORMATS.values())}")
    if fmt not in EXPORT_FORMATS:
        raise RcmarmError(f"unknown log format {fmt!r}; valid: {', '.join(EXPORT_FORMATS)}")
    if fmt == "csv":
        with atomic_file(p, "w") as f:
            _write_csv(result, f)
    elif fmt == "npz":
        with atomic_file(p, "wb") as f:
            np.savez_compressed(f, **_arrays(result))
    elif fmt == "parquet":
        _write_parquet(result, p, joint_types)
    else:
        _write_mat(result, p, joint_types)
    return p

