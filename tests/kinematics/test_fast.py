"""The compiled fast path (``rcmarm._core`` through kinematics/fast.py) against the numpy reference.

Every test model (the bundled arm, the dVRK PSM from its TOML and its raw URDF, the
example-robot-data arms) and random URDF trees (revolute, continuous, prismatic and fixed joints;
mimic joints with multipliers ±1, 0.5 and others, with and without offsets, mimics of mimics;
coordinate, CAD-noisy and skew axes; side branches): poses, Jacobians with and without a point,
batches with both SIMD kernels and 1 or 2 threads, to 1e-12. Bad input through the fast path raises
the reference's exceptions with the same messages.
"""

from __future__ import annotations

import math
import pickle
import tracemalloc
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import PSM_URDF, load_model, random_q, write_rcm_arm
from rcmarm import Robot, _core
from rcmarm.kinematics.fast import fk_chunks, fk_reduce, jacobian_chunks
from rcmarm.model import parse_urdf_string

TOL = 1e-12
N_CONFIGS = 40


# ---------------------------------------------------------------- models
def random_tree_urdf(seed: int, n_joints: int = 14) -> str:
    """A random URDF tree exercising every special case of the C kernels."""
    rng = np.random.default_rng(seed)
    links, moving, joints = ["L0"], [], []
    for i in range(1, n_joints + 1):
        jtype = str(rng.choice(["revolute", "continuous", "prismatic", "fixed"],
                               p=[.45, .1, .25, .2]))
        parent = links[-1] if rng.random() < 0.75 else links[int(rng.integers(len(links)))]
        xyz = rng.uniform(-0.5, 0.5, 3)
        rpy = rng.uniform(-math.pi, math.pi, 3) if rng.random() < 0.7 else np.zeros(3)
        kind = rng.integers(4)
        if kind == 0:  # a coordinate axis, either sign
            axis = np.zeros(3)
            axis[rng.integers(3)] = rng.choice([-1.0, 1.0])
        elif kind == 1:  # a coordinate axis with CAD noise (as SolidWorks exports write them)
            axis = np.zeros(3)
            a = rng.integers(3)
            axis[a] = rng.choice([-1.0, 1.0])
            axis[(a + 1) % 3] = 1.2246e-16
        else:  # any direction, not normalized in the file
            axis = rng.uniform(-2.0, 2.0, 3)
            axis /= max(np.linalg.norm(axis), 1e-3) / rng.uniform(0.5, 2.0)
        xyz, rpy, axis = (" ".join(repr(float(v)) for v in a) for a in (xyz, rpy, axis))
        body = [f'<joint name="J{i}" type="{jtype}"><parent link="{parent}"/>'
                f'<child link="L{i}"/><origin xyz="{xyz}" rpy="{rpy}"/>']
        if jtype != "fixed":
            body.append(f'<axis xyz="{axis}"/>')
            if moving and rng.random() < 0.4:
                src = moving[int(rng.integers(len(moving)))]
                mult = float(rng.choice([1.0, -1.0, 0.5, rng.uniform(-2, 2)]))
                off = 0.0 if rng.random() < 0.5 else float(rng.uniform(-1, 1))
                body.append(f'<mimic joint="{src}" multiplier="{mult!r}" offset="{off!r}"/>')
                lo, hi = -1e3, 1e3
            else:
                lo, hi = -float(rng.uniform(0.5, 3)), float(rng.uniform(0.5, 3))
            if jtype != "continuous":
                body.append(f'<limit lower="{lo!r}" upper="{hi!r}" effort="1" velocity="1"/>')
            moving.append(f"J{i}")
        body.append("</joint>")
        joints.append("".join(body))
        links.append(f"L{i}")
    text = "".join(f'<link name="{n}"/>' for n in links) + "".join(joints)
    return f'<?xml version="1.0"?><robot name="random{seed}">{text}</robot>'


TREE_SEEDS = tuple(range(8))
FAST_MODELS = ("arm_v1", "psm", "psm_urdf", "panda", "ur5", "kinova",
               *(f"tree{s}" for s in TREE_SEEDS))
_TREES: dict[str, Robot] = {}


def get_model(name: str) -> Robot:
    if name.startswith("tree"):
        if name not in _TREES:
            _TREES[name] = Robot(parse_urdf_string(random_tree_urdf(int(name[4:]))))
        return _TREES[name]
    if name == "psm_urdf":
        if name not in _TREES:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
                _TREES[name] = rcmarm.load_robot(PSM_URDF)
        return _TREES[name]
    return load_model(name)


