"""Workspace maps (issue #14.1, #14.3): the voxel grid against an independent computation
(scipy's Sobol drawn here, Pinocchio FK, numpy-reference Jacobians), its invariants, the Zarr
store (metadata, resume, merge), identical maps from one process and from a local Dask cluster
of two workers, and bad input."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import PinRef, load_model
from rcmarm.study import StudyError, load_workspace, merge_workspaces, workspace
from rcmarm.study.sampling import N_CELLS, direction_cell, direction_cells, popcount

pytest.importorskip("zarr")


def _independent_samples(robot, idx, q_fixed, seed, block, n, sampler):
    """Block ``block`` as the documentation defines it, drawn here with scipy/numpy directly."""
    from scipy.stats import qmc

    lo = np.array([robot.lower[i] if math.isfinite(robot.lower[i]) else -math.pi for i in idx])
    hi = np.array([robot.upper[i] if math.isfinite(robot.upper[i]) else math.pi for i in idx])
    if sampler == "sobol":
        gen = qmc.Sobol(len(idx), scramble=True, seed=np.random.default_rng([seed, block]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            u = gen.random(n)
    else:  # drawn in chunks of 1000 rows by the study: the same stream
        u = np.random.default_rng([seed, block]).random((n, len(idx)))
    Q = np.tile(q_fixed, (n, 1))
    Q[:, list(idx)] = lo + u * (hi - lo)
    return Q


def _cube_cell(d):
    """The documented equal-angle cube-map cell, one direction at a time."""
    out = []
    for v in d:
        ax = int(np.argmax(np.abs(v)))
        face = 2 * ax + (1 if v[ax] < 0 else 0)
        o = [i for i in range(3) if i != ax]
        ij = [min(int((math.atan(v[i] / abs(v[ax])) / (math.pi / 4) + 1) * 1.5), 2) for i in o]
        out.append(9 * face + 3 * ij[0] + ij[1])
    return np.array(out)


@pytest.mark.parametrize("name, sampler", [("arm_v1", "sobol"), ("psm", "sobol"),
                                           ("arm_v1", "random")])
def test_grid_matches_pinocchio_oracle(name, sampler):
    robot = load_model(name)
    arm = robot.arm
    n, block = 3000, 2048  # two blocks, the second partial
    m = workspace(robot, n=n, block=block, resolution=0.01, scheduler="process", seed=3,
                  progress=False, sampler=sampler, chunk=1000 if sampler == "random" else 512)
    idx = list(arm.spherical)
    Q = np.vstack([_independent_samples(robot, idx, robot.home, 3, 0, 2048, sampler),
                   _independent_samples(robot, idx, robot.home, 3, 1, n - 2048, sampler)])
    pin = PinRef(robot)
    tip = robot.frame_names[arm.tip_frame]
    X = np.array([pin.poses(robot.q_urdf(q), [tip])[tip] for q in Q])
    ijk = np.floor((X[:, :3, 3] - m.origin) / m.resolution).astype(int)
    assert np.all((ijk >= 0) & (ijk < m.shape))  # the pilot's box holds every tip
    count = np.zeros(m.shape, np.int64)
    np.add.at(count, tuple(ijk.T), 1)
    assert np.array_equal(count, m.count)
    assert m.count.sum() + m.outside == n == m.n_samples
    # approach directions: the tip frame's axis that is the shaft at wrist zero
    Xh = robot.fk(robot.home)
    a_tip = Xh[arm.tip_frame, :3, :3].T @ (Xh[arm.instrument_frame, :3, :3] @ arm.instrument_axis)
    d = X[:, :3, :3] @ a_tip
    cells = np.zeros(m.shape, np.uint64)
    c = _cube_cell(d)
    for k in range(n):
        cells[tuple(ijk[k])] |= np.uint64(1) << np.uint64(c[k])
    assert np.array_equal(cells, m.cells)
    # best sigma_min per voxel from the numpy reference Jacobian
    sig = np.zeros(m.shape)
    for k in range(0, n, 7):  # a subsample: each is a lower bound of its voxel's best
        J = robot.reference.jacobian(Q[k], arm.tip_frame)[:, idx]
        s = np.linalg.svd(J, compute_uv=False)[-1]
        sig[tuple(ijk[k])] = max(sig[tuple(ijk[k])], s)
        assert m.sigma_min[tuple(ijk[k])] >= s - 1e-12
    # margins: the closed form min over joints of min(q - lo, hi - q) / (hi - lo)
    lo, hi = robot.lower[idx], robot.upper[idx]
    mar = np.min(np.minimum(Q[:, idx] - lo, hi - Q[:, idx]) / (hi - lo), axis=1)
    best = np.zeros(m.shape)
    np.maximum.at(best, tuple(ijk.T), mar)
    np.testing.assert_allclose(m.margin, best, atol=1e-12)
    assert np.all((m.margin >= 0) & (m.margin <= 0.5))
    assert np.all(m.sigma_min[m.count == 0] == 0) and np.all(m.cells[m.count == 0] == 0)


def test_direction_cells_cover_the_sphere_evenly(rng):
    d = rng.normal(size=(200_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    share = np.bincount(direction_cell(d), minlength=N_CELLS) / len(d)
    assert share.min() > 0.9 / N_CELLS and share.max() < 1.2 / N_CELLS
    np.testing.assert_array_equal(direction_cell(d[:500]), _cube_cell(d[:500]))
    np.testing.assert_array_equal(direction_cell(direction_cells()), np.arange(N_CELLS))
    np.testing.assert_array_equal(direction_cell(3.0 * d[:100]), direction_cell(d[:100]))
    bits = np.array([0, 1, 2**63 + 5, 2**64 - 1], dtype=np.uint64)
    assert popcount(bits).tolist() == [0, 1, 3, 64]


def test_tips_lie_in_reached_voxels_and_rcm_is_apex(arm_v1):
    m = workspace(arm_v1, n=1 << 14, block=1 << 13, resolution=0.01, sigma=False,
                  scheduler="process", progress=False)
    # the tip never comes above the RCM point by more than the wrist's reach
    rcm = np.asarray(m.meta["rcm_point"])
    np.testing.assert_allclose(rcm, arm_v1.pose(arm_v1.home, "rcm")[:3, 3])
    ijk = np.argwhere(m.reachable)
    z = m.centers(ijk)[:, 2]
    assert z.max() < rcm[2] + 0.05
    # the farthest reach is the insertion at its limit plus the tool beyond the RCM
    far = np.linalg.norm(m.centers(ijk) - rcm, axis=1).max()
    assert 0.1 < far < 0.5


def test_same_map_on_a_local_cluster_of_two_workers(arm_v1):
    kw = dict(n=5 * 4096 + 77, block=4096, resolution=0.01, sampler="random", seed=11,
              progress=False)
    a = workspace(arm_v1, scheduler="process", **kw)
    b = workspace(arm_v1, workers=2, **kw)
    assert a.equal(b) and a.count.sum() > 0


def test_store_metadata_resume_and_merge(arm_v1, tmp_path):
    kw = dict(n=4 * 2048, block=2048, resolution=0.01, seed=5, scheduler="process",
              progress=False)
    full = workspace(arm_v1, **kw)
    # a store: metadata, and the arrays back bit for bit
    s = tmp_path / "ws.zarr"
    part = workspace(arm_v1, blocks=[0, 2], store=s, **kw)
    meta = load_workspace(s).meta
    assert meta["model_hash"] == full.meta["model_hash"] and len(meta["model_hash"]) == 64
    assert (meta["sampler"], meta["seed"], meta["n_samples"], meta["block"]) == \
        ("random", 5, 2 * 2048, 2048)
    assert meta["blocks"] == {"0": 2048, "2": 2048}
    assert load_workspace(s).equal(part)
    # resumed: the blocks in the store are not run again, the result is the one-shot map
    resumed = workspace(arm_v1, store=s, **kw)
    assert resumed.equal(full) and load_workspace(s).equal(full)
    # merged: two machines' shares
    a = workspace(arm_v1, blocks=[0, 1], **kw)
    b = workspace(arm_v1, blocks=[2, 3], **kw)
    assert merge_workspaces([a, b]).equal(full)
    with pytest.raises(StudyError, match="both hold block"):
        a.merge(a)
    other = workspace(arm_v1, **{**kw, "seed": 6, "n": 2048})
    with pytest.raises(StudyError, match="seed differ"):
        a.merge(other)
    # a store of another study is not overwritten
    with pytest.raises(StudyError, match="another study"):
        workspace(arm_v1, store=s, **{**kw, "seed": 6})
    # checkpoints after every block (checkpoint=0): the same store at the end
    ck = workspace(arm_v1, store=tmp_path / "ck.zarr", checkpoint=0.0, **kw)
    assert ck.equal(full) and load_workspace(tmp_path / "ck.zarr").equal(full)
    # no temporary folders left beside the stores
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.zarr", "ws.zarr"]


def test_model_hash_tracks_the_model(arm_v1, psm):
    from rcmarm.study.sampling import model_hash

    assert model_hash(arm_v1) == model_hash(rcmarm.load_robot())
    assert model_hash(arm_v1) != model_hash(psm)


def test_ecm_and_cartesian_joints(arm_v1):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)  # its meshes are not bundled
        ecm = rcmarm.load_robot("dvrk_ecm_classic")
    m = workspace(ecm, n=4096, block=4096, resolution=0.01, scheduler="process", progress=False)
    assert m.count.sum() + m.outside == 4096 and m.reachable.sum() > 50
    m_all = workspace(arm_v1, n=4096, block=4096, resolution=0.02, joints="all",
                      scheduler="process", progress=False, sigma=False)
    m_rcm = workspace(arm_v1, n=4096, block=4096, resolution=0.02, scheduler="process",
                      progress=False, sigma=False)
    # the Cartesian slides (x, y: +-0.3 m) carry the RCM arm's reach with them
    ext_all = np.ptp(m_all.centers(np.argwhere(m_all.reachable)), axis=0)
    ext_rcm = np.ptp(m_rcm.centers(np.argwhere(m_rcm.reachable)), axis=0)
    assert np.all(ext_all[:2] > ext_rcm[:2] + 0.45)


@pytest.mark.parametrize("kw, msg", [
    ({"n": 0}, "n must be"), ({"n": 2.5}, "n must be"), ({"resolution": -1}, "resolution"),
    ({"resolution": math.nan}, "resolution"), ({"sampler": "halton"}, "unknown sampler"),
    ({"block": 1000}, "power of two"), ({"bounds": [[0, 0, 0], [0, 1, 1]]}, "bounds"),
    ({"joints": "wrist"}, "joints must"), ({"joints": ["nope"]}, "unknown joint"),
    ({"blocks": [5]}, "blocks must"), ({"resolution": 1e-5}, "exceeds"),
    ({"q": [9.0] * 11}, "outside the joint limits"), ({"workers": 0}, "workers"),
    ({"scheduler": "nowhere"}, "scheduler must"),
])
def test_bad_input(arm_v1, kw, msg):
    args = {"n": 1024, "block": 1024, "scheduler": "process", "progress": False, **kw}
    with pytest.raises(StudyError, match=msg):
        workspace(arm_v1, **args)


def test_needs_an_arm_description():
    from helpers import PSM_URDF

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bare = rcmarm.load_robot(PSM_URDF)
    with pytest.raises(StudyError, match="arm description"):
        workspace(bare, n=16, scheduler="process")
