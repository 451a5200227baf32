"""The physics figures: the plant panels of a MuJoCo run and the kinematic-vs-MuJoCo
comparison, written as PNG files whole (headless, Agg)."""

from __future__ import annotations

import numpy as np
import pytest

import rcmarm
from rcmarm.exceptions import RcmarmError
from rcmarm.sim import simulate
from rcmarm.sim.mujoco_plant import MujocoPlant
from rcmarm.viz.physics import compare_figure, plant_figure, plot_compare, plot_plant


@pytest.fixture(scope="module")
def runs():
    robot = rcmarm.load_robot()
    X = robot.pose(robot.home, "Link13")
    X[:3, 3] += [0.02, 0.01, -0.03]
    return {"kinematic": simulate(robot, None, X),
            "mujoco": simulate(robot, None, X, plant=MujocoPlant(port_stiffness=500.0))}


def test_plant_figure(runs, tmp_path):
    fig = plant_figure(runs["mujoco"])
    ax1, ax2, ax3 = fig.axes
    assert len(ax1.lines) == 11  # one tracking error per actuated joint
    assert len(ax2.lines) == 2 and len(ax3.lines) == 1
    force = runs["mujoco"].plant_series["port_force"]
    assert np.array_equal(ax3.lines[0].get_ydata(), force)
    p = plot_plant(runs["mujoco"], tmp_path / "plant.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(RcmarmError, match="no plant series"):
        plant_figure(runs["kinematic"])


def test_compare_figure(runs, tmp_path):
    fig = compare_figure(runs, title="t")
    assert len(fig.axes[0].lines) == 3  # two runs and p_eps
    p = plot_compare(runs, tmp_path / "cmp.png")
    assert p.stat().st_size > 1000 and not list(tmp_path.glob(".*"))
    with pytest.raises(RcmarmError):
        compare_figure({})
