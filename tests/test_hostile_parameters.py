"""Hostile parameters (issue #23.5): bounds stated and checked before any work (sample counts,
voxel counts in int64-safe arithmetic, sweep and design sizes); ``--scheduler`` probed within
``--timeout`` ("not a Dask scheduler": a silent listener, an HTTP server); recipes validated
as data, every bad field named; a malformed seed exit 2, not a traceback."""

from __future__ import annotations

import json
import shutil
import socket
import threading
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from helpers import cli_run, one_error_line
from rcmarm import ControlError, RerunError, StudyError, load_robot
from rcmarm.cluster import probe_scheduler
from rcmarm.sim.recipe import rerun
from rcmarm.study import workspace

_cli, _one_line = cli_run, one_error_line


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.mark.parametrize("res", [1e-7, 1e-300, 5e-324])
def test_a_fine_resolution_does_not_overflow_the_voxel_cap(robot, res):
    with pytest.raises(StudyError, match="exceeds"):
        workspace(robot, n=1024, block=1024, resolution=res, scheduler="process")
    b = [[0, 0, 0], [1, 1, 1]]
    with pytest.raises(StudyError, match="exceeds"):
        workspace(robot, n=1024, block=1024, resolution=res, bounds=b, scheduler="process")


def test_sample_counts_are_bounded(robot, tmp_path):
    with pytest.raises(StudyError, match="2\\^40"):
        workspace(robot, n=10 ** 15, scheduler="process")
    with pytest.raises(StudyError, match="blocks"):
        workspace(robot, n=1 << 40, block=1 << 10, scheduler="process")
    _one_line(_cli("workspace", "--n", str(10 ** 15), "--out", str(tmp_path / "W"),
                   "--single-process"), "2^40")
    assert not (tmp_path / "W").exists()  # a refused study leaves no folder behind
    from rcmarm.study import ports

    c = robot.pose(robot.home, "rcm")[:3, 3]
    with pytest.raises(StudyError, match="n_samples"):
        ports(robot, np.array([c]), np.array([c]), np.array([[0, 0, 1.0]]),
              n_samples=10 ** 12, scheduler="process")
    from rcmarm.study.ports import Box, region_points

    with pytest.raises(StudyError, match="points"):
        region_points(Box((0, 0, 0), (1, 1, 1)), 10 ** 12)


def test_sweep_sizes_are_bounded(robot, tmp_path):
    _one_line(_cli("sweep", "--random-offsets", "1e15", "0.01", "--out",
                   str(tmp_path / "s.parquet"), "--single-process"), "--random-offsets")
    from rcmarm.sim.sweep import sweep

    grid = {"v_max": list(np.linspace(0.01, 0.1, 1000)), "w_max": list(np.linspace(0.1, 1, 1001))}
    with pytest.raises(ControlError, match="above"):
        sweep(robot, np.zeros((1, 3)), relative=True, params_grid=grid, scheduler="process")
    f = tmp_path / "sweep.toml"
    f.write_text("".join(f'[[origin]]\njoint = "Joint{j}"\nxyz = {k}\nvalues = '
                         f'{[float(x) for x in np.linspace(0, 0.01, 10)]}\n'
                         for j in (1, 2, 3, 4) for k in (0, 1)))  # 10^8 designs
    _one_line(_cli("design", "--sweep", str(f), "--box", "0", "0", "0", "0.1", "0.1", "0.1",
                   "--cap", "0", "0", "0", "0.1", "30", "--single-process", "--out",
                   str(tmp_path / "d.parquet")), "100000000 combinations")


