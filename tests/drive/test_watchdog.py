"""A client killed (SIGKILL) mid-stream: its arm stops within one stream timeout of the last
message the server received, where it is, not where the stream pointed."""

import subprocess
import sys
import textwrap
import time

import numpy as np

from helpers import wait_for
from rcmarm.drive import Arm, Server
from rcmarm.sim import KinematicPlant


class _LoggingPlant(KinematicPlant):
    """The kinematic plant, keeping q after every period (index: the period)."""

    def start(self, robot, q0):
        super().start(robot, q0)
        self.log = [self._q.copy()]

    def advance(self, dt):
        super().advance(dt)
        self.log.append(self._q.copy())


# One set-point 30 mm away, streamed at 1 kHz until killed (the case: the arm used to
# travel the whole way after the kill).
_CLIENT = textwrap.dedent("""
    import sys, time
    import rcmarm
    arm = rcmarm.connect(sys.argv[1], "psm1")
    X = arm.measured_cp()
    X[0, 3] += 0.03
    arm.servo_cp(X)
    print("streaming", flush=True)
    while True:
        arm.servo_cp(X)
        time.sleep(0.001)
""")


def test_a_killed_client_s_arm_stops_within_one_stream_timeout(tmp_path):
    plant = _LoggingPlant()
    arm = Arm(name="psm1", plant=plant, servo_step=(0.05, 0.5))
    script = tmp_path / "client.py"
    script.write_text(_CLIENT)
    with Server(arm, "tcp://127.0.0.1:0") as server:
        X0 = arm.measured_cp()
        p = subprocess.Popen([sys.executable, str(script), server.address],
                             stdout=subprocess.PIPE, text=True)
        try:
            assert p.stdout.readline().strip() == "streaming"
            # let it drive the arm some millimetres toward the far set-point
            assert wait_for(lambda: arm.measured_cp()[0, 3] - X0[0, 3] > 0.004, 20.0)
        finally:
            p.kill()  # SIGKILL: no goodbye
            p.wait()
        assert wait_for(lambda: arm.stream_stats()["timed_out"] >= 1, 10.0)
        last, held = arm.last_stream_timeout
        time.sleep(0.2)
        # stopped within one stream timeout (in the loop's periods) of the last message
        assert (held - last) * arm.dt <= arm.stream_timeout + 2 * arm.dt
        # where it was: the set-point became the measured position and it has not moved since
        q_held = plant.log[held]
        np.testing.assert_allclose(arm.setpoint_jp(), q_held, atol=1e-12)
        np.testing.assert_allclose(arm.measured_jp(), q_held, atol=1e-12)
        # the travel after the last message: at most the controller's speed for that long
        x = [arm.robot.pose(q, arm.robot.arm.eef_frame)[0, 3] for q in (plant.log[last], q_held)]
        v_max = arm.controller.params.v_max
        assert x[1] - x[0] <= v_max * (arm.stream_timeout + 2 * arm.dt) + 1e-9
        # far short of where the stream pointed
        assert X0[0, 3] + 0.03 - arm.measured_cp()[0, 3] > 0.01
        assert arm.incision_distance() <= 1e-6
