"""Sweeps (issue #15.4): targets x controllers x parameter sets in parallel processes into one
Parquet table; each row equals the run simulated on its own; the same table from one process
and from a local Dask cluster of two workers; run order, refused targets, the CLI and bad
input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rcmarm.cli import main
from rcmarm.control import ResolvedRatesParams, make_controller
from rcmarm.exceptions import ControlError
from rcmarm.sim import load_sweep, simulate, sweep

pq = pytest.importorskip("pyarrow.parquet")


def _offsets(k=4, seed=0):
    return np.random.default_rng(seed).uniform(-0.02, 0.02, (k, 3))


def test_rows_equal_single_runs(arm_v1):
    off = _offsets(3)
    res = sweep(arm_v1, off, relative=True, controllers=["spherical", "full"],
                params_grid={"v_max": [0.02, 0.05], "p_eps": [1e-4]}, scheduler="process",
                progress=False, max_time=5.0)
    assert len(res) == 3 * 2 * 2
    c = res.columns
    assert c["run"] == list(range(12))
    # targets vary slowest, then controllers, then the parameter sets
    assert c["target"] == [t for t in range(3) for _ in range(4)]
    assert c["controller"] == ["spherical", "spherical", "full", "full"] * 3
    assert c["v_max"] == [0.02, 0.05] * 6 and c["p_eps"] == [1e-4] * 12
    for run in (0, 7, 11):
        t, mode, v = c["target"][run], c["controller"][run], c["v_max"][run]
        ctrl = make_controller(mode, ResolvedRatesParams(v_max=v, p_eps=1e-4), robot=arm_v1)
        X = arm_v1.pose(arm_v1.home, ctrl.frame(arm_v1)).copy()
        X[:3, 3] += off[t]
        r = simulate(arm_v1, None, X, controller=ctrl, max_time=5.0)
        assert c["status"][run] == r.status and c["steps"][run] == r.steps
        assert c["final_position_error"][run] == r.final_position_error
        assert c["rcm_drift"][run] == r.rcm_drift
        assert c["min_sigma"][run] == float(np.min(r.sigma_min))
        np.testing.assert_array_equal([c["tx"][run], c["ty"][run], c["tz"][run]], X[:3, 3])
    assert all(s == "converged" for s in c["status"])
    # the slower speed limit takes longer to the same target
    assert all(c["steps"][k] > c["steps"][k + 1] for k in range(0, 12, 2))


def test_two_workers_write_the_same_parquet(arm_v1, tmp_path):
    off = _offsets(5, seed=1)
    kw = dict(relative=True, controllers={"rr": "spherical",
                                          "tp": {"mode": "full", "stack": "rcm,position"}},
              params_grid={"v_max": [0.03]}, progress=False, max_time=4.0, runs_per_task=3)
    a = sweep(arm_v1, off, scheduler="process", out=tmp_path / "a.parquet", **kw)
    b = sweep(arm_v1, off, workers=2, out=tmp_path / "b.parquet", **kw)
    assert a.columns == b.columns
    ta, tb = pq.read_table(tmp_path / "a.parquet"), pq.read_table(tmp_path / "b.parquet")
    assert ta.equals(tb) and ta.num_rows == 10
    meta = json.loads(ta.schema.metadata[b"rcmarm"])
    assert meta["controllers"] == ["rr", "tp"] and meta["params_grid"] == {"v_max": [0.03]}
    assert len(meta["model_hash"]) == 64 and meta["relative"] is True
    back = load_sweep(tmp_path / "b.parquet")
    assert back.columns == b.columns and back.meta == b.meta
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet", "b.parquet"]


def test_absolute_poses_and_a_refused_target(arm_v1):
    X0 = arm_v1.pose(arm_v1.home, arm_v1.arm.eef_frame)
    X1 = X0.copy()
    X1[:3, 3] += [0.01, 0.0, -0.01]
    rcm = arm_v1.pose(arm_v1.home, arm_v1.arm.rcm_frame)
    X2 = X0.copy()
    X2[:3, 3] = rcm[:3, 3]  # at the RCM point: refused, nothing moved
    res = sweep(arm_v1, np.stack([X1, X2]), scheduler="process", progress=False, max_time=3.0)
    assert res.columns["status"] == ["converged", "refused"]
    assert res.columns["steps"][1] == 0 and res.counts() == {"converged": 1, "refused": 1}


def test_psm_sweep(psm):
    res = sweep(psm, _offsets(3, seed=2) * 0.5, relative=True, controllers=["spherical"],
                scheduler="process", progress=False, max_time=5.0)
    assert len(res) == 3 and all(s == "converged" for s in res.columns["status"])
    assert max(res.columns["rcm_drift"]) < 1e-9


@pytest.mark.parametrize("kw, msg", [
    ({"targets": np.zeros((2, 2))}, "targets must be"),
    ({"targets": np.full((1, 3), np.nan)}, "finite"),
    ({"controllers": ["warp"]}, "unknown control mode"),
    ({"controllers": []}, "at least one"),
    ({"params_grid": {"speed": [1.0]}}, "unknown controller parameter"),
    ({"params_grid": {"v_max": []}}, "non-empty list"),
    ({"params_grid": {"v_max": [-1.0]}}, "v_max must be > 0"),
    ({"q0": [9.0] * 11}, "outside the joint limits"),
])
def test_bad_input(arm_v1, kw, msg):
    args = {"targets": np.zeros((1, 3)), "relative": True, "scheduler": "process",
            "progress": False, **kw}
    with pytest.raises((ControlError, ValueError), match=msg):
        sweep(arm_v1, **args)


def test_cli_sweep(tmp_path, capsys):
    (tmp_path / "off.txt").write_text("# dx dy dz\n0.01 0 -0.01\n0 0.01 0.005\n")
    out = tmp_path / "t.parquet"
    rc = main(["sweep", "--offsets", str(tmp_path / "off.txt"), "--modes", "spherical,full",
               "--grid", "v_max=0.02,0.05", "--out", str(out), "--single-process",
               "--max-time", "4", "--json"])
    o, e = capsys.readouterr()
    assert rc == 0, e
    assert e == ""  # no progress bar when stderr is not a terminal
    s = json.loads(o)
    assert s["runs"] == 8 and s["statuses"] == {"converged": 8}
    t = pq.read_table(out)
    assert t.num_rows == 8 and "v_max" in t.column_names and "status" in t.column_names
    rc = main(["sweep", "--random-offsets", "6", "0.02", "--out", str(tmp_path / "r.parquet"),
               "--workers", "2", "--max-time", "3", "--no-progress"])
    o, e = capsys.readouterr()
    assert rc == 0, e and "6 runs" in o
    for argv, msg in ((["--random-offsets", "0", "0.02"], "K from 1 to"),
                      (["--offsets", str(tmp_path / "off.txt"), "--grid", "v_max"], "NAME=V1"),
                      (["--random-offsets", "2", "0.02", "--modes", "x"], "unknown control"),
                      ([], "exactly one of --offsets")):
        rc = main(["sweep", *argv, "--out", str(tmp_path / "x.parquet"), "--single-process"])
        o, e = capsys.readouterr()
        assert rc == 2 and len(e.strip().splitlines()) == 1 and msg in e, e
    rc = main(["sweep", "--random-offsets", "2", "0.02", "--out", str(tmp_path / "x.csv")])
    assert rc == 2 and ".parquet" in capsys.readouterr().err
