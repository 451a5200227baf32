"""The plant contract and the kinematic plant (the perfect integrator of simulate)."""

import math

import numpy as np
import pytest

import rcmarm
from rcmarm.exceptions import ConfigurationError
from rcmarm.sim import KinematicPlant, Plant, make_plant


@pytest.fixture(scope="module")
def robot():
    return rcmarm.load_robot()


def test_kinematic_plant_follows_the_set_point(robot):
    p = make_plant("kinematic")
    p.start(robot, robot.home)
    q_des = robot.home + 1e-3
    p.write(q_des, np.zeros(robot.n))
    p.advance(0.002)
    s = p.read()
    assert s.t == pytest.approx(0.002)
    np.testing.assert_array_equal(s.q, q_des)
    np.testing.assert_allclose(s.qd, 0.5, rtol=1e-12)  # 1e-3 / 2 ms


def test_servo_plant_is_a_first_order_lag(robot):
    tau, dt = 0.01, 0.001
    p = KinematicPlant(servo_tau=tau)
    p.start(robot, robot.home)
    p.write(robot.home + 1e-3, np.zeros(robot.n))
    for _ in range(10):
        p.advance(dt)
    # after 10 ms = tau the joints have moved 1 - e^-1 of the step
    np.testing.assert_allclose(p.read().q - robot.home, 1e-3 * (1 - math.exp(-1)), rtol=1e-9)


def test_read_returns_copies(robot):
    p = make_plant(None)
    p.start(robot, robot.home)
    s = p.read()
    s.q[:] = 99.0
    np.testing.assert_array_equal(p.read().q, robot.home)


def test_bad_plants_and_set_points(robot):
    with pytest.raises(ConfigurationError, match="unknown plant"):
        make_plant("bullet")
    with pytest.raises(ConfigurationError, match="servo_tau"):
        KinematicPlant(servo_tau=-1.0)
    p = make_plant("kinematic")
    assert make_plant(p) is p and isinstance(p, Plant)
    p.start(robot, robot.home)
    with pytest.raises(ConfigurationError, match="finite"):
        p.write(np.full(robot.n, np.nan), np.zeros(robot.n))
    with pytest.raises(ConfigurationError):
        p.write(np.zeros(3), np.zeros(3))
