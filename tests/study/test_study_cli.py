"""``rcmarm workspace`` and ``rcmarm ports`` as a user runs them (issue #14, done-when): on the
bundled arm and the dVRK PSM with a local Dask cluster of two workers, identical to a
single-process run; through ``--scheduler`` on a ``dask scheduler`` and two ``dask worker``
processes started here on 127.0.0.1; the figures and errors (one line, exit code 2)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rcmarm.cli import main
from rcmarm.study import load_ports, load_workspace

pytest.importorskip("distributed")

BIN = Path(sys.executable).parent


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


PORTS_ARGS = {
    # a region 12 cm below the home RCM, ports on a cap of 10 cm around it
    "arm_v1": ["--ellipsoid", "0.7136", "0", "-0.994", "0.025", "0.025", "0.015",
               "--cap", "0.7136", "0", "-0.994", "0.10", "60", "--rings", "1",
               "--ring-size", "4"],
    "dvrk_psm_classic": ["--ellipsoid", "0", "0", "-0.12", "0.025", "0.025", "0.015",
                         "--cap", "0", "0", "-0.12", "0.10", "45", "--rings", "1",
                         "--ring-size", "3"],
}


@pytest.mark.parametrize("model", ["arm_v1", "dvrk_psm_classic"])
def test_workspace_and_ports_on_two_workers_equal_one_process(model, tmp_path, capsys):
    ws = ["workspace", model, "--n", "10000", "--block", "4096", "--resolution", "0.01",
          "--no-progress"]
    rc, out, err = _run([*ws, "--out", str(tmp_path / "w1"), "--single-process", "--json"],
                        capsys)
    assert rc == 0, err
    s1 = json.loads(out)
    rc, out, err = _run([*ws, "--out", str(tmp_path / "w2"), "--workers", "2", "--json"],
                        capsys)
    assert rc == 0, err
    a, b = load_workspace(tmp_path / "w1" / "workspace.zarr"), \
        load_workspace(tmp_path / "w2" / "workspace.zarr")
    assert a.equal(b) and a.n_samples == 10000 and s1["voxels_reached"] > 100
    assert (tmp_path / "w2" / "workspace.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "w2" / "summary.json").read_text())["n_samples"] == 10000
    po = ["ports", model, *PORTS_ARGS[model], "--n-targets", "150", "--samples", "8192",
          "--no-progress"]
    rc, out, err = _run([*po, "--out", str(tmp_path / "p1"), "--single-process"], capsys)
    assert rc == 0, err
    assert "rank port" in out and "ports.csv" in out
    rc, out, err = _run([*po, "--out", str(tmp_path / "p2"), "--workers", "2", "--json"], capsys)
    assert rc == 0, err
    s = json.loads(out)
    assert load_ports(tmp_path / "p1" / "ports.zarr").equal(load_ports(tmp_path / "p2" /
                                                                       "ports.zarr"))
    assert [r["rank"] for r in s["ranking"]] == list(range(len(s["ranking"])))
    assert s["best"] == s["ranking"][0] and s["ports"] == len(s["ranking"])
    assert (tmp_path / "p2" / "ports.csv").read_text().splitlines()[0].startswith("port,x,y,z")
    assert (tmp_path / "p2" / "ports.png").read_bytes()[:4] == b"\x89PNG"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, procs, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        for p in procs:
            if p.poll() is not None:
                raise RuntimeError(f"{p.args} exited with {p.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout} s")


def _stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


def test_study_through_an_existing_scheduler(tmp_path, capsys):
    """A user's cluster: a scheduler and two workers as separate processes on 127.0.0.1."""
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    dask = str(BIN / "dask")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs: list[subprocess.Popen] = []
    logs = tmp_path / "logs"
    logs.mkdir()
    try:
        procs.append(subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--dashboard-address", ":0", "--no-show"],
            stdout=open(logs / "scheduler.log", "w"), stderr=subprocess.STDOUT, env=env,
            start_new_session=True, cwd=tmp_path))
        _wait_port(port, procs)
        for k in range(2):
            procs.append(subprocess.Popen(
                [dask, "worker", addr, "--nthreads", "1", "--nworkers", "1",
                 "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{k}",
                 "--local-directory", str(tmp_path / f"w{k}")],
                stdout=open(logs / f"worker{k}.log", "w"), stderr=subprocess.STDOUT, env=env,
                start_new_session=True, cwd=tmp_path))
        ws = ["workspace", "--n", "12288", "--block", "4096", "--resolution", "0.01",
              "--no-progress", "--no-figures"]
        rc, out, err = _run([*ws, "--out", str(tmp_path / "remote"), "--scheduler", addr,
                             "--workers", "2"], capsys)
        assert rc == 0, err + "".join(p.read_text() for p in logs.iterdir())
        rc, out, err = _run([*ws, "--out", str(tmp_path / "local"), "--single-process"],
                            capsys)
        assert rc == 0, err
        remote = load_workspace(tmp_path / "remote" / "workspace.zarr")
        assert remote.equal(load_workspace(tmp_path / "local" / "workspace.zarr"))
        assert remote.n_samples == 12288
    finally:
        _stop(procs)
    assert all(p.poll() is not None for p in procs)


