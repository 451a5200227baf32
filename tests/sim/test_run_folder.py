"""A run folder is one unit (issue #15.1, #15.7): SimResult.save / SimResult.load round-trip;
the folder is replaced whole (no mix of two runs, no stale plots, nothing left by SIGINT or
SIGTERM, concurrent writers take turns); readers check sizes before loading (no zip bombs)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from helpers import load_model
from rcmarm.cli import main
from rcmarm.control import TaskPriority
from rcmarm.sim import load_run, save_run, simulate
from rcmarm.sim.log import run_folder
from rcmarm.sim.recipe import compare_results
from rcmarm.sim.result import load_result
from rcmarm.sim.simulate import SimResult

CLI = [sys.executable, "-m", "rcmarm.cli"]


def _offset(robot, dp, q=None):
    X = robot.pose(robot.home if q is None else q, robot.arm.eef_frame).copy()
    X[:3, 3] += dp
    return X


@pytest.fixture(scope="module")
def arm():
    return rcmarm.load_robot()


def _fields_equal(a: SimResult, b: SimResult) -> None:
    assert compare_results(a, b) == {}
    for name in ("robot_name", "mode", "joint_names", "status", "reason", "target_kind",
                 "steps", "log_every", "step_status", "recipe"):
        assert getattr(a, name) == getattr(b, name), name
    assert a.params == b.params
    assert list(a.task_errors) == list(b.task_errors)


def test_save_load_round_trip_resolved_rates(arm, tmp_path):
    res = simulate(arm, None, _offset(arm, [0.01, -0.005, -0.01]), mode="cartesian5",
                   log_every=7)
    summary = res.save(tmp_path / "run")
    back = SimResult.load(tmp_path / "run")
    _fields_equal(res, back)
    assert summary["rows"] == len(res.t) and summary["log"] == str(tmp_path / "run" / "log.csv")
    assert sorted(os.listdir(tmp_path)) == ["run"]  # nothing else left beside it


def test_save_load_round_trip_task_priority_waypoints():
    psm = load_model("psm")
    q0 = psm.home
    wps = [_offset(psm, [0.004, 0.0, 0.0], q0), _offset(psm, [0.004, 0.003, -0.002], q0)]
    res = simulate(psm, q0, wps, controller=TaskPriority(), max_time=3.0)
    assert res.task_errors and res.target_kind == "waypoints"
    d = Path(os.environ.get("TMPDIR", "/tmp"))
    with run_folder(d / f"rcmarm-test-{os.getpid()}") as stage:
        from rcmarm.sim.log import write_run

        write_run(res, stage)
        back = load_result(stage)
    _fields_equal(res, back)
    import shutil

    shutil.rmtree(d / f"rcmarm-test-{os.getpid()}")


def test_a_loaded_run_plots_like_the_original(arm, tmp_path):
    pytest.importorskip("matplotlib")
    from rcmarm.viz import run_figures

    res = simulate(arm, None, _offset(arm, [0.01, 0.0, -0.01]))
    res.save(tmp_path / "run")
    back = SimResult.load(tmp_path / "run")
    fa, fb = run_figures(res, arm, ("errors",)), run_figures(back, arm, ("errors",))
    for la, lb in zip(fa["errors"].axes[0].lines, fb["errors"].axes[0].lines, strict=True):
        np.testing.assert_array_equal(la.get_ydata(), lb.get_ydata())


def _consistent(d: Path) -> dict:
    """The folder holds one complete run: summary, csv and npz agree."""
    summary, arrays = load_run(d)
    with open(d / "log.csv") as f:
        rows = list(csv.reader(f))
    assert len(rows) - 1 == summary["rows"] == len(arrays["t"])
    assert float(rows[-1][0]) == arrays["t"][-1] == summary["time"]
    np.testing.assert_array_equal(arrays["q"][-1], summary["q_final"])
    return summary


def test_a_new_run_replaces_the_folder_whole_no_stale_plots(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "r"
    assert main(["simulate", "--offset", "0.01", "0", "-0.01", "--out", str(out)]) == 0
    assert (out / "joints.png").is_file()
    assert main(["simulate", "--offset", "0", "0.01", "0", "--out", str(out),
                 "--no-plots"]) == 0
    assert sorted(os.listdir(out)) == ["log.csv", "rcmarm.json", "run.npz", "summary.json"]
    _consistent(out)
    assert sorted(os.listdir(tmp_path)) == ["r"]
    capsys.readouterr()


def test_a_folder_that_is_not_a_run_is_not_replaced(tmp_path, capsys):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("x")
    rc = main(["simulate", "--offset", "0.01", "0", "0", "--out", str(tmp_path / "mine"),
               "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2 and "not written by rcmarm" in err
    assert os.listdir(tmp_path / "mine") == ["thesis.tex"]
    assert sorted(os.listdir(tmp_path)) == ["mine"]


def test_an_error_inside_the_block_leaves_the_old_run(arm, tmp_path):
    res = simulate(arm, None, _offset(arm, [0.01, 0.0, 0.0]))
    save_run(res, tmp_path / "r")
    before = (tmp_path / "r" / "summary.json").read_bytes()
    with pytest.raises(KeyboardInterrupt):
        with run_folder(tmp_path / "r") as stage:
            (stage / "log.csv").write_text("half a log")
            raise KeyboardInterrupt
    assert (tmp_path / "r" / "summary.json").read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["r"]


# A run long enough to be signalled while it computes or writes: 0.05 mm/s over 2 cm.
_SLOW = ["simulate", "--offset", "0.02", "0", "-0.01", "--v-max", "0.0005", "--max-time",
         "30"]


def _wait_for_stage(tmp_path: Path, p: subprocess.Popen, timeout: float = 120.0) -> bool:
    """Wait until the run's new folder (``.r.*.tmp``) appears: the run is writing."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and p.poll() is None:
        if any(n.startswith(".r.") and n.endswith(".tmp") for n in os.listdir(tmp_path)):
            return True
        time.sleep(0.002)
    return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_leaves_the_previous_run_and_no_temp_files(tmp_path, sig):
    out = tmp_path / "r"
    subprocess.run([*CLI, "simulate", "--offset", "0.01", "0", "0", "--out", str(out),
                    "--no-plots"], check=True, capture_output=True, timeout=120)
    first = _consistent(out)
    codes = []
    for delay in (0.0, 0.02, 0.1, 0.3):  # after the new folder appeared: while writing
        p = subprocess.Popen([*CLI, *_SLOW, "--out", str(out)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        assert _wait_for_stage(tmp_path, p)
        time.sleep(delay)
        p.send_signal(sig)
        _, err = p.communicate(timeout=120)
        codes.append(p.returncode)
        assert "Traceback" not in err, err
        s = _consistent(out)  # the old run or the whole new one, never a mix
        assert s["steps"] in (first["steps"], 30000)
        assert sorted(os.listdir(tmp_path)) == ["r"], os.listdir(tmp_path)  # no .tmp left
    expected = 143 if sig == signal.SIGTERM else 130
    assert set(codes) <= {expected, 3} and expected in codes, codes
    assert _consistent(out)["steps"] == first["steps"] or 3 in codes


def test_concurrent_runs_into_one_folder_leave_one_whole_run(tmp_path):
    out = tmp_path / "r"
    for _trial in range(2):
        procs = [subprocess.Popen([*CLI, "simulate", "--offset", f"{0.002 * (k + 1)}", "0",
                                   "-0.005", "--out", str(out), "--no-plots", "--json"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for k in range(4)]
        outs = [p.communicate(timeout=180) for p in procs]
        assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
        s = _consistent(out)
        finals = [json.loads(o[0])["q_final"] for o in outs]
        assert s["q_final"] in finals
        assert sorted(os.listdir(tmp_path)) == ["r"]


# ---------------------------------------------------------------- hostile files
def _bomb(path: Path, name: str, shape: tuple[int, ...]) -> None:
    """An npz member of zeros of ``shape`` (float64), streamed: a few MB on disk."""
    header = {"descr": "<f8", "fortran_order": False, "shape": shape}
    with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        with z.open(f"{name}.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_2_0(f, header)
            chunk = bytes(1 << 24)
            left = int(np.prod(shape)) * 8
            while left > 0:
                f.write(chunk[:min(left, len(chunk))])
                left -= len(chunk)


@pytest.fixture(scope="module")
def small_run(tmp_path_factory, arm):
    d = tmp_path_factory.mktemp("run") / "r"
    simulate(arm, None, _offset(arm, [0.01, 0.0, 0.0])).save(d)
    return d


def _copy_run(src: Path, dst: Path, drop: str) -> None:
    dst.mkdir()
    (dst / "summary.json").write_bytes((src / "summary.json").read_bytes())
    with np.load(src / "run.npz") as z, open(dst / "run.npz", "wb") as f:
        np.savez(f, **{k: z[k] for k in z.files if k != drop})


def test_a_zip_bomb_run_is_refused_before_it_is_decompressed(small_run, tmp_path):
    d = tmp_path / "bomb"
    _copy_run(small_run, d, drop="q")
    _bomb(d / "run.npz", "q", (4_000_000, 11))  # 352 MB of zeros, ~0.4 MB on disk
    assert (d / "run.npz").stat().st_size < 4 << 20
    # the ratio of declared to compressed bytes refuses it first (issue 23.3)
    with pytest.raises(rcmarm.RcmarmError, match="decompression bomb"):
        load_run(d)


def test_a_bomb_with_consistent_rows_is_refused_by_the_steps(small_run, tmp_path):
    d = tmp_path / "bomb"
    _copy_run(small_run, d, drop="t")
    _bomb(d / "run.npz", "t", (40_000_000,))  # 320 MB: one row per step of a 300-step run?
    with pytest.raises(rcmarm.RcmarmError, match="rows for a run of"):
        load_run(d)


def test_the_total_declared_size_is_bounded(small_run, tmp_path, monkeypatch):
    import rcmarm.sim.log as log

    monkeypatch.setattr(log, "MAX_RUN_BYTES", 10_000)
    with pytest.raises(rcmarm.RcmarmError, match="above the limit of 10000 bytes"):
        load_run(small_run)  # the file's size, then the declared sizes (below)
    with pytest.raises(rcmarm.RcmarmError, match="declares .* above the limit"):
        log._npz_headers(__import__("io").BytesIO((small_run / "run.npz").read_bytes()))


def test_a_member_that_lies_about_its_size_is_refused(small_run, tmp_path):
    d = tmp_path / "liar"
    _copy_run(small_run, d, drop="rcm")
    with zipfile.ZipFile(d / "run.npz", "a") as z:  # a header of 1e9 rows, 24 bytes of data
        buf = __import__("io").BytesIO()
        np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False,
                                                   "shape": (10**9, 3)})
        z.writestr("rcm.npy", buf.getvalue() + bytes(24))
    with pytest.raises(rcmarm.RcmarmError, match="declares"):
        load_run(d)


def test_object_arrays_and_huge_summaries_are_refused(small_run, tmp_path):
    d = tmp_path / "obj"
    _copy_run(small_run, d, drop="")
    with zipfile.ZipFile(d / "run.npz", "a") as z:
        buf = __import__("io").BytesIO()
        np.lib.format.write_array_header_1_0(buf, {"descr": "|O", "fortran_order": False,
                                                   "shape": (3,)})
        z.writestr("evil.npy", buf.getvalue())
    with pytest.raises(rcmarm.RcmarmError, match="Python objects"):
        load_run(d)
    big = tmp_path / "big"
    _copy_run(small_run, big, drop="")
    with open(big / "summary.json", "wb") as f:
        f.truncate(17 << 20)
    with pytest.raises(rcmarm.RcmarmError, match="above the limit"):
        load_run(big)


def test_view_of_a_zip_bomb_is_one_line_exit_2(small_run, tmp_path):
    pytest.importorskip("viser")
    d = tmp_path / "bomb"
    _copy_run(small_run, d, drop="q")
    _bomb(d / "run.npz", "q", (4_000_000, 11))
    p = subprocess.run([*CLI, "view", "--log", str(d), "--port", "0"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr and "MemoryError" not in p.stderr
    assert p.stderr.strip().splitlines()[-1].startswith("rcmarm: error: ")
