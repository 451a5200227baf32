"""Typed output folders (issue #23.1): every command marks what it wrote (``rcmarm.json``) and
refuses, with one line and exit 2, to replace or delete a folder of another kind or one it did
not write; the stages of killed writers (``.NAME.*.tmp``, ``.NAME.*.old``) are removed by the
next write, a live writer's are not."""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rcmarm.outdir import MARKER, clean_stale, folder_kind

SIM = ["simulate", "--offset", "0.01", "0", "0", "--max-time", "0.05", "--no-plots"]
WS = ["workspace", "--n", "2048", "--block", "1024", "--resolution", "0.02", "--no-figures",
      "--single-process", "--no-progress"]


def _cli(*argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    return subprocess.run([sys.executable, "-m", "rcmarm.cli", *argv], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=600)


def _tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def _refused(r: subprocess.CompletedProcess, *words: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rcmarm: error: "), r.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_simulate_refuses_a_workspace_folder_and_workspace_refuses_a_run(tmp_path):
    pytest.importorskip("zarr")
    w, r = tmp_path / "W", tmp_path / "R"
    assert _cli(*WS, "--out", str(w)).returncode == 0
    assert _cli(*SIM, "--out", str(r)).returncode in (0, 3)
    assert folder_kind(w) == "workspace" and folder_kind(r) == "run"
    assert json.loads((r / MARKER).read_text())["kind"] == "run"
    before_w, before_r = _tree(w), _tree(r)
    _refused(_cli(*SIM, "--out", str(w)), str(w), "workspace")
    _refused(_cli(*WS, "--out", str(r)), str(r), "run")
    _refused(_cli("ports", "--box", "0", "0", "0", "0.1", "0.1", "0.1", "--cap", "0", "0",
                  "0", "0.1", "30", "--out", str(r), "--single-process"), "run")
    assert _tree(w) == before_w and _tree(r) == before_r  # nothing touched
    # the same kind is replaced (a run) or resumed (a study)
    assert _cli(*SIM, "--out", str(r)).returncode in (0, 3)
    assert _cli(*WS, "--out", str(w)).returncode == 0


def test_a_folder_rcmarm_did_not_write_is_never_replaced(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("years of work")
    (d / "summary.json").write_text("{}")  # looked like a run before
    _refused(_cli(*SIM, "--out", str(d)), "not written by rcmarm")
    assert (d / "thesis.tex").read_text() == "years of work"
    f = tmp_path / "file"
    f.write_text("x")
    _refused(_cli(*SIM, "--out", str(f)), "not a folder")
    # an empty folder is taken
    e = tmp_path / "empty"
    e.mkdir()
    assert _cli(*SIM, "--out", str(e)).returncode in (0, 3) and folder_kind(e) == "run"


def test_library_writers_check_the_kind(tmp_path):
    pytest.importorskip("zarr")
    import numpy as np

    from rcmarm import OutputFolderError, load_robot
    from rcmarm.study import workspace
    from rcmarm.study.store import write_store

    home = tmp_path / "home"
    home.mkdir()
    (home / "notes.txt").write_text("keep")
    with pytest.raises(OutputFolderError, match="not written by rcmarm"):
        write_store(home, {"a": np.zeros(3)}, {"kind": "workspace"})
    assert (home / "notes.txt").read_text() == "keep"
    robot = load_robot()
    s = tmp_path / "p.zarr"
    write_store(s, {"a": np.zeros(3)}, {"kind": "ports"})
    with pytest.raises(OutputFolderError, match="ports-store"):
        workspace(robot, n=1024, block=1024, resolution=0.05, store=s, scheduler="process")


def test_sweep_and_design_tables_are_not_overwritten_by_another_kind(tmp_path):
    pytest.importorskip("pyarrow")
    other = tmp_path / "data.parquet"
    other.write_bytes(b"PAR1 not ours")
    _refused(_cli("sweep", "--random-offsets", "1", "0.01", "--max-time", "0.05",
                  "--single-process", "--out", str(other)), "not a table rcmarm wrote")
    assert other.read_bytes() == b"PAR1 not ours"
    sw = tmp_path / "sweep.parquet"
    assert _cli("sweep", "--random-offsets", "1", "0.01", "--max-time", "0.05",
                "--single-process", "--out", str(sw)).returncode == 0
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text("[[origin]]\njoint = \"Joint10\"\nxyz = 2\nvalues = [0.0]\n")
    _refused(_cli("design", "--sweep", str(sweep_file), "--box", "0", "0", "0", "0.1", "0.1",
                  "0.1", "--cap", "0", "0", "0", "0.1", "30", "--single-process", "--out",
                  str(sw)), "sweep table")


def _stale(parent: Path, name: str, tag: str, suffix: str, marker: bool = True) -> Path:
    d = parent / f".{name}.{tag}{suffix}"
    d.mkdir()
    (d / "run.npz").write_bytes(b"\0" * 1000)
    if marker:
        (d / MARKER).write_text(json.dumps({"kind": "run", "format": 1}))
    return d


def test_stale_stages_of_killed_writers_are_cleaned_by_the_next_write(tmp_path):
    tmp, old = _stale(tmp_path, "R", "ab12", ".tmp"), _stale(tmp_path, "R", "cd34", ".old")
    foreign = _stale(tmp_path, "R", "zzzz", ".tmp", marker=False)
    live = _stale(tmp_path, "R", "live0000", ".tmp")
    fd = os.open(live, os.O_RDONLY | os.O_DIRECTORY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # a writer still at work holds its stage
    try:
        assert _cli(*SIM, "--out", str(tmp_path / "R")).returncode in (0, 3)
        left = sorted(p.name for p in tmp_path.iterdir())
        assert left == [".R.live0000.tmp", ".R.zzzz.tmp", "R"], left
        assert not tmp.exists() and not old.exists() and foreign.exists() and live.exists()
    finally:
        os.close(fd)
    assert clean_stale(tmp_path / "R") == [live]


def test_a_killed_writer_leaves_a_stage_the_next_write_removes(tmp_path):
    """SIGKILL in the middle of writing the stage (the run is written, the swap not done)."""
    out = tmp_path / "R"
    code = ("import os, signal, rcmarm\n"
            "from rcmarm.sim import log\n"
            f"with log.run_folder({str(out)!r}) as st:\n"
            "    (st / 'big.bin').write_bytes(b'x' * 100000)\n"
            "    os.kill(os.getpid(), signal.SIGKILL)\n")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, timeout=300)
    assert p.returncode == -9
    stages = [q.name for q in tmp_path.iterdir()]
    assert len(stages) == 1 and stages[0].startswith(".R.") and stages[0].endswith(".tmp")
    assert _cli(*SIM, "--out", str(out)).returncode in (0, 3)
    assert sorted(q.name for q in tmp_path.iterdir()) == ["R"]