def test_unreachable_scheduler_is_one_line(tmp_path, capsys):
    port = _free_port()  # nothing listens there
    rc, out, err = _run(["workspace", "--out", str(tmp_path / "x"), "--n", "1024",
                         "--scheduler", f"tcp://127.0.0.1:{port}", "--no-progress",
                         "--timeout", "2"], capsys)
    assert rc == 2 and err.startswith("rcmarm: error: ") and len(err.strip().splitlines()) == 1
    assert "scheduler" in err


@pytest.mark.parametrize("argv, msg", [
    (["workspace", "--out", "X", "--n", "0"], "n must be"),
    (["workspace", "--out", "X", "--resolution", "-0.1"], "resolution"),
    (["workspace", "--out", "X", "--single-process", "--scheduler", "tcp://a:1"], "not both"),
    (["workspace", "nosuchmodel", "--out", "X"], "not found"),
    (["ports", "--out", "X", "--cap", "0", "0", "0", "0.1", "30"], "exactly one of --targets"),
    (["ports", "--out", "X", "--box", "0", "0", "0", "1", "1", "1"], "exactly one of --ports"),
    (["ports", "--out", "X", "--box", "0", "0", "0", "1", "1", "1", "--cap", "0", "0", "0",
      "-1", "30"], "RADIUS > 0"),
    (["ports", "--out", "X", "--targets", "T", "--cap", "0", "0", "0", "0.1", "30"], "T:1"),
    (["ports", "--out", "X", "--box", "0", "0", "0", "1", "1", "1", "--ports", "P"], "P:2"),
])
def test_bad_arguments_are_one_line(argv, msg, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "T").write_text("1 2\n")
    (tmp_path / "P").write_text("# x y z nx ny nz\n0 0 0 0 0 1 7\n")
    rc, out, err = _run(argv, capsys)
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and msg in err, err


def test_workspace_resumes_its_store(tmp_path, capsys):
    ws = ["workspace", "--n", "8192", "--block", "4096", "--resolution", "0.01",
          "--no-progress", "--no-figures", "--single-process", "--out", str(tmp_path / "w")]
    assert _run(ws, capsys)[0] == 0
    first = load_workspace(tmp_path / "w" / "workspace.zarr")
    assert _run([*ws[:2], "16384", *ws[3:]], capsys)[0] == 0  # two more blocks
    grown = load_workspace(tmp_path / "w" / "workspace.zarr")
    assert grown.n_samples == 16384 and set(grown.blocks) == {0, 1, 2, 3}
    assert np.all(grown.count >= first.count)


def test_ports_base_option(tmp_path, capsys):
    """--base: the robot base's pose in the patient frame; the same scene shifted and turned
    with the base gives the same scores."""
    import math as m

    c = np.array([0.7136, 0.0, -0.994])
    args = ["--n-targets", "60", "--samples", "4096", "--rings", "1", "--ring-size", "2",
            "--single-process", "--no-figures", "--no-progress", "--json"]
    rc = main(["ports", "--ellipsoid", *map(str, c), "0.02", "0.02", "0.01", "--cap",
               *map(str, c), "0.1", "30", "--out", str(tmp_path / "a"), *args])
    a = json.loads(capsys.readouterr().out)
    assert rc == 0
    yaw, t = 0.5, np.array([0.2, -0.1, 0.3])
    R = np.array([[m.cos(yaw), -m.sin(yaw), 0], [m.sin(yaw), m.cos(yaw), 0], [0, 0, 1]])
    cp = R @ c + t
    ports_file = tmp_path / "p.txt"
    from rcmarm.study import sphere_ports

    P, N = sphere_ports(c, 0.1, m.radians(30), n_ring=2, n_rings=1)
    ports_file.write_text("".join(" ".join(f"{v:.17g}" for v in (*(R @ p + t), *(R @ n)))
                                  + "\n" for p, n in zip(P, N, strict=True)))
    targets = tmp_path / "t.txt"
    from rcmarm.study import Ellipsoid
    from rcmarm.study.ports import region_points

    T = region_points(Ellipsoid(tuple(c), (0.02, 0.02, 0.01)), 60)
    targets.write_text("".join(" ".join(f"{v:.17g}" for v in R @ q + t) + "\n" for q in T))
    rc = main(["ports", "--targets", str(targets), "--ports", str(ports_file), "--base",
               *map(str, t), "0", "0", str(yaw), "--out", str(tmp_path / "b"), *args])
    b = json.loads(capsys.readouterr().out)
    assert rc == 0 and cp.shape == (3,)
    ka = sorted(a["ranking"], key=lambda r: r["port"])
    kb = sorted(b["ranking"], key=lambda r: r["port"])
    for ra, rb in zip(ka, kb, strict=True):
        for k in ("feasible", "coverage", "reach", "depth"):
            assert ra[k] == pytest.approx(rb[k], abs=0.02), k
