"""Writing a simulation run: a per-step CSV log, the arrays and a JSON summary, each written
whole or not at all, streamed to disk (the log's text is never whole in memory)."""

from __future__ import annotations

import csv
import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import RcmarmError
from .simulate import SimResult

__all__ = ["atomic_file", "atomic_write", "set_default_mode", "save_run", "load_run",
           "log_columns"]


def set_default_mode(path: str | os.PathLike) -> None:
    """Give a file made by mkstemp (private, 0600) the mode a plain ``open`` would (umask)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


@contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """A file written whole or not at all: the block writes a temporary file in the same
    folder, which replaces ``path`` (``os.replace``) once it is complete and on disk; if the
    block raises, the temporary file is removed and ``path`` is left as it was."""
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        set_default_mode(tmp)
        with (os.fdopen(fd, mode) if "b" in mode
              else os.fdopen(fd, mode, newline="", encoding="utf-8")) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write(path: str | os.PathLike, data: bytes | str) -> Path:
    """Write a file whole or not at all (a temporary file in the same folder, then rename)."""
    raw = data.encode() if isinstance(data, str) else data
    with atomic_file(path, "wb") as f:
        f.write(raw)
    return Path(path)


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


def save_run(result: SimResult, out_dir: str | os.PathLike) -> dict:
    """Write ``log.csv`` and ``summary.json`` (and ``run.npz`` with the full arrays) into
    ``out_dir`` (created if needed). Returns the summary, with ``log`` the CSV path."""
    d = Path(out_dir)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RcmarmError(f"cannot create output folder {d}: {e}") from None
    log = d / "log.csv"
    with atomic_file(log, "w") as f:
        _write_csv(result, f)
    tasks: dict[str, Any] = {f"task_{k}": v for k, v in result.task_errors.items()}
    with atomic_file(d / "run.npz", "wb") as f:
        np.savez_compressed(f, t=result.t, q=result.q, qd=result.qd, eef=result.eef,
                            frame_pose=result.frame_pose, target=result.target,
                            position_error=result.position_error,
                            orientation_error=result.orientation_error, twist=result.twist,
                            sigma_min=result.sigma_min, rcm=result.rcm,
                            incision_distance=result.incision_distance,
                            waypoint=result.waypoint,
                            **tasks)
    summary = {**result.summary(), "log": str(log.resolve())}
    atomic_write(d / "summary.json", json.dumps(summary, indent=2))
    return summary


def load_run(run_dir: str | os.PathLike) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a saved run: its summary and its arrays. Raises RcmarmError naming what is missing."""
    d = Path(run_dir)
    if not d.is_dir():
        raise RcmarmError(f"run folder not found: {d}")
    try:
        summary = json.loads((d / "summary.json").read_text())
    except FileNotFoundError:
        raise RcmarmError(f"{d} is not a rcmarm run: summary.json missing") from None
    except json.JSONDecodeError as e:
        raise RcmarmError(f"{d / 'summary.json'}: malformed JSON: {e}") from None
    try:
        with np.load(d / "run.npz") as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise RcmarmError(f"{d} is not a complete rcmarm run: run.npz missing") from None
    except (OSError, ValueError) as e:
        raise RcmarmError(f"{d / 'run.npz'}: unreadable: {e}") from None
    for k in ("t", "q", "eef", "target", "rcm"):
        if k not in arrays:
            raise RcmarmError(f"{d / 'run.npz'}: array {k!r} missing")
    return summary, arrays
