"""Forward kinematics (eqs. 3–6) against Pinocchio, the dVRK DH table, and itself batched."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import (
    PSM_DH_LOWER,
    PSM_DH_UPPER,
    PinRef,
    psm_dh_frames,
    psm_dh_tip,
    random_q,
    reference_q_urdf,
)
from rcmarm.kinematics.so3 import rotation_angle

N_CONFIGS = 300
FK_TOL = 1e-12


def urdf_links(robot) -> list[str]:
    return [lk.name for lk in robot.urdf.links]


def test_every_frame_is_a_link_or_the_auto_rcm(model):
    extra = set(model.frame_names) - set(urdf_links(model))
    assert len(model.frame_names) == len(set(model.frame_names))
    if model.arm is not None and model.arm.description.rcm_frame == "auto":
        assert extra == {model.frame_names[model.arm.rcm_frame]}
    else:
        assert extra == set()
    assert set(urdf_links(model)) <= set(model.frame_names)


def test_fk_matches_pinocchio(model, rng):
    """Every link frame, hundreds of random configurations within the limits, to 1e-12."""
    ref = PinRef(model)
    links = urdf_links(model)
    ids = [model.frame_id(n) for n in links]
    worst = 0.0
    for q in random_q(model, rng, N_CONFIGS):
        X = model.fk(q)
        P = ref.poses(reference_q_urdf(model, q), links)
        err = max(np.abs(X[i] - P[n]).max() for i, n in zip(ids, links, strict=True))
        worst = max(worst, err)
    assert worst <= FK_TOL, worst


def test_fk_at_limits_matches_pinocchio(model):
    """The corners of the limit box (lower, upper, and alternating)."""
    ref = PinRef(model)
    links = urdf_links(model)
    lo = np.where(np.isfinite(model.lower), model.lower, -np.pi)
    hi = np.where(np.isfinite(model.upper), model.upper, np.pi)
    alt = np.where(np.arange(model.n) % 2 == 0, lo, hi)
    for q in (lo, hi, alt, model.home):
        X = model.fk(q)
        P = ref.poses(reference_q_urdf(model, q), links)
        for n in links:
            np.testing.assert_allclose(X[model.frame_id(n)], P[n], rtol=0, atol=FK_TOL)


def test_fk_output_is_rigid(model, rng):
    X = model.fk(random_q(model, rng))
    assert X.shape == (len(model.frame_names), 4, 4)
    R = X[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-13)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-13)
    np.testing.assert_array_equal(X[:, 3], np.broadcast_to([0, 0, 0, 1], (X.shape[0], 4)))


def test_pose_is_the_fk_row(model, rng):
    q = random_q(model, rng)
    X = model.fk(q)
    for i, name in enumerate(model.frame_names):
        np.testing.assert_array_equal(model.pose(q, name), X[i])
        np.testing.assert_array_equal(model.pose(q, i), X[i])


def test_fk_batch_equals_looping_fk(model, rng):
    Q = random_q(model, rng, 25)
    Xb = model.fk_batch(Q)
    assert Xb.shape == (25, len(model.frame_names), 4, 4)
    for k, q in enumerate(Q):
        np.testing.assert_allclose(Xb[k], model.fk(q), rtol=0, atol=1e-14)
    last = model.frame_names[-1]
    Xf = model.fk_batch(Q, frame=last)
    assert Xf.shape == (25, 4, 4)
    np.testing.assert_allclose(Xf, Xb[:, -1], rtol=0, atol=1e-14)
    assert model.fk_batch(Q[:0]).shape == (0, len(model.frame_names), 4, 4)


# ---------------------------------------------------------------- dVRK PSM vs its DH table
def _psm_q(psm, rng, n):
    """q within the intersection of the URDF and DH limits (jaw at 0)."""
    lo = np.maximum(psm.lower[:6], PSM_DH_LOWER)
    hi = np.minimum(psm.upper[:6], PSM_DH_UPPER)
    Q = np.zeros((n, psm.n))
    Q[:, :6] = rng.uniform(lo, hi, (n, 6))
    return Q


def test_psm_joint_order(psm):
    assert psm.actuated_joint_names == ("yaw", "pitch", "insertion", "roll", "wrist_pitch",
                                        "wrist_yaw", "jaw")


def test_psm_tool_tip_matches_dh_table(psm, rng):
    """URDF tool tip = X · T_dh_tip(q) · Y with X = I, Y = Tz(0.0102) (shared README): the
    residual is ~2e-6 m, 1.4e-5 rad, from 1.5708 written for π/2 in the URDF."""
    worst_p = worst_r = 0.0
    for q in _psm_q(psm, rng, 200):
        X = psm.pose(q, "PSM1_tool_tip_link")
        D = psm_dh_tip(q[:6])
        worst_p = max(worst_p, float(np.linalg.norm(X[:3, 3] - D[:3, 3])))
        worst_r = max(worst_r, rotation_angle(X[:3, :3] @ D[:3, :3].T))
    assert worst_p <= 3e-6, worst_p
    assert worst_r <= 2e-5, worst_r


def test_psm_link_frames_are_the_dh_frames(psm, rng):
    names = ["PSM1_yaw_link", "PSM1_pitch_link", "PSM1_adaptor_link", "PSM1_roll_link",
             "PSM1_wrist_pitch_link", "PSM1_wrist_yaw_link"]
    worst = 0.0
    for q in _psm_q(psm, rng, 50):
        for name, D in zip(names, psm_dh_frames(q[:6]), strict=True):
            worst = max(worst, float(np.abs(psm.pose(q, name) - D).max()))
    assert worst <= 2e-5, worst


def test_psm_dh_reference_is_sensitive(psm):
    """The DH comparison can fail: a 1 mrad error in one joint is seen."""
    q = np.array([0.3, -0.2, 0.1, 0.5, 0.2, -0.3, 0.0])
    dq = np.zeros(7)
    dq[4] = 1e-3
    X = psm.pose(q + dq, "PSM1_tool_tip_link")
    D = psm_dh_tip(q[:6])
    assert rotation_angle(X[:3, :3] @ D[:3, :3].T) > 5e-4


@pytest.mark.parametrize("frame", ["PSM1_jaw_1_link", "PSM1_jaw_2_link"])
def test_psm_jaw_mimics(psm, frame):
    """jaw_1 = +0.5 jaw, jaw_2 = −0.5 jaw, both about the wrist-yaw link's z axis."""
    q = np.zeros(7)
    q[6] = 0.8
    X0 = psm.pose(np.zeros(7), frame)
    X = psm.pose(q, frame)
    sign = 1.0 if frame.endswith("1_link") else -1.0
    R = X0[:3, :3].T @ X[:3, :3]
    np.testing.assert_allclose(R[:2, :2], [[np.cos(0.4), -sign * np.sin(0.4)],
                                           [sign * np.sin(0.4), np.cos(0.4)]], atol=1e-14)
    np.testing.assert_allclose(X[:3, 3], X0[:3, 3], atol=1e-15)


