"""Exports with units and safe MATLAB names (issue #23.7): joint names of 29+ characters and
names that differ only in a character MATLAB cannot hold (``instrument-roll``,
``instrument_roll``) export to ``.mat`` without a crash and without losing a column; the
names follow one documented rule and their mapping is stored; Parquet and ``.mat`` carry each
column's unit."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import rcmarm
from rcmarm import load_robot
from rcmarm.sim.log import MAT_NAME_MAX, export_log, log_table, log_units, mat_names


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def hostile(robot):
    """A run whose joints have long names and two that clash once made MATLAB names."""
    X = robot.fk(robot.home)[-1].copy()
    X[:3, 3] += [0.003, 0, 0]
    r = rcmarm.sim.simulate(robot, robot.home, X, max_time=0.02)
    names = list(r.joint_names)
    names[0] = "a_very_long_joint_name_of_the_set_up_arm_number_one_x"  # 53 characters
    names[1] = "a_very_long_joint_name_of_the_set_up_arm_number_one_y"
    names[2], names[3] = "instrument-roll", "instrument_roll"
    return dataclasses.replace(r, joint_names=tuple(names))


def test_mat_names_are_unique_short_and_follow_the_rule():
    names = ["t", "instrument_roll", "instrument-roll", "1st", "x" * 80, "x" * 80 + "y",
             "qd_" + "j" * 61, "ünï"]
    m = mat_names(names)
    out = list(m.values())
    assert len(set(out)) == len(names) and all(len(n) <= MAT_NAME_MAX for n in out)
    assert all(n[0].isalpha() and all(c.isalnum() or c == "_" for c in n) and n.isascii()
               for n in out)
    assert m["t"] == "t" and m["instrument_roll"] == "instrument_roll"  # the first keeps it
    assert m["instrument-roll"].startswith("instrument_roll_") and len(m["instrument-roll"]) \
        == len("instrument_roll") + 9
    assert m["1st"] == "c_1st"
    assert mat_names(names) == m  # deterministic


def test_mat_export_keeps_every_column_with_its_name_and_unit(hostile, robot, tmp_path):
    from scipy.io import loadmat

    p = export_log(hostile, tmp_path / "log.mat", joint_types=robot.joint_types)
    z = loadmat(p, simplify_cells=True)
    cols = log_table(hostile)
    table = z["log_columns"]
    assert len(table) == len(cols) == len(z["log"])  # no column lost
    back = {row[0]: row[1] for row in table}
    assert set(back.values()) == set(cols)
    for mat, orig in back.items():
        if cols[orig].dtype.kind != "U":
            np.testing.assert_array_equal(np.ravel(z["log"][mat]), cols[orig])
    units = {row[1]: row[2] for row in table}
    assert units["t"] == "s" and units["position_error"] == "m"
    assert units["orientation_error"] == "rad" and units["v_x"] == "m/s"
    types = dict(zip(hostile.joint_names, robot.joint_types, strict=True))
    for j, t in types.items():
        assert units[j] == ("m" if t == "prismatic" else "rad")
        assert units[f"qd_{j}"] == ("m/s" if t == "prismatic" else "rad/s")
    assert z["units"][mat_names(list(cols))["t"]] == "s"


def test_parquet_carries_units(hostile, robot, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    p = export_log(hostile, tmp_path / "log.parquet", joint_types=robot.joint_types)
    schema = pq.read_schema(p)
    units = log_units(hostile, robot.joint_types)
    assert len(schema.names) == len(units)
    for f in schema:
        assert f.metadata[b"unit"].decode() == units[f.name]
    assert json.loads(schema.metadata[b"rcmarm.units"]) == units
    assert units["instrument-roll"] in ("rad", "m")
