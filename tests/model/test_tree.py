"""The compiled kinematic tree: frame order, parents, chains."""

from __future__ import annotations

import numpy as np
import pytest

from rcmarm.model import parse_urdf_string
from rcmarm.model.tree import FIXED, PRISMATIC, REVOLUTE, KinematicTree

XML = ('<robot name="t">' + "".join(f'<link name="{n}"/>' for n in "edcba") +
       '<joint name="ja" type="revolute"><parent link="a"/><child link="b"/>'
       '<limit lower="-1" upper="1"/></joint>'
       '<joint name="jc" type="fixed"><parent link="a"/><child link="c"/></joint>'
       '<joint name="jd" type="prismatic"><parent link="b"/><child link="d"/>'
       '<limit lower="-1" upper="1"/></joint>'
       '<joint name="je" type="continuous"><parent link="c"/><child link="e"/></joint>'
       "</robot>")


def test_depth_first_order_children_in_file_order():
    tree = KinematicTree.from_urdf(parse_urdf_string(XML))
    assert tree.frame_names == ("a", "b", "d", "c", "e")
    assert tree.joint_names == (None, "ja", "jd", "jc", "je")
    np.testing.assert_array_equal(tree.parent, [-1, 0, 1, 0, 3])
    np.testing.assert_array_equal(tree.jtype, [FIXED, REVOLUTE, PRISMATIC, FIXED, REVOLUTE])
    assert tree.moving_joint_names == ("ja", "jd", "je")
    np.testing.assert_array_equal(tree.qidx, [-1, 0, 1, -1, 2])
    np.testing.assert_array_equal(tree.moving_frame, [1, 2, 4])
    np.testing.assert_array_equal(tree.chain(4), [0, 3, 4])
    np.testing.assert_array_equal(tree.chain(0), [0])
    assert tree.n_frames == 5


def test_extra_frames():
    X = np.eye(4)
    X[:3, 3] = [0.1, 0.2, 0.3]
    tree = KinematicTree.from_urdf(parse_urdf_string(XML), extra_frames=(("x", "b", X),))
    i = tree.frame_names.index("x")
    assert tree.frame_names[tree.parent[i]] == "b"
    assert tree.qidx[i] == -1 and tree.jtype[i] == FIXED
    np.testing.assert_array_equal(tree.X0[i], X)


def test_arrays_are_read_only():
    tree = KinematicTree.from_urdf(parse_urdf_string(XML))
    with pytest.raises(ValueError):
        tree.X0[0, 0, 0] = 2.0
