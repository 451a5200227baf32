"""The compiled workspace fold (``_core.Model.fold_rows``, issue #14's 1e9-sample goal) against
its numpy reference (``study.workspace._fold_numpy``): the same grids bit for bit (counts,
direction-cell masks, and the float64 margin compared as bit patterns) on random blocks of
several arms, both batch kernels (baseline and AVX2+FMA), Q given or made from U in the kernel,
tips outside the grid, an approach axis that mixes the tip frame's three columns, any number of
fold threads; σ_min per sample, computed in the kernel since issue 22.7 (one-sided Jacobi),
against numpy's LAPACK SVD to 1e-14 σ_max, rank-deficient Jacobians and more than six columns
included; then bad input."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import kernel_sigma_min, load_model
from rcmarm import _core
from rcmarm.exceptions import ConfigurationError
from rcmarm.study import StudyError, workspace
from rcmarm.study.sampling import sample_block_u, sample_bounds
from rcmarm.study.workspace import _approach_axis, _fold_compiled, _fold_numpy, _grids, _Spec

pytest.importorskip("zarr")


def _robot(name: str) -> rcmarm.Robot:
    if name in ("arm_v1", "psm"):
        return load_model(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        return rcmarm.load_robot(name)


@pytest.fixture
def both_simd():
    """Both batch kernels where the CPU has AVX2, then the import-time choice again."""
    best = _core.simd() != "baseline"
    yield [False, True] if best else [False]
    _core._set_simd(True)


def _spec(robot, rng, joints, *, sigma, approach=None, tight=False, sampler="random"):
    """A study's spec with a grid from the arm's reach; ``tight``: a box around part of the
    reach only (many tips outside)."""
    arm = robot.arm
    idx = tuple(arm.spherical if joints == "rcm" else arm.driven)
    f = arm.tip_frame if arm.tip_frame is not None else arm.eef_frame
    lo, hi = sample_bounds(robot, idx)
    Q = np.tile(robot.home, (4096, 1))
    Q[:, list(idx)] = lo + rng.random((4096, len(idx))) * (hi - lo)
    p = robot.fk_batch(Q, f)[:, :3, 3]
    a, b = p.min(axis=0), p.max(axis=0)
    res = float(rng.uniform(0.004, 0.02))
    if tight:
        a, b = a + 0.3 * (b - a), b - 0.3 * (b - a)
    else:  # as the study pads its pilot's box
        a, b = a - 0.1 * (b - a) - res, b + 0.1 * (b - a) + res
    origin = tuple(float(v) for v in np.floor(a / res) * res)
    shape = tuple(int(v) for v in np.maximum(1, np.ceil((b - np.asarray(origin)) / res)))
    if approach is None:
        approach = tuple(float(v) for v in _approach_axis(robot, f))
    return _Spec(f, idx, tuple(float(v) for v in robot.home), sampler, int(rng.integers(1 << 30)),
                 1 << 20, origin, res, shape, sigma, approach, 997,  # type: ignore[arg-type]
                 length_scale=float(rng.uniform(0.05, 0.5)))  # σ_min's weights not all 1


def _both(robot, spec, block, n, *, from_u):
    """The reference's and the kernel's grids and outside counts for block ``block``."""
    g_ref, g_c = _grids(spec), _grids(spec)
    out_ref = out_c = 0
    for Q, U in sample_block_u(robot, spec.idx, np.asarray(spec.q_fixed), spec.sampler,
                               spec.seed, block, n, spec.chunk):
        out_ref += _fold_numpy(robot, spec, Q, U, g_ref)
        out_c += _fold_compiled(robot, spec, None if from_u else Q, U, g_c)
    return g_ref, out_ref, g_c, out_c


SIGMA_TOL = 1e-14  # σ_min in the kernel vs LAPACK, relative to the largest σ_min


def _assert_same(g_ref, out_ref, g_c, out_c):
    assert out_c == out_ref
    assert g_ref.count.sum() > 0
    # the records as int64: count, cells and the float64 margin compared as bit patterns
    np.testing.assert_array_equal(g_c.rec[:, :3], g_ref.rec[:, :3])
    # σ_min: the kernel's one-sided Jacobi against numpy's SVD (0 where nothing was folded)
    top = max(float(g_ref.sigma.max()), 1e-300)
    np.testing.assert_allclose(g_c.sigma, g_ref.sigma, rtol=0, atol=SIGMA_TOL * top)
    np.testing.assert_array_equal(g_c.sigma == 0, g_ref.sigma == 0)


@pytest.mark.parametrize("name, joints", [("arm_v1", "rcm"), ("arm_v1", "all"), ("psm", "rcm"),
                                          ("dvrk_psm_si", "rcm"), ("dvrk_ecm_classic", "rcm")])
def test_kernel_equals_numpy_reference_bit_for_bit(name, joints, rng, both_simd):
    robot = _robot(name)
    for simd in both_simd:
        _core._set_simd(simd)
        for tight in (False, True):
            spec = _spec(robot, rng, joints, sigma=False, tight=tight)
            for from_u in (False, True):
                g_ref, out_ref, g_c, out_c = _both(robot, spec, int(rng.integers(100)), 5003,
                                                   from_u=from_u)
                _assert_same(g_ref, out_ref, g_c, out_c)
                assert (out_c > 0) == tight  # the tight box leaves tips outside
                assert g_c.count.sum() + out_c == 5003
                assert np.all(g_c.margin[g_c.count > 0] > 0)
                assert np.all(g_c.margin <= 0.5)


@pytest.mark.parametrize("name, joints", [("arm_v1", "rcm"), ("arm_v1", "all"), ("psm", "rcm"),
                                          ("dvrk_ecm_classic", "rcm")])
def test_kernel_with_sigma_min_equals_reference(name, joints, rng, both_simd):
    """σ_min in the kernel (Q given or made from U) against numpy's SVD; "all" on Arm V1.0 is
    11 columns (the kernel then rotates the Jacobian's 6 rows)."""
    robot = _robot(name)
    for simd in both_simd:
        _core._set_simd(simd)
        spec = _spec(robot, rng, joints, sigma=True, tight=True)
        for from_u in (False, True):
            g_ref, out_ref, g_c, out_c = _both(robot, spec, 3, 3001, from_u=from_u)
            _assert_same(g_ref, out_ref, g_c, out_c)
            reached = g_c.count > 0
            assert np.all(g_c.sigma[reached] > 0) and np.all(g_c.sigma[~reached] == 0)


def test_sigma_min_at_singular_and_graded_jacobians(arm_v1, psm, rng, both_simd):
    """Rank-deficient Jacobians (aligned axes, a pitch or wrist at 0, a zero column) give
    σ_min 0 to 1e-14 σ_max, as LAPACK does; graded ones (σ_min 1e-6 σ_max) keep their small
    value to the same absolute tolerance."""
    from rcmarm.study.sampling import sigma_min

    for robot in (arm_v1, psm):
        arm = robot.arm
        for joints in ("rcm", "all"):
            spec = _spec(robot, rng, joints, sigma=True)
            Q = np.tile(robot.home, (40, 1))
            Q[:, list(spec.idx)] += rng.uniform(-0.3, 0.3, (40, len(spec.idx)))
            Q = np.clip(Q, robot.lower, robot.upper)
            Q[:10, arm.pitch] = 0.0  # singular or nearly so
            Q[10:20, list(arm.wrist)] = 0.0
            Q[20:25, arm.pitch] = 1e-6
            Q[25:30, list(arm.wrist)] = 1e-7
            ref = sigma_min(robot, Q, spec.frame, spec.idx, spec.length_scale)
            for simd in both_simd:
                _core._set_simd(simd)
                got = kernel_sigma_min(robot, spec, Q)
                top = float(np.linalg.svd(robot.jacobian_batch(Q, spec.frame)[:, :, list(
                    spec.idx)], compute_uv=False).max())
                np.testing.assert_allclose(got, ref, rtol=0, atol=SIGMA_TOL * top)
                assert np.all(np.isfinite(got)) and np.all(got >= 0)


def test_a_mixed_approach_axis_and_the_sobol_sampler(arm_v1, rng, both_simd):
    """An approach axis with three nonzero components: the kernel sums the three columns of R
    in numpy's order (no fused multiply-add), so the cells agree bit for bit."""
    a = rng.normal(size=3)
    a /= np.linalg.norm(a)
    for simd in both_simd:
        _core._set_simd(simd)
        spec = _spec(arm_v1, rng, "rcm", sigma=False, approach=tuple(float(v) for v in a),
                     sampler="sobol")
        for from_u in (False, True):
            _assert_same(*_both(arm_v1, spec, 1, 4096, from_u=from_u))


def test_direction_cells_of_the_kernel_against_trigonometry(arm_v1, rng):
    """Independent of both folds: one sample per call, its cell from atan of the approach
    direction (FK by the numpy reference path), its voxel from floor."""
    spec = _spec(arm_v1, rng, "rcm", sigma=False)
    lo, hi = sample_bounds(arm_v1, spec.idx)
    a = np.asarray(spec.approach)
    for _ in range(40):
        g = _grids(spec)
        u = rng.random((1, len(spec.idx)))
        q = np.asarray(spec.q_fixed).copy()
        q[list(spec.idx)] = lo + u[0] * (hi - lo)
        assert _fold_compiled(arm_v1, spec, None, u, g) == 0
        X = arm_v1.reference.fk(q)[spec.frame]
        d = X[:3, :3] @ a
        ax = int(np.argmax(np.abs(d)))
        face = 2 * ax + (1 if d[ax] < 0 else 0)
        o = [i for i in range(3) if i != ax]
        ij = [min(int((math.atan(d[i] / abs(d[ax])) / (math.pi / 4) + 1) * 1.5), 2) for i in o]
        cell = 9 * face + 3 * ij[0] + ij[1]
        ijk = np.floor((X[:3, 3] - np.asarray(spec.origin)) / spec.resolution).astype(int)
        flat = int(np.ravel_multi_index(tuple(ijk), spec.shape))
        assert np.flatnonzero(g.count).tolist() == [flat]
        assert int(g.cells[flat]) == 1 << cell
        assert g.margin[flat] == pytest.approx(min(np.minimum(u[0], 1 - u[0])), abs=1e-15)


def test_fold_threads_and_workers_do_not_change_the_map(arm_v1):
    kw = dict(n=3 * 4096 + 5, block=4096, resolution=0.01, sampler="random", seed=5,
              progress=False, chunk=700, sigma=False)
    ref = workspace(arm_v1, scheduler="process", fold="numpy", threads=1, **kw)
    for th in (1, 2, 3):
        assert workspace(arm_v1, scheduler="process", threads=th, **kw).equal(ref)
    with_sigma = dict(kw, sigma=True)
    c1 = workspace(arm_v1, scheduler="process", threads=1, **with_sigma)
    c2 = workspace(arm_v1, scheduler="process", threads=2, **with_sigma)
    assert c1.equal(c2)  # the kernel's σ_min does not depend on the threads
    ref = workspace(arm_v1, scheduler="process", fold="numpy", **with_sigma)
    for k in ("count", "cells", "margin"):
        np.testing.assert_array_equal(getattr(c2, k), getattr(ref, k))
    np.testing.assert_allclose(c2.sigma_min, ref.sigma_min, rtol=0,
                               atol=SIGMA_TOL * float(ref.sigma_min.max()))


def test_bad_input(arm_v1, rng):
    with pytest.raises(StudyError, match="unknown fold"):
        workspace(arm_v1, n=10, fold="fortran", scheduler="process", progress=False)
    with pytest.raises(StudyError, match="threads"):
        workspace(arm_v1, n=10, threads=0, scheduler="process", progress=False)
    spec = _spec(arm_v1, rng, "rcm", sigma=False)
    g = _grids(spec)
    U = rng.random((20, len(spec.idx)))
    U[7, 2] = np.nan
    with pytest.raises(ConfigurationError, match="NaN"):
        _fold_compiled(arm_v1, spec, None, U, g)
    fm = arm_v1._fast
    args = (None, U, spec.frame, spec.origin, 1.0 / spec.resolution, spec.shape, spec.approach,
            0.26, [0])
    with pytest.raises(ValueError, match="grid must be"):
        fm.fold_rows(*args, np.zeros((3, 4), np.int64), None, ([0], [0.0], [1.0], [0.0]))
    rec = _grids(spec).rec
    with pytest.raises(ValueError, match="sampled must be"):
        fm.fold_rows(*args, rec, None, ([0], [0.0], [1.0], [0.0]))
    with pytest.raises(TypeError, match="sampled"):
        fm.fold_rows(*args, rec, None)
    d = len(spec.idx)
    ok = (list(spec.idx), [0.0] * d, [1.0] * d, list(spec.q_fixed))
    U[7, 2] = 0.5
    assert fm.fold_rows(*args, rec, None, ok) >= 0  # the valid call, then one bad part each
    with pytest.raises(ValueError, match="inv_res"):
        fm.fold_rows(None, U, spec.frame, spec.origin, -1.0, spec.shape, spec.approach, 0.26,
                     [0], rec, None, ok)
    with pytest.raises(ValueError, match="bounded"):
        fm.fold_rows(*args[:-1], [d], rec, None, ok)
    with pytest.raises(ValueError, match="rows"):
        fm.fold_rows(np.zeros((3, arm_v1.n)), *args[1:], rec, None)
    one = [1.0] * d
    for sv in (([], [], []), ([arm_v1.n], [1.0], [1.0]), ([-1], [1.0], [1.0]),
               (["a"], [1.0], [1.0]), (list(spec.idx), one[1:], one),
               (list(spec.idx), one, [0.0] * d), (list(spec.idx), [math.nan] * d, one),
               list(spec.idx)):  # σ_min's Jacobian columns and weights
        with pytest.raises(ValueError, match="sigma: give"):
            fm.fold_rows(*args, rec, sv, ok)
    assert fm.fold_rows(*args, rec, (list(spec.idx), one, one), ok) >= 0
