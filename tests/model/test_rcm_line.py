"""The RCM on the instrument line: the check and rcm_frame = "auto" use the instrument-roll axis
(the shaft, the scope), not the insertion joint's frame origin (61 mm beside the ECM's scope)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from rcmarm.model.arm import best_pivot, line_distances

ECM = Path(__file__).parents[1] / "data" / "dvrk_ecm_classic"


def _load(path, **replace) -> tuple[rcmarm.Robot, list[str]]:
    text = (ECM / "ecm.toml").read_text()
    for a, b in replace.items():
        text = text.replace(a, b)
    toml = Path(path) / "ecm.toml"
    toml.write_text(text.replace('urdf = "ecm.urdf"', f'urdf = "{ECM / "ecm.urdf"}"'))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = rcmarm.load_robot(toml)
    return robot, [str(w.message) for w in caught if "mesh" not in str(w.message)]


def test_the_classic_ecm_is_a_true_rcm_along_its_scope(tmp_path):
    robot, warned = _load(tmp_path)
    assert warned == []
    c = robot.check_rcm()
    # the scope axis passes the dVRK's RCM frame within ~0.12 mm (the URDF's rounding), while
    # the insertion joint's frame origin lies 61 mm beside it
    assert 5e-5 < c.max_axis_distance < 2e-4 and c.ok
    X = robot.fk(robot.home)
    ins = X[robot.arm.insertion_frame, :3, 3]
    a, u = robot.arm.instrument_lines(X)
    assert line_distances(ins, a, u) > 0.06
    assert c.pivot_distance < 2e-4 and c.pivot_offset < 2e-4


def test_auto_rcm_lands_on_the_dvrk_rcm(tmp_path):
    robot, warned = _load(tmp_path, **{'rcm_frame = "ECM_remote_center_link"':
                                       'rcm_frame = "auto"'})
    assert warned == []
    X = robot.fk(robot.home)
    d = np.linalg.norm(X[robot.arm.rcm_frame, :3, 3] - X[robot.frame_id("ECM_remote_center_link"),
                                                          :3, 3])
    assert d < 1e-4  # within 0.1 mm of the dVRK's (the issue asks 1 mm)
    assert robot.check_rcm().ok


def test_a_mislabelled_rcm_frame_warns_with_the_distance(tmp_path):
    robot, warned = _load(tmp_path, **{'rcm_frame = "ECM_remote_center_link"':
                                       'rcm_frame = "ECM_insertion_link"'})
    assert len(warned) == 1 and "61 mm from the instrument line" in warned[0]
    c = robot.check_rcm()
    assert not c.ok and c.max_axis_distance > 0.06


def test_the_tolerance_is_the_arm_descriptions(tmp_path):
    robot, _ = _load(tmp_path, **{"home =": "rcm_tolerance = 5e-5\nhome ="})
    c = robot.check_rcm()
    assert c.tolerance == 5e-5 and not c.ok  # 0.12 mm is above 0.05 mm
    with pytest.raises(rcmarm.ArmDescriptionError, match="rcm_tolerance"):
        _load(tmp_path, **{"home =": "rcm_tolerance = true\nhome ="})


def test_a_cartesian_link_named_as_the_rcm_warns(tmp_path):
    """On the bundled arm, a Cartesian link as rcm_frame is not on the instrument line."""
    src = rcmarm.model.bundled_model_path()
    text = src.read_text()
    assert 'rcm_frame = "rcm"' in text
    p = tmp_path / "arm.toml"
    p.write_text(text.replace('rcm_frame = "rcm"', 'rcm_frame = "Link3"').replace(
        'urdf = "', f'urdf = "{src.parent}/'))
    with pytest.warns(rcmarm.RcmarmWarning, match="from the instrument line"):
        rcmarm.load_robot(p)


def test_best_pivot_is_the_common_point_of_lines(rng):
    p = rng.normal(size=3)
    u = rng.normal(size=(20, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    a = p + u * rng.normal(size=(20, 1))  # points on lines through p
    q, miss = best_pivot(a, u)
    np.testing.assert_allclose(q, p, atol=1e-12)
    assert miss < 1e-12
    with pytest.raises(rcmarm.ArmDescriptionError, match="parallel"):
        best_pivot(a, np.tile(u[:1], (20, 1)))
