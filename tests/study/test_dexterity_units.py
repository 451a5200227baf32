"""Unit-consistent dexterity and the workspace map's convergence estimate (issue #23.8).

σ_min of the 6×k [v; ω] Jacobian mixed metres and radians: the same arm in mm ranked
configurations, voxels and ports differently. The studies now use the normalized Jacobian
(rows [v / L; ω], a prismatic column times L, L the insertion joint's travel by default), so
the same arm with every length ×1000 (and L in mm) gives the same values and rankings, in the
numpy reference and in the compiled fold's lanes (both SIMD builds). Closed forms check the
normalization on simple Jacobians. The workspace map's convergence estimate (each block's
first half against the rest) is checked on a known-answer case: the Cartesian slides of Arm
V1.0 put the tip uniformly in a box, so the voxels reached follow the occupancy law
``E = K (1 - (1 - p)^N)`` in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import kernel_sigma_min, scaled_model
from rcmarm import _core
from rcmarm.study import StudyError, ports, workspace
from rcmarm.study.sampling import (
    default_length_scale,
    jacobian_weights,
    sample_bounds,
    sigma_min,
    tip_frame,
)
from rcmarm.study.workspace import _approach_axis, _Spec

pytest.importorskip("zarr")

MM = 1000.0


@pytest.fixture(scope="module")
def arm_mm():
    return scaled_model(None, MM)


@pytest.fixture
def both_simd():
    best = _core.simd() != "baseline"
    yield [False, True] if best else [False]
    _core._set_simd(True)


def _q(robot, idx, rng, n):
    lo, hi = sample_bounds(robot, idx)
    Q = np.tile(robot.home, (n, 1))
    Q[:, list(idx)] = lo + rng.random((n, len(idx))) * (hi - lo)
    return Q


def _to_mm(robot, Q):
    """The same configurations in the mm model: prismatic joints ×1000."""
    k = np.array([MM if t == "prismatic" else 1.0 for t in robot.joint_types])
    return Q * k


def _spec(robot, idx, L):
    f = tip_frame(robot)
    return _Spec(f, tuple(idx), tuple(float(v) for v in robot.home), "random", 0, 1 << 20,
                 (0.0, 0.0, 0.0), 1.0, (1, 1, 1), True,
                 tuple(float(v) for v in _approach_axis(robot, f)),  # type: ignore[arg-type]
                 997, length_scale=L)


def test_the_default_length_scale_is_the_insertion_travel(arm_v1, psm, arm_mm):
    assert default_length_scale(arm_v1) == pytest.approx(0.25, abs=1e-15)  # -0.1 .. 0.15 m
    i = psm.arm.insertion
    assert default_length_scale(psm) == pytest.approx(psm.upper[i] - psm.lower[i], abs=1e-15)
    assert default_length_scale(arm_mm) == pytest.approx(250.0, rel=1e-14)
    for bad in (0.0, -1.0, math.inf, math.nan, True, "1"):
        with pytest.raises(StudyError, match="length_scale"):
            workspace(arm_v1, n=16, length_scale=bad, scheduler="process", progress=False)


@pytest.mark.parametrize("joints", ["rcm", "all"])
def test_sigma_min_is_the_same_in_mm(arm_v1, arm_mm, rng, both_simd, joints):
    """Per configuration, numpy (LAPACK) and the kernel (one-sided Jacobi, both builds): the
    mm model with L in mm gives the m model's σ_min. The raw [v; ω] Jacobian (L = 1 in each
    unit: what the studies used before) does not, and ranks the configurations differently."""
    idx = arm_v1.arm.spherical if joints == "rcm" else arm_v1.arm.driven
    f = tip_frame(arm_v1)
    Q = _q(arm_v1, idx, rng, 200)
    Qmm = _to_mm(arm_v1, Q)
    L, Lmm = default_length_scale(arm_v1), default_length_scale(arm_mm)
    s_m = sigma_min(arm_v1, Q, f, idx, L)
    s_mm = sigma_min(arm_mm, Qmm, f, idx, Lmm)
    np.testing.assert_allclose(s_mm, s_m, rtol=1e-10)
    assert np.array_equal(np.argsort(s_mm), np.argsort(s_m))
    for simd in both_simd:
        _core._set_simd(simd)
        k_m = kernel_sigma_min(arm_v1, _spec(arm_v1, idx, L), Q)
        k_mm = kernel_sigma_min(arm_mm, _spec(arm_mm, idx, Lmm), Qmm)
        np.testing.assert_allclose(k_m, s_m, rtol=0, atol=1e-14 * s_m.max())
        np.testing.assert_allclose(k_mm, s_m, rtol=1e-10)
    raw_m = sigma_min(arm_v1, Q, f, idx, 1.0)
    raw_mm = sigma_min(arm_mm, Qmm, f, idx, 1.0)
    assert not np.allclose(raw_mm, raw_m, rtol=1e-3)  # the mixed units: the defect
    assert not np.array_equal(np.argsort(raw_mm), np.argsort(raw_m))


def test_closed_forms_of_simple_jacobians(arm_v1, rng, both_simd):
    """The roll joint and the insertion alone: columns [(ω × r) / L; ω] and [u; 0] with ω the
    roll axis (through the roll frame's origin), r the tip from it and u the insertion
    direction (from the frames and a difference of FK, not the Jacobian code); σ_min² of the
    2×2 Gram matrix [[a, c], [c, b]] is (a + b)/2 - sqrt(((a - b)/2)² + c²), a = |ω × r|²/L² + 1,
    b = 1, c = (ω × r)·u / L. The insertion alone: σ_min = 1 for any L. The three Cartesian
    slides (orthogonal unit axes): 1."""
    arm = arm_v1.arm
    f = tip_frame(arm_v1)
    idx = (arm.roll, arm.insertion)
    Q = _q(arm_v1, arm.spherical, rng, 30)
    for L in (0.25, 0.04, 3.0):
        want = []
        for q in Q:
            X = arm_v1.fk(q)
            w = X[arm.car_frame, :3, :3] @ arm.roll_axis
            v = np.cross(w, X[f, :3, 3] - X[arm.car_frame, :3, 3])
            dq = np.zeros(arm_v1.n)
            dq[arm.insertion] = 1e-3
            u = (arm_v1.fk(q + dq)[f, :3, 3] - arm_v1.fk(q - dq)[f, :3, 3]) / 2e-3
            a, b, c = v @ v / L**2 + 1.0, u @ u, (v @ u) / L
            want.append(math.sqrt((a + b) / 2 - math.sqrt(((a - b) / 2) ** 2 + c * c)))
        want_a = np.array(want)
        np.testing.assert_allclose(sigma_min(arm_v1, Q, f, idx, L), want_a, rtol=1e-9)
        for simd in both_simd:
            _core._set_simd(simd)
            np.testing.assert_allclose(kernel_sigma_min(arm_v1, _spec(arm_v1, idx, L), Q),
                                       want_a, rtol=1e-9)
        np.testing.assert_allclose(sigma_min(arm_v1, Q, f, (arm.insertion,), L), 1.0,
                                   rtol=1e-12)
        np.testing.assert_allclose(sigma_min(arm_v1, Q, f, (0, 1, 2), L), 1.0, rtol=1e-12)
    lin, ang = jacobian_weights(arm_v1, idx, 0.25)
    assert lin == (4.0, 1.0) and ang == (1.0, 0.25)  # revolute: 1/L, 1; prismatic: 1, L


def _bounds_mm(b):
    return None if b is None else np.asarray(b) * MM


@pytest.mark.parametrize("fold", ["compiled", "numpy"])
def test_a_workspace_map_is_the_same_in_mm(arm_v1, arm_mm, fold):
    """The map of the mm model (voxels of 20 mm, bounds in mm, L in mm): the same counts, the
    same σ_min per voxel, the same summary numbers and voxel ranking by σ_min; L recorded."""
    kw = dict(n=4096, block=2048, joints="rcm", sampler="random", seed=3,
              scheduler="process", progress=False, fold=fold)
    m = workspace(arm_v1, resolution=0.02, **kw)
    b = np.array([m.origin + 1e-7, m.origin + np.array(m.shape) * 0.02 - 0.01])
    m = workspace(arm_v1, resolution=0.02, bounds=b, **kw)
    mm = workspace(arm_mm, resolution=20.0, bounds=_bounds_mm(b), **kw)
    assert m.meta["length_scale"] == pytest.approx(0.25) and mm.length_scale == pytest.approx(250)
    assert m.summary()["length_scale"] == m.length_scale
    assert m.meta["length_scale_rule"] == "insertion joint travel"
    np.testing.assert_array_equal(mm.count, m.count)
    np.testing.assert_array_equal(mm.cells, m.cells)
    np.testing.assert_allclose(mm.sigma_min, m.sigma_min, rtol=1e-9)
    r = m.reachable
    order = np.argsort(m.sigma_min[r])  # the voxels ranked by σ_min: the same in mm (to ties)
    assert np.all(np.diff(mm.sigma_min[r][order]) >= -1e-9 * float(m.sigma_min.max()))
    s, smm = m.summary(), mm.summary()
    for k in ("voxels_reached", "mean_direction_fraction", "mean_sigma_min", "max_sigma_min"):
        assert smm[k] == pytest.approx(s[k], rel=1e-9), k
    for k in ("voxels_reached", "mean_direction_fraction", "mean_sigma_min"):
        for e in ("value", "gain", "spread"):
            assert smm["convergence"][k][e] == pytest.approx(s["convergence"][k][e], rel=1e-9,
                                                             abs=1e-12)
    given = workspace(arm_v1, resolution=0.02, bounds=b, length_scale=0.5, **kw)
    assert given.meta["length_scale"] == 0.5 and given.meta["length_scale_rule"] == "given"
    assert not np.allclose(given.sigma_min[r], m.sigma_min[r])


def test_a_port_ranking_is_the_same_in_mm():
    """The dVRK PSM (placed on each port: no set-up solve) in m and in mm: the same ranking,
    coverage and worst σ_min per port; L in the study's metadata."""
    from rcmarm.study import Ellipsoid, sphere_ports

    psm, psm_mm = scaled_model("dvrk_psm_classic", 1.0), scaled_model("dvrk_psm_classic", MM)
    c = psm.pose(psm.home, psm.arm.rcm_frame)[:3, 3] + np.array([0.0, 0.0, -0.1])
    P, N = sphere_ports(c, 0.1, math.radians(50), n_ring=4, n_rings=2)
    kw = dict(n_targets=120, n_samples=1 << 12, scheduler="process", progress=False,
              min_dexterity=0.0)
    st = ports(psm, Ellipsoid(tuple(c), (0.03, 0.03, 0.02)), P, N, radius=0.01, **kw)
    st_mm = ports(psm_mm, Ellipsoid(tuple(c * MM), (30.0, 30.0, 20.0)), P * MM, N,
                  radius=10.0, **kw)
    assert st.meta["length_scale"] == pytest.approx(0.24)
    assert st_mm.meta["length_scale"] == pytest.approx(240.0)
    t, tm = st.table, st_mm.table
    np.testing.assert_array_equal(tm["rank"], t["rank"])
    np.testing.assert_array_equal(tm["coverage"], t["coverage"])
    assert t["worst_sigma_min"].max() > 0
    np.testing.assert_allclose(tm["worst_sigma_min"], t["worst_sigma_min"], rtol=1e-9)


# ---------------------------------------------------------------- convergence, known answer
RES = 0.04
K = (10, 10, 6)  # voxels of the grid, all inside the slides' box


def _slides_map(arm_v1, n, seed):
    """The tip moved by the three Cartesian slides alone (orthogonal, along x, y, z: the tip
    is uniform in a 0.6 x 0.6 x 0.4 m box) on a grid of K voxels wholly inside the box: each
    voxel is hit by a sample with probability p = RES³ / 0.144 (the rest fall outside)."""
    p0 = arm_v1.pose(arm_v1.home, tip_frame(arm_v1))[:3, 3]
    lo = p0 + np.array([-0.3, -0.3, -0.2])
    origin = (np.ceil(lo / RES) + 1) * RES
    b = np.array([origin + 1e-6 * RES, origin + (np.array(K) - 0.5) * RES])
    m = workspace(arm_v1, n=n, block=1024, resolution=RES, bounds=b,
                  joints=["Joint1", "Joint2", "Joint3"], sampler="random", seed=seed,
                  scheduler="process", progress=False)
    assert m.shape == K and np.allclose(m.origin, origin)
    return m, RES**3 / (0.6 * 0.6 * 0.4)


def test_the_convergence_estimate_on_a_known_answer(arm_v1):
    """Voxels reached after N uniform samples: E = V (1 - (1 - p)^N) of V = 600 voxels, each
    half's likewise with N/2; the true shortfall V - reached lies in [0, gain] once the map is
    sampled densely (N p >= 2 ln 2: the last doubling adds more than remains), not before.
    The direction share (one approach direction: 1/54) and σ_min (orthogonal unit slides: 1)
    are exact at any N, so their gain and spread are 0."""
    V = math.prod(K)
    for seed in range(3):
        m, p = _slides_map(arm_v1, 8192, seed)  # N p = 3.6
        c = m.convergence()
        n = m.n_samples
        assert c["n_half"] == [n // 2, n // 2]
        e_full = V * (1 - (1 - p) ** n)
        e_half = V * (1 - (1 - p) ** (n // 2))
        sd = math.sqrt(V * 0.25)  # a bound of the occupancy's standard deviation
        vr = c["voxels_reached"]
        assert abs(vr["value"] - e_full) < 4 * sd
        assert abs(vr["half_a"] - e_half) < 4 * sd and abs(vr["half_b"] - e_half) < 4 * sd
        assert abs(vr["gain"] - (e_full - e_half)) < 4 * sd
        assert vr["spread"] < 6 * sd
        short = V - vr["value"]  # the true error: every voxel of the grid is reachable
        assert 0 <= short <= vr["gain"], (short, vr)
        assert c["mean_direction_fraction"]["value"] == pytest.approx(1 / 54, abs=1e-15)
        assert c["mean_direction_fraction"]["gain"] == pytest.approx(0.0, abs=1e-15)
        assert c["mean_sigma_min"]["value"] == pytest.approx(1.0, abs=1e-12)
        assert abs(c["mean_sigma_min"]["gain"]) < 1e-12
        assert c["mean_sigma_min"]["spread"] < 1e-12
    m, p = _slides_map(arm_v1, 1024, 0)  # N p = 0.46: sparse; the gain underestimates
    vr = m.convergence()["voxels_reached"]
    assert V - vr["value"] > vr["gain"] > 0


def test_the_halves_add_up_for_any_worker_count_and_merge(arm_v1, tmp_path):
    """The halves are each block's first half and the rest: the same map bit for bit on one
    thread, two threads (the chunk across the half split) and merged from two machines'
    blocks; a store keeps them and refuses halves that do not add up."""
    from rcmarm.exceptions import StoreIntegrityError
    from rcmarm.study import load_workspace, merge_workspaces

    kw = dict(n=3 * 2048 + 77, block=2048, resolution=0.02, seed=4, scheduler="process",
              progress=False, chunk=300)
    one = workspace(arm_v1, threads=1, **kw)
    two = workspace(arm_v1, threads=2, **kw)
    assert one.equal(two)
    a = workspace(arm_v1, blocks=[0, 2], **kw)
    b = workspace(arm_v1, blocks=[1, 3], **kw)
    assert merge_workspaces([a, b]).equal(one)
    n_a = 3 * 1024 + 77 // 2
    assert one.convergence()["n_half"] == [n_a, kw["n"] - n_a]
    assert int(one.halves["count_a"].sum()) <= n_a
    one.save(tmp_path / "w.zarr")
    back = load_workspace(tmp_path / "w.zarr")
    assert back.equal(one) and back.convergence() == one.convergence()
    bad = type(one)(one.count, one.cells, one.sigma_min, one.margin, dict(one.meta),
                    {**one.halves, "cells_b": np.zeros_like(one.cells)})
    with pytest.raises(StoreIntegrityError, match="halves"):
        bad.check()


def test_the_cli_prints_the_estimate_and_records_l(tmp_path, capsys):
    """``rcmarm workspace`` prints the convergence estimate and L; summary.json and the store
    hold them; ``--length-scale`` is recorded as given; the port table's CSV carries L."""
    import csv
    import json

    from rcmarm.cli import main
    from rcmarm.study import load_workspace

    ws = ["workspace", "--n", "4096", "--block", "2048", "--resolution", "0.02",
          "--single-process", "--no-progress", "--no-figures"]
    assert main([*ws, "--out", str(tmp_path / "w")]) == 0
    out = capsys.readouterr().out
    assert "convergence (each half 2,048 / 2,048 samples" in out
    assert "voxels reached" in out and "mean sigma_min" in out and "L = 0.25 m" in out
    summary = json.loads((tmp_path / "w" / "summary.json").read_text())
    m = load_workspace(tmp_path / "w" / "workspace.zarr")
    assert summary["convergence"] == m.convergence()
    assert summary["length_scale"] == m.meta["length_scale"] == pytest.approx(0.25)
    vr = summary["convergence"]["voxels_reached"]
    assert vr["value"] == summary["voxels_reached"]
    assert vr["gain"] == vr["value"] - (vr["half_a"] + vr["half_b"]) / 2
    assert main([*ws, "--out", str(tmp_path / "w2"), "--length-scale", "0.1"]) == 0
    capsys.readouterr()
    m2 = load_workspace(tmp_path / "w2" / "workspace.zarr")
    assert m2.meta["length_scale"] == 0.1 and m2.meta["length_scale_rule"] == "given"
    assert main(["ports", "--out", str(tmp_path / "p"), "--ellipsoid", "0.7136", "0", "-0.994",
                 "0.025", "0.025", "0.015", "--cap", "0.7136", "0", "-0.994", "0.10", "60",
                 "--rings", "1", "--ring-size", "2", "--samples", "1024", "--n-targets", "50",
                 "--single-process", "--no-progress", "--no-figures"]) == 0
    assert "L = 0.25 m" in capsys.readouterr().out
    with open(tmp_path / "p" / "ports.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows and all(float(r["length_scale"]) == pytest.approx(0.25) for r in rows)