@pytest.fixture(params=FAST_MODELS)
def any_model(request) -> Robot:
    return get_model(request.param)


@pytest.fixture
def both_simd():
    """Run the batch tests with both batch kernels, then restore the import-time choice."""
    best = _core.simd() != "baseline"
    yield [False, True] if best else [False]
    _core._set_simd(True)


def test_random_trees_cover_the_special_cases():
    kinds = set()
    couplings = set()
    for s in TREE_SEEDS:
        r = get_model(f"tree{s}")
        kinds.update(int(k) for k in r.tree.jtype)
        for m, b in zip(r.coupling.multiplier, r.coupling.b, strict=True):
            couplings.add((float(m) in (1.0, -1.0), b == 0.0))
    assert kinds == {0, 1, 2}
    assert couplings == {(True, True), (True, False), (False, True), (False, False)}


# ---------------------------------------------------------------- single calls
def test_fk_and_pose_match_reference(any_model, rng):
    r = any_model
    for q in random_q(r, rng, N_CONFIGS):
        X = r.fk(q)
        np.testing.assert_allclose(X, r.reference.fk(q), rtol=0, atol=TOL)
        for f in range(r.tree.n_frames):
            np.testing.assert_array_equal(r.pose(q, f), X[f])  # the chain alone, same numbers
        np.testing.assert_array_equal(r._fast.poses(q, [0, r.tree.n_frames - 1]), X[[0, -1]])


def test_jacobian_matches_reference(any_model, rng):
    r = any_model
    for q in random_q(r, rng, 10):
        pt = rng.uniform(-0.3, 0.3, 3)
        for f in range(r.tree.n_frames):
            np.testing.assert_allclose(r.jacobian(q, f), r.reference.jacobian(q, f),
                                       rtol=0, atol=TOL)
            np.testing.assert_allclose(r.jacobian(q, f, pt), r.reference.jacobian(q, f, pt),
                                       rtol=0, atol=TOL)


def test_frames_by_name_and_index_agree(arm_v1):
    q = arm_v1.home + 0.1
    for i, name in enumerate(arm_v1.frame_names):
        np.testing.assert_array_equal(arm_v1.pose(q, name), arm_v1.pose(q, i))
        np.testing.assert_array_equal(arm_v1.jacobian(q, name), arm_v1.jacobian(q, np.int64(i)))


def test_large_angles_fall_back_to_libm():
    r = get_model("tree0")
    q = np.full(r.n, 3e5)  # beyond the polynomial kernel's range reduction
    np.testing.assert_allclose(r.fk(q), r.reference.fk(q), rtol=0, atol=1e-9)


def test_sincos_kernel_matches_numpy():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-10, 10, 20000), rng.uniform(-1e5, 1e5, 20000),
                        rng.uniform(-1e-3, 1e-3, 2000), np.arange(-64, 65) * (math.pi / 4),
                        [0.0, -0.0, 1e-300, 2e5, -7e7]])
    s, c = _core._sincos(x)
    assert np.abs(s - np.sin(x)).max() <= 2.3e-16
    assert np.abs(c - np.cos(x)).max() <= 2.3e-16
    s2, c2 = _core._sincos(-x)
    np.testing.assert_array_equal(s2, -s)
    np.testing.assert_array_equal(c2, c)


# ---------------------------------------------------------------- batches
def test_batches_match_reference(any_model, rng, both_simd):
    r = any_model
    Q = random_q(r, rng, 203)  # not a multiple of the 8-configuration blocks
    f = r.tree.n_frames - 1
    ref_all, ref_J = r.reference.fk_batch(Q), r.reference.jacobian_batch(Q, f)
    for simd in both_simd:
        _core._set_simd(simd)
        np.testing.assert_allclose(r.fk_batch(Q), ref_all, rtol=0, atol=TOL)
        np.testing.assert_allclose(r.fk_batch(Q, f), ref_all[:, f], rtol=0, atol=TOL)
        np.testing.assert_allclose(r.jacobian_batch(Q, f), ref_J, rtol=0, atol=TOL)


