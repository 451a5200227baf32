"""Verified study stores (issue #23.2): a store with one chunk deleted, substituted (another
study's), truncated or with a flipped byte, or with a forged ``blocks`` attribute, is refused
on load, resume and merge, naming the chunk; the sample counts must add up
(``count.sum() + outside == n_samples``); the CLI says so in one line (exit 2)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rcmarm import StoreIntegrityError, load_robot
from rcmarm.study import load_ports, load_workspace, merge_workspaces, ports, workspace
from rcmarm.study.workspace import WorkspaceMap

pytest.importorskip("zarr")

KW = dict(n=8192, block=4096, resolution=0.004, scheduler="process", threads=1)


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    d = tmp_path_factory.mktemp("stores")
    robot = load_robot()
    workspace(robot, **KW, store=d / "full.zarr")
    workspace(robot, **KW, blocks=[0], store=d / "a.zarr")
    workspace(robot, **KW, blocks=[1], store=d / "b.zarr")
    workspace(robot, **{**KW, "seed": 1}, store=d / "other.zarr")
    return robot, d


def _busiest_chunk(store: Path) -> Path:
    """The count chunk file holding the most data (one with samples in it)."""
    files = [p for p in (store / "count" / "c").rglob("*") if p.is_file()]
    assert len(files) > 1  # the test needs a grid of several chunks
    return max(files, key=lambda p: p.stat().st_size)


def _key(chunk: Path, store: Path) -> str:
    return "count[" + ",".join(chunk.relative_to(store / "count" / "c").parts) + "]"


def _damage(how: str, store: Path, other: Path) -> str:
    c = _busiest_chunk(store)
    key = _key(c, store)
    if how == "deleted":
        c.unlink()
    elif how == "truncated":
        c.write_bytes(c.read_bytes()[: c.stat().st_size // 2])
    elif how == "substituted":
        src = other / c.relative_to(store)
        assert src.exists() and src.read_bytes() != c.read_bytes()
        shutil.copyfile(src, c)
    elif how == "flipped":
        b = bytearray(c.read_bytes())
        b[len(b) // 2] ^= 0x10
        c.write_bytes(bytes(b))
    return key


@pytest.mark.parametrize("how", ["deleted", "truncated", "substituted", "flipped"])
def test_a_damaged_chunk_is_refused_on_load_resume_and_merge(how, stores, tmp_path):
    robot, d = stores
    a = tmp_path / "a.zarr"
    shutil.copytree(d / "a.zarr", a)
    key = _damage(how, a, d / "other.zarr")
    with pytest.raises(StoreIntegrityError, match=key.replace("[", r"\[")) as e:
        load_workspace(a)
    assert e.value.block == key and "\n" not in str(e.value)
    with pytest.raises(StoreIntegrityError, match=key.replace("[", r"\[")):
        workspace(robot, **KW, store=a)  # resume
    with pytest.raises(StoreIntegrityError, match=key.replace("[", r"\[")):
        merge_workspaces([a, d / "b.zarr"])
    # the undamaged ones still load, resume and merge
    assert merge_workspaces([d / "a.zarr", d / "b.zarr"]).equal(load_workspace(d / "full.zarr"))


def test_a_forged_blocks_attribute_is_refused(stores, tmp_path):
    robot, d = stores
    a = tmp_path / "a.zarr"
    shutil.copytree(d / "a.zarr", a)
    meta = json.loads((a / "zarr.json").read_text())
    meta["attributes"]["blocks"] = {"0": 4096, "1": 4096}  # claims block 1 done: never run
    meta["attributes"]["n_samples"] = 8192
    (a / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(StoreIntegrityError, match="attributes"):
        workspace(robot, **KW, store=a)
    with pytest.raises(StoreIntegrityError, match="attributes"):
        load_workspace(a)


def test_the_sample_counts_must_add_up(stores):
    _, d = stores
    m = load_workspace(d / "a.zarr")
    assert int(m.count.sum()) + m.outside == m.n_samples == 4096
    lying = WorkspaceMap(m.count, m.cells, m.sigma_min, m.margin,
                         {**m.meta, "n_samples": 8192, "blocks": {"0": 4096, "2": 4096}})
    with pytest.raises(StoreIntegrityError, match="n_samples = 8192"):
        lying.check()
    with pytest.raises(StoreIntegrityError, match="claims n_samples"):
        merge_workspaces([lying, load_workspace(d / "b.zarr")])
    big = WorkspaceMap(m.count, m.cells, m.sigma_min, m.margin,
                       {**m.meta, "blocks": {"0": 5000}, "n_samples": 5000})
    with pytest.raises(StoreIntegrityError, match="block 0 claims 5000"):
        big.check()


def test_a_damaged_port_store_is_refused(tmp_path):
    robot = load_robot()
    c = robot.pose(robot.home, "rcm")[:3, 3] + [0, 0, -0.12]
    P = np.array([c + [0, 0, 0.1], c + [0.02, 0, 0.1]])
    N = np.array([[0, 0, 1.0], [0, 0, 1.0]])
    s = tmp_path / "p.zarr"
    ports(robot, np.array([c]), P, N, n_samples=2048, scheduler="process", store=s)
    load_ports(s)
    f = s / "x" / "c" / "0"  # the ports' x: not zero, so written
    f.unlink()
    with pytest.raises(StoreIntegrityError, match=r"chunk x\[0\] is missing"):
        load_ports(s)


def test_the_cli_refuses_a_flipped_byte_in_one_line(stores, tmp_path):
    _, d = stores
    out = tmp_path / "W"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2] / "src"))
    argv = [sys.executable, "-m", "rcmarm.cli", "workspace", "--n", "8192", "--block", "4096",
            "--resolution", "0.004", "--single-process", "--no-progress", "--no-figures",
            "--out", str(out)]
    assert subprocess.run(argv, env=env, capture_output=True, timeout=600).returncode == 0
    key = _damage("flipped", out / "workspace.zarr", d / "other.zarr")
    r = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and lines[0].startswith("rcmarm: error: ")
