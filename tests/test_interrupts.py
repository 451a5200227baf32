"""Interrupts (issue #23.4): Ctrl-C during a workspace study writes the store before exiting
(the next run resumes it to the same map as an uninterrupted one; ``--checkpoint SECONDS`` on
the CLI); SIGINT during the swap of a run folder, even when the signal lands on another thread,
leaves the new run in place and no hidden copy of the old; a Dask worker that dies while the
study's data are scattered is a clear StudyError, not a raw CommClosedError.

Each case runs in a subprocess that interrupts itself at a chosen point (no sleeps, no
timing)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"


def _py(code: str, *args: str, path: str = "") -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(SRC), path) if p))
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args], env=env,
                          capture_output=True, text=True, timeout=600)


WS = ["workspace", "--n", "8192", "--block", "1024", "--resolution", "0.02", "--no-figures",
      "--single-process", "--no-progress", "--no-sigma"]


def test_ctrl_c_checkpoints_the_workspace_store_and_the_next_run_resumes(tmp_path):
    pytest.importorskip("zarr")
    out = tmp_path / "W"
    code = """
        import os, signal, sys
        import rcmarm.study.workspace
        from rcmarm.cli import main
        w = sys.modules["rcmarm.study.workspace"]
        real = w.run_tasks
        def run_tasks(fn, shared, tasks, on_result, **kw):
            seen = []
            def hook(i, r):
                on_result(i, r)
                seen.append(i)
                if len(seen) == 3:
                    os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C after three blocks
            return real(fn, shared, tasks, hook, **kw)
        w.run_tasks = run_tasks
        sys.exit(main(sys.argv[1:]))
    """
    r = _py(code, *WS, "--checkpoint", "1e9", "--out", str(out))
    assert r.returncode == 130, r.stderr
    from rcmarm.study import load_workspace

    part = load_workspace(out / "workspace.zarr")
    assert sorted(part.blocks) == [0, 1, 2] and part.n_samples == 3 * 1024
    r = _py("import sys\nfrom rcmarm.cli import main\nsys.exit(main(sys.argv[1:]))", *WS,
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    r = _py("import sys\nfrom rcmarm.cli import main\nsys.exit(main(sys.argv[1:]))", *WS,
            "--out", str(tmp_path / "full"))
    assert r.returncode == 0, r.stderr
    assert load_workspace(out / "workspace.zarr").equal(
        load_workspace(tmp_path / "full" / "workspace.zarr"))


@pytest.mark.parametrize("bad", ["-1", "nan", "inf"])
def test_checkpoint_must_be_finite_and_not_negative(tmp_path, bad):
    r = _py("import sys\nfrom rcmarm.cli import main\nsys.exit(main(sys.argv[1:]))", *WS,
            "--checkpoint", bad, "--out", str(tmp_path / "W"))
    assert r.returncode == 2 and "checkpoint" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_sigint_during_the_folder_swap_leaves_no_debris(tmp_path):
    out = tmp_path / "R"
    code = """
        import os, signal, sys, threading
        import numpy as np
        from rcmarm.sim.log import run_folder
        out = sys.argv[1]
        with run_folder(out) as st:
            (st / "summary.json").write_text('{"run": 1}')
        # a thread that does not block SIGINT (as a worker pool's or a progress bar's)
        stop = threading.Event()
        threading.Thread(target=stop.wait, daemon=True).start()
        real = os.rename
        def rename(src, dst, *a, **k):
            real(src, dst, *a, **k)
            if os.path.basename(str(dst)) == "R":  # the new run just took its place
                os.kill(os.getpid(), signal.SIGINT)
        os.rename = rename
        try:
            with run_folder(out) as st:
                (st / "summary.json").write_text('{"run": 2}')
                (st / "big.bin").write_bytes(b"x" * 100000)
        except KeyboardInterrupt:
            print("interrupted")
    """
    r = _py(code, str(out))
    assert "interrupted" in r.stdout, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R"]
    assert (out / "summary.json").read_text() == '{"run": 2}'
    assert (out / "big.bin").stat().st_size == 100000


def test_a_worker_dying_during_the_scatter_is_a_clear_error(tmp_path):
    pytest.importorskip("distributed")
    (tmp_path / "bomb.py").write_text(textwrap.dedent("""
        import multiprocessing, os

        class Bomb:
            '''Shared data that kills the worker process that unpickles it.'''
            def __reduce__(self):
                return (_explode, ())

        def _explode():
            if multiprocessing.current_process().name != "MainProcess":
                os._exit(1)
            return Bomb()

        def task(shared, t):
            return t
    """))
    code = """
        import bomb
        from rcmarm import StudyError
        from rcmarm.cluster import run_tasks
        try:
            run_tasks(bomb.task, bomb.Bomb(), [1, 2, 3], lambda i, r: None, workers=1,
                      timeout=30, progress=False)
        except StudyError as e:
            print("STUDYERROR", e)
    """
    r = _py(code, path=str(tmp_path))
    assert "STUDYERROR" in r.stdout, (r.stdout, r.stderr[-3000:])
    line = r.stdout.strip().splitlines()[-1]
    assert "worker died" in line and "sent to the workers" in line
