"""Log exports (issue #15.3): Parquet (pyarrow) and MATLAB .mat (scipy.io) beside CSV and
npz, read back with the readers of those formats and compared with the CSV and the arrays."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import rcmarm
from rcmarm.cli import main
from rcmarm.control import TaskPriority
from rcmarm.sim import simulate
from rcmarm.sim.log import export_log, log_columns


@pytest.fixture(scope="module")
def run():
    robot = rcmarm.load_robot()
    X = robot.pose(robot.home, robot.arm.eef_frame).copy()
    X[:3, 3] += [0.006, -0.004, 0.002]
    return simulate(robot, None, X, controller=TaskPriority(), max_time=1.0)


def _csv(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def test_parquet_holds_the_csv_columns_typed(run, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    export_log(run, tmp_path / "log.csv")
    p = run.export(tmp_path / "log.parquet")
    t = pq.read_table(p)
    head, rows = _csv(tmp_path / "log.csv")
    assert t.column_names == head == log_columns(run)
    assert t.num_rows == len(rows) == len(run.t)
    for j, name in enumerate(head):
        col = t.column(name).to_pylist()
        if name == "step_status":
            assert col == [r[j] for r in rows] == list(run.step_status)
        elif name == "waypoint":
            assert col == [int(r[j]) for r in rows]
        else:  # the CSV writes repr(float): the same doubles
            assert col == [float(r[j]) for r in rows], name
    assert t.schema.field("t").type == "double" and t.schema.field("waypoint").type == "int64"
    meta = json.loads(t.schema.metadata[b"rcmarm.summary"])
    assert meta["status"] == run.status and meta["recipe"]["controller"]["class"] == \
        "TaskPriority"
    assert any(c.startswith("task_") for c in head)


def test_mat_holds_columns_and_full_arrays(run, tmp_path):
    from scipy.io import loadmat

    p = run.export(tmp_path / "log.mat")
    m = loadmat(p, simplify_cells=True)
    log, full = m["log"], m["run"]
    np.testing.assert_array_equal(log["t"], run.t)
    names = list(run.joint_names)
    for i, n in enumerate(names):
        np.testing.assert_array_equal(log[n], run.q[:, i])
        np.testing.assert_array_equal(log[f"qd_{n}"], run.qd[:, i])
    np.testing.assert_array_equal(full["eef"], run.eef)  # N×4×4 poses
    np.testing.assert_array_equal(full["q"], run.q)
    assert list(m["joint_names"]) == names
    assert list(log["step_status"]) == list(run.step_status)
    assert json.loads(m["summary_json"])["steps"] == run.steps


def test_npz_export_is_the_run_folder_archive(run, tmp_path):
    p = run.export(tmp_path / "x.npz")
    with np.load(p) as z:
        np.testing.assert_array_equal(z["q"], run.q)
        assert list(z["step_status"]) == list(run.step_status)


def test_unknown_format_is_a_clear_error(run, tmp_path):
    with pytest.raises(rcmarm.RcmarmError, match="unknown log format '.xlsx'"):
        run.export(tmp_path / "log.xlsx")
    with pytest.raises(rcmarm.RcmarmError, match="valid: csv, npz, parquet, mat"):
        run.export(tmp_path / "log", fmt="hdf5")
    assert list(tmp_path.iterdir()) == []


def test_cli_export_option(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["simulate", "--offset", "0.004", "0", "0", "--out", str(out), "--no-plots",
                 "--export", "parquet", "mat", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert [f.rsplit("/", 1)[1] for f in s["files"]] == ["log.csv", "run.npz", "summary.json",
                                                          "log.parquet", "log.mat"]
    assert all((out / n).is_file() for n in ("log.parquet", "log.mat"))