class _Listener:
    """A TCP listener on 127.0.0.1 that accepts and then either says nothing or answers as
    an HTTP server would."""

    def __init__(self, reply: bytes | None):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.reply = reply
        self.conns: list[socket.socket] = []
        self.t = threading.Thread(target=self._serve, daemon=True)
        self.t.start()

    @property
    def address(self) -> str:
        return f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"

    def _serve(self) -> None:
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(c)
            if self.reply is not None:
                c.sendall(self.reply)

    def close(self) -> None:
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.mark.parametrize("reply, words", [
    (None, "sent nothing"),
    (b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n", "not a Dask handshake")])
def test_scheduler_that_is_not_dask_is_refused_within_the_timeout(reply, words, tmp_path):
    pytest.importorskip("distributed")
    srv = _Listener(reply)
    try:
        with pytest.raises(StudyError, match=words):
            probe_scheduler(srv.address, 1.0)
        line = _one_line(_cli("workspace", "--n", "1024", "--block", "1024", "--scheduler",
                              srv.address, "--timeout", "1", "--out", str(tmp_path / "W"),
                              "--no-figures"), "not a Dask scheduler")
        assert words in line
    finally:
        srv.close()


def test_a_real_scheduler_passes_the_probe():
    distributed = pytest.importorskip("distributed")
    import logging

    with distributed.LocalCluster(n_workers=0, dashboard_address=None,
                                  silence_logs=logging.CRITICAL) as c:
        probe_scheduler(c.scheduler_address, 10.0)


# ---------------------------------------------------------------- recipes as data
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, robot) -> Path:
    d = tmp_path_factory.mktemp("run") / "R"
    res = rcmarm.sim.simulate(robot, robot.home, robot.fk(robot.home)[-1], max_time=0.02)
    res.save(d)
    return d


TAMPER = [
    (lambda r: r["model"].__setitem__("files", ["a", "b"]), "model.files"),
    (lambda r: r.__setitem__("q0", "abc"), "q0"),
    (lambda r: r.__setitem__("q0", [0.0, 1.0]), "q0 has 2 values"),
    (lambda r: r.__setitem__("target", "abc"), "target"),
    (lambda r: r.__setitem__("target", [[1, 2], [3, 4]]), "target"),
    (lambda r: r.__setitem__("seed", -1), "seed"),
    (lambda r: r.__setitem__("seed", "x"), "seed"),
    (lambda r: r.__setitem__("max_time", "10"), "max_time"),
    (lambda r: r.__setitem__("log_every", 0), "log_every"),
    (lambda r: r.__setitem__("latency", 1.5), "latency"),
    (lambda r: r.__setitem__("noise", [-1.0]), "noise"),
    (lambda r: r.__setitem__("controller", "x"), "controller"),
    (lambda r: r["controller"].__setitem__("params", [1]), "controller.params"),
    (lambda r: r["controller"].__setitem__("class", "TaskPriority") or
     r["controller"].__setitem__("stack", "rcm, pose"), "controller.stack"),
]


@pytest.mark.parametrize("tamper, field", TAMPER)
def test_a_tampered_recipe_is_refused_naming_the_field(run_dir, tmp_path, tamper, field):
    d = tmp_path / "R"
    shutil.copytree(run_dir, d)
    s = json.loads((d / "summary.json").read_text())
    tamper(s["recipe"])
    (d / "summary.json").write_text(json.dumps(s))
    with pytest.raises(RerunError, match=field.replace(".", r"\.")):
        rerun(d)
    _one_line(_cli("rerun", str(d)), field)


def test_two_bad_fields_are_both_named(run_dir, tmp_path):
    d = tmp_path / "R"
    shutil.copytree(run_dir, d)
    s = json.loads((d / "summary.json").read_text())
    s["recipe"]["q0"], s["recipe"]["seed"] = "abc", -3
    (d / "summary.json").write_text(json.dumps(s))
    with pytest.raises(RerunError, match="q0.*seed"):
        rerun(d)


@pytest.mark.parametrize("seed", ["-1", "abc", "1e3", str(1 << 64)])
def test_a_malformed_seed_is_a_usage_error(seed, tmp_path):
    _one_line(_cli("simulate", "--offset", "0.01", "0", "0", "--noise", "0.001", "--seed",
                   seed, "--max-time", "0.01", "--no-plots", "--out", str(tmp_path / "R")),
              "seed")


def test_simulate_refuses_a_negative_seed(robot):
    with pytest.raises(ControlError, match="seed"):
        rcmarm.sim.simulate(robot, robot.home, robot.fk(robot.home)[-1], max_time=0.01,
                            noise=0.001, seed=-1)
