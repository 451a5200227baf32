"""A run's files: writing and reading a folder of ``log.csv`` (one row per logged step),
``run.npz`` (the arrays) and ``summary.json`` (the outcome and the run's recipe), written as
a unit (:func:`save_run`) and read back (:func:`load_run`; as a
:class:`~rcmarm.sim.result.SimResult`: :func:`rcmarm.sim.result.load_result`). A scene run's
folder is written and read by the same functions (:func:`run_folder`, :func:`write_arrays`,
:func:`write_summary`, :func:`load_run`).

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
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import RcmarmError
from ..outdir import atomic_file, atomic_write, set_default_mode
from .spec import versions

if TYPE_CHECKING:  # the run the files hold: rcmarm.sim.result, above this module
    from .result import SimResult

__all__ = ["MAX_STEPS", "RUN_ARRAYS", "atomic_file", "atomic_write", "write_arrays",
           "write_summary",
           "set_default_mode", "save_run", "load_run", "log_columns", "log_table",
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

#: Per kind of run folder (:data:`rcmarm.outdir.KINDS`): the file of its arrays, the arrays
#: the reader requires and the prefixes of arrays that are not one row per sample (a scene
#: run's contacts: one per contact) (a single-arm run; a scene run,
#: :func:`rcmarm.scene.save_scene_run`).
RUN_ARRAYS: dict[str, tuple[str, tuple[str, ...], tuple[str, ...]]] = {
    "run": ("run.npz", ("t", "q", "eef", "target", "rcm"), ()),
    "scene-run": ("scene_run.npz", ("t",), ("contact_",)),
}

#: The most control steps one run may take (``max_time / dt``): 1e8 steps are 28 h at 1 kHz,
#: minutes of computing at a few µs per step and, every step logged, tens of GB of log (use
#: ``log_every``). A longer run is refused before it starts (ControlError).
MAX_STEPS = 100_000_000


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
    write_arrays(d / "run.npz", _arrays(result))
    final = Path(os.path.abspath(final_dir if final_dir is not None else d))
    return write_summary(d, _summary(result, final / "log.csv"))


def write_arrays(path: str | os.PathLike, arrays: dict[str, Any]) -> Path:
    """The arrays of a run folder (:data:`RUN_ARRAYS`: ``run.npz``, ``scene_run.npz``),
    compressed, written whole or not at all. Every array has one row per sample."""
    with atomic_file(path, "wb") as f:
        np.savez_compressed(f, **arrays)
    return Path(path)


def write_summary(d: str | os.PathLike, summary: dict) -> dict:
    """A run folder's ``summary.json`` (JSON, written whole or not at all); returns it."""
    atomic_write(Path(d) / "summary.json", json.dumps(summary, indent=2))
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


def load_run(run_dir: str | os.PathLike, arrays: bool = True, kind: str = "run"
             ) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a saved run: its summary and its arrays (``arrays=False``: the summary only, and
    an empty dict). Raises RcmarmError naming what is missing or malformed. ``kind``: the
    run folder's kind (:data:`RUN_ARRAYS`: ``run``, or ``scene-run`` for a scene run), which
    names its arrays' file and the arrays it must hold.

    Before anything is decompressed, the sizes ``run.npz`` declares are checked: each array's
    against its header, every array's rows against ``t``'s, the rows against the steps the
    summary reports (a run logs at most one row per step), the total against
    :data:`MAX_RUN_BYTES`."""
    d = Path(run_dir)
    if not d.is_dir():
        raise RcmarmError(f"run folder not found: {d}")
    if kind not in RUN_ARRAYS:
        raise RcmarmError(f"load_run: unknown run kind {kind!r}; one of "
                          f"{', '.join(RUN_ARRAYS)}")
    summary = _read_summary(d)
    if not arrays:
        return summary, {}
    from ..arm_io import open_regular

    name, need, free = RUN_ARRAYS[kind]
    npz = d / name
    if not os.path.lexists(npz):
        what = "scene run" if kind == "scene-run" else "rcmarm run"
        raise RcmarmError(f"{d} is not a complete {what}: {name} missing")
    with open_regular(npz, "run arrays", MAX_RUN_BYTES) as fz:
        return summary, _load_npz(npz, fz, summary, need, free)


def _load_npz(npz: Path, fz: IO[bytes], summary: dict, need: tuple[str, ...],
              free: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    try:
        heads = _npz_headers(fz, npz)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise RcmarmError(f"{npz}: unreadable: {e}") from None
    for k in need:
        if k not in heads:
            raise RcmarmError(f"{npz}: array {k!r} missing")
    rows = heads["t"][0][0] if heads["t"][0] else -1
    steps = summary.get("steps")
    limit = min(steps, MAX_STEPS) if isinstance(steps, int) and steps >= 0 else MAX_STEPS
    if rows > limit + 1:
        raise RcmarmError(f"{npz}: {rows} rows for a run of {limit} steps (at most one row "
                          "per step): not loaded")
    bad = [k for k, (shape, _) in heads.items()
           if not k.startswith(free) and (not shape or shape[0] != rows)]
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