def test_numpy_reference_modules_match_pinocchio(model, rng):
    """kinematics/fk.py and kinematics/jacobian.py (the readable reference implementation,
    also used by arm_jacobians) against Pinocchio, whatever path the public API takes."""
    from rcmarm.kinematics import fk as fk_mod
    from rcmarm.kinematics import jacobian as jac_mod

    ref = PinRef(model)
    links = urdf_links(model)
    Q = random_q(model, rng, 20)
    Qu = np.array([model.q_urdf(q) for q in Q])
    Xb = fk_mod.fk_frames_batch(model.tree, Qu, np.arange(len(model.frame_names)))
    for k, q in enumerate(Q):
        X = fk_mod.fk_all(model.tree, Qu[k])
        np.testing.assert_allclose(Xb[k], X, rtol=0, atol=1e-14)
        qu = reference_q_urdf(model, q)
        P = ref.poses(qu, links)
        for n in links:
            f = model.frame_id(n)
            np.testing.assert_allclose(X[f], P[n], rtol=0, atol=FK_TOL)
            J = jac_mod.jacobian_urdf(model.tree, X, f, X[f, :3, 3]) @ model.coupling.A
            np.testing.assert_allclose(J, ref.jacobian(qu, n) @ model.coupling.A, rtol=0,
                                       atol=FK_TOL)