def test_threads_and_chunks_do_not_change_results(arm_v1, rng, both_simd):
    Q = random_q(arm_v1, rng, 20001)
    for simd in both_simd:
        _core._set_simd(simd)
        one = arm_v1._fast.fk_batch(Q, 13, threads=1)
        np.testing.assert_array_equal(arm_v1._fast.fk_batch(Q, 13, threads=2, chunk=3000), one)
        J1 = arm_v1._fast.jacobian_batch(Q, 13, threads=1)
        np.testing.assert_array_equal(arm_v1._fast.jacobian_batch(Q, 13, threads=2, chunk=777), J1)
        for k in (0, 1, 7, 4095, 5000):
            np.testing.assert_array_equal(arm_v1.fk_batch(Q[k:2 * k], 13), one[k:2 * k])


def test_batch_reads_strided_and_converted_input(arm_v1, rng):
    Q = random_q(arm_v1, rng, 50)
    ref = arm_v1.fk_batch(Q, "tip")
    big = np.zeros((100, 2 * arm_v1.n))
    big[::2, ::2] = Q
    np.testing.assert_array_equal(arm_v1.fk_batch(big[::2, ::2], "tip"), ref)  # read in place
    np.testing.assert_allclose(arm_v1.fk_batch(Q.astype(np.float32), "tip"),
                               arm_v1.fk_batch(Q.astype(np.float32).astype(float), "tip"), atol=0)
    np.testing.assert_array_equal(arm_v1.fk_batch(Q.tolist(), "tip"), ref)
    out = np.empty((50, 4, 4))
    assert arm_v1.fk_batch(Q, "tip", out=out) is out
    np.testing.assert_array_equal(out, ref)
    assert arm_v1.fk_batch(np.empty((0, arm_v1.n)), "tip").shape == (0, 4, 4)


def test_batch_into_memmap(arm_v1, rng, tmp_path):
    Q = random_q(arm_v1, rng, 3000)
    mm = np.lib.format.open_memmap(tmp_path / "poses.npy", mode="w+", dtype=float,
                                   shape=(3000, 6, arm_v1.n))
    arm_v1.jacobian_batch(Q, "Link13", out=mm)
    mm.flush()
    np.testing.assert_array_equal(np.load(tmp_path / "poses.npy"),
                                  arm_v1.jacobian_batch(Q, "Link13"))


def test_chunks_and_reduce(arm_v1, rng):
    Q = random_q(arm_v1, rng, 10000)
    X = arm_v1.fk_batch(Q, "tip")
    got = np.concatenate([Xc for _, Xc in fk_chunks(arm_v1, Q, "tip", chunk=999, threads=2)])
    np.testing.assert_array_equal(got, X)
    starts = [s for s, _ in jacobian_chunks(arm_v1, Q, "rcm", chunk=4000)]
    assert starts == [0, 4000, 8000]
    p = np.array([0.3, -0.1, 0.2])
    far = fk_reduce(arm_v1, Q, "tip", lambda Xc: np.linalg.norm(Xc[:, :3, 3] - p, axis=1).max(),
                    max, chunk=777)
    assert far == np.linalg.norm(X[:, :3, 3] - p, axis=1).max()

    def sample(start, stop):
        return Q[start:stop]

    assert fk_reduce(arm_v1, sample, "tip", len, lambda a, b: a + b, n_configs=10000,
                     chunk=333) == 10000
    with pytest.raises(ValueError, match="n_configs"):
        fk_reduce(arm_v1, sample, "tip", len, max)


def test_a_million_configurations_in_bounded_memory(arm_v1):
    """1e6 configurations through fk_reduce: the peak stays near a few chunks (~1 MB of input
    and 2 MB of poses each), far below the 128 MB the whole result would take."""
    lo, hi = arm_v1.lower, arm_v1.upper

    def sample(start, stop):
        return np.random.default_rng([3, start]).uniform(lo, hi, (stop - start, arm_v1.n))

    tracemalloc.start()
    try:
        n = fk_reduce(arm_v1, sample, "tip", len, lambda a, b: a + b, n_configs=10**6,
                      chunk=16384, threads=2)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert n == 10**6
    assert peak < 16e6, peak


# ---------------------------------------------------------------- errors
def _error(fn, *args):
    try:
        fn(*args)
    except Exception as e:  # noqa: BLE001 - the type and message are compared
        return type(e), str(e)
    return None


@pytest.mark.parametrize("q", [[0.1, 0.2, 0.3], np.zeros((2, 11)), np.float64(1.0), "abc",
                               [None] * 11, np.r_[np.zeros(10), np.nan],
                               np.r_[np.inf, np.zeros(9), -np.inf], [[1, 2]], object()])
