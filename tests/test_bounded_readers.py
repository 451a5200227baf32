"""One bounded reader for every file rcmarm reads (issue #23.3): regular files only, a size cap
and, for the ``.npz`` archives, a decompression-ratio cap checked before anything is
decompressed. ``summary.json``, ``run.npz``, a scene run's files, a study's store and tables,
``--targets``/``--offsets`` as a link to ``/dev/zero`` or a FIFO are refused in one line (exit
2): no MemoryError, no hang (the FIFO cases run in a subprocess with a generous timeout, so a
hang fails the test instead of stalling the suite)."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from helpers import cli_run, one_error_line
from rcmarm import RcmarmError, load_robot
from rcmarm.arm_io import check_zip, open_regular
from rcmarm.sim.log import load_run

_cli, _one_line = cli_run, one_error_line
ENV = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("run") / "R"
    robot = load_robot()
    res = rcmarm.sim.simulate(robot, robot.home, robot.fk(robot.home)[-1], max_time=0.02)
    res.save(d)
    return d


def _copy(run_dir: Path, tmp_path: Path) -> Path:
    d = tmp_path / "R"
    shutil.copytree(run_dir, d)
    return d


@pytest.mark.parametrize("name", ["summary.json", "run.npz"])
@pytest.mark.parametrize("kind", ["devzero", "fifo"])
def test_run_files_that_are_not_regular_files_are_refused(run_dir, tmp_path, name, kind):
    d = _copy(run_dir, tmp_path)
    (d / name).unlink()
    if kind == "devzero":
        os.symlink("/dev/zero", d / name)
    else:
        os.mkfifo(d / name)
    r = _cli("rerun", str(d))
    _one_line(r, "not a regular file", name if name == "run.npz" else "summary")


def test_open_regular_refuses_devices_fifos_folders_and_large_files(tmp_path):
    os.mkfifo(tmp_path / "fifo")
    big = tmp_path / "big"
    with open(big, "wb") as f:
        f.truncate(1 << 30)  # sparse: 1 GiB declared
    for p, msg in ((Path("/dev/zero"), "not a regular file"),
                   (tmp_path / "fifo", "not a regular file"),
                   (tmp_path, "folder"), (big, "above the limit"),
                   (tmp_path / "none", "not found")):
        with pytest.raises(RcmarmError, match=msg):
            open_regular(p, "x", 1 << 20)


def _bomb(rows: int, n: int) -> bytes:
    """A valid run.npz of zeros: a few hundred kB declaring rows x (1 + n + 16 + 16 + 3) x 8
    bytes."""
    buf = io.BytesIO()
    np.savez_compressed(buf, t=np.zeros(rows), q=np.zeros((rows, n)),
                        eef=np.zeros((rows, 4, 4)), target=np.zeros((rows, 4, 4)),
                        rcm=np.zeros((rows, 3)))
    return buf.getvalue()


def test_a_zip_bomb_run_is_refused_before_it_is_decompressed(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path)
    rows = 600_000
    raw = _bomb(rows, 6)
    declared = rows * (1 + 6 + 16 + 16 + 3) * 8
    assert declared > 150 * len(raw) and declared > 150 << 20
    (d / "run.npz").write_bytes(raw)
    s = json.loads((d / "summary.json").read_text())
    s["steps"] = rows  # the summary agrees with the rows: only the ratio gives it away
    (d / "summary.json").write_text(json.dumps(s))
    with pytest.raises(RcmarmError, match="decompression bomb"):
        load_run(d)
    _one_line(_cli("rerun", str(d)), "decompression bomb")
    # a small archive of zeros is fine whatever its ratio: the declared size is returned
    small = _bomb(1000, 6)
    with zipfile.ZipFile(io.BytesIO(small)) as z:
        declared_small = sum(i.file_size for i in z.infolist())
        assert declared_small > 150 * sum(i.compress_size for i in z.infolist())
    assert check_zip(io.BytesIO(small), "small", 1 << 30) == declared_small


@pytest.mark.parametrize("kind", ["devzero", "fifo"])
def test_targets_and_offsets_files_are_bounded(tmp_path, kind):
    f = tmp_path / "rows.txt"
    if kind == "devzero":
        os.symlink("/dev/zero", f)
    else:
        os.mkfifo(f)
    _one_line(_cli("ports", "--targets", str(f), "--cap", "0", "0", "0", "0.1", "30",
                   "--out", str(tmp_path / "P"), "--single-process"), "not a regular file")
    _one_line(_cli("sweep", "--offsets", str(f), "--out", str(tmp_path / "s.parquet"),
                   "--single-process"), "not a regular file")


def test_scene_run_and_tables_are_bounded(tmp_path):
    pytest.importorskip("pyarrow")
    from rcmarm.scene import load_scene_run
    from rcmarm.sim.sweep import load_sweep
    from rcmarm.study.design import load_designs

    d = tmp_path / "S"
    d.mkdir()
    os.symlink("/dev/zero", d / "summary.json")
    with pytest.raises(RcmarmError, match="not a regular file"):
        load_scene_run(d)
    os.symlink("/dev/zero", tmp_path / "t.parquet")
    for load in (load_sweep, load_designs):
        with pytest.raises(RcmarmError, match="not a regular file"):
            load(tmp_path / "t.parquet")


def test_a_fifo_in_a_study_store_does_not_hang(tmp_path):
    pytest.importorskip("zarr")
    code = (
        "import os, sys, rcmarm\n"
        "from rcmarm.study import workspace, load_workspace\n"
        "s = sys.argv[1]\n"
        "workspace(rcmarm.load_robot(), n=1024, block=1024, resolution=0.02, store=s,\n"
        "          scheduler='process')\n"
        "c = [os.path.join(r, f) for r, _, fs in os.walk(os.path.join(s, 'count', 'c'))\n"
        "     for f in fs][0]\n"
        "os.unlink(c); os.mkfifo(c)\n"
        "try:\n"
        "    load_workspace(s)\n"
        "except rcmarm.StoreIntegrityError as e:\n"
        "    print('refused:', e); sys.exit(0)\n"
        "sys.exit(1)\n")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "w.zarr")], env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "not a regular file" in r.stdout, r.stderr[-2000:]