def test_bad_q_raises_as_reference(arm_v1, q):
    for fast, ref in ((arm_v1.fk, arm_v1.reference.fk),
                      (lambda q: arm_v1.pose(q, "Link13"), lambda q: arm_v1.reference.pose(q, 13)),
                      (lambda q: arm_v1.jacobian(q, 13), lambda q: arm_v1.reference.jacobian(q, 13))):
        got, want = _error(fast, q), _error(ref, q)
        assert want is not None and want[0] is rcmarm.ConfigurationError
        assert got == want


def test_lists_and_int_arrays_are_accepted(arm_v1):
    q = np.arange(11) % 2
    for qq in (q.tolist(), q.astype(np.int64), q.astype(np.int32), tuple(q), q.astype(np.float32),
               np.repeat(q.astype(float), 2)[::2], q.astype(float).astype(">f8")):
        np.testing.assert_array_equal(arm_v1.pose(qq, "Link13"), arm_v1.pose(q.astype(float), 13))
    q2 = np.zeros(22)[::2]  # strided
    np.testing.assert_array_equal(arm_v1.fk(q2), arm_v1.fk(np.zeros(11)))


@pytest.mark.parametrize("frame", ["nope", 99, -1, 3.5, None, [1]])
def test_unknown_frame_raises_as_reference(arm_v1, frame):
    q = arm_v1.home
    for fast, ref in ((lambda: arm_v1.pose(q, frame), lambda: arm_v1.reference.pose(q, frame)),
                      (lambda: arm_v1.jacobian(q, frame), lambda: arm_v1.reference.jacobian(q, frame))):
        got, want = _error(fast), _error(ref)
        assert want is not None and want[0] is rcmarm.FrameNotFoundError
        assert got == want
    with pytest.raises(rcmarm.FrameNotFoundError):
        arm_v1._fast.pose(q, 99)
    with pytest.raises(rcmarm.FrameNotFoundError):
        arm_v1._fast.fk_batch(np.zeros((3, 11)), [13, 99])


@pytest.mark.parametrize("point", [[1, 2], [1, 2, np.nan], "xyz", [[1, 2, 3]], object()])
def test_bad_point_raises_as_reference(arm_v1, point):
    got = _error(lambda: arm_v1.jacobian(arm_v1.home, 13, point))
    assert got == _error(lambda: arm_v1.reference.jacobian(arm_v1.home, 13, point))
    assert got[0] is rcmarm.ConfigurationError


@pytest.mark.parametrize("Q", [np.zeros((4, 3)), np.zeros(11), np.zeros((2, 11, 1)), "abc",
                               np.full((5, 11), np.nan), np.r_[np.zeros((6, 11)), [[np.inf] * 11]]])
def test_bad_batch_raises_as_reference(arm_v1, Q):
    want = _error(lambda: arm_v1.reference.fk_batch(Q, 13))
    assert want is not None and want[0] is rcmarm.ConfigurationError
    assert _error(lambda: arm_v1.fk_batch(Q, 13)) == want
    assert _error(lambda: arm_v1.jacobian_batch(Q, 13))[0] is rcmarm.ConfigurationError


def test_bad_out_is_refused(arm_v1):
    Q = np.zeros((4, 11))
    for out in (np.empty((4, 4)), np.empty((4, 4, 4), dtype=np.float32),
                np.empty((4, 4, 4, 2))[..., 0]):
        with pytest.raises(ValueError, match="out must be"):
            arm_v1.fk_batch(Q, 13, out=out)


# ---------------------------------------------------------------- life cycle
def test_fast_model_follows_an_auto_rcm_tree(tmp_path, rng):
    """rcm_frame = "auto" runs FK on the first tree, then adds a frame: the C model is rebuilt."""
    robot = write_rcm_arm(tmp_path, rcm="auto")
    assert robot._fast.n_frames == robot.tree.n_frames
    for q in random_q(robot, rng, 10):
        np.testing.assert_allclose(robot.fk(q), robot.reference.fk(q), rtol=0, atol=TOL)


def test_robot_with_a_built_fast_model_pickles(arm_v1):
    arm_v1.pose(arm_v1.home, 13)
    copy = pickle.loads(pickle.dumps(arm_v1))
    np.testing.assert_array_equal(copy.fk(arm_v1.home + 0.1), arm_v1.fk(arm_v1.home + 0.1))


def test_the_extension_is_required():
    assert isinstance(get_model("arm_v1")._fast, _core.Model)
    assert _core.simd() in ("baseline", "avx2+fma")
