"""Reach a target with the spherical arm while the Cartesian arm holds the RCM still.

    python examples/reach_target.py [OUT_DIR]
"""

import sys

import rcmarm
from rcmarm.control import ResolvedRates, ResolvedRatesParams
from rcmarm.kinematics.so3 import exp_so3
from rcmarm.sim import save_run, simulate

out = sys.argv[1] if len(sys.argv) > 1 else "out/example_reach"
robot = rcmarm.load_robot()
X_ref = robot.pose(robot.home, "Link13")
X_ref[:3, 3] += [0.02, -0.01, -0.02]  # 3 cm away
X_ref[:3, :3] = exp_so3([0.0, 0.3, 0.2]) @ X_ref[:3, :3]  # and turned by 0.36 rad

ctrl = ResolvedRates("spherical", params=ResolvedRatesParams(v_max=0.04, w_max=0.8))
result = simulate(robot, None, X_ref, controller=ctrl, max_time=5.0)
print(result.status, "-", result.reason)
print(f"{result.steps} steps, final error {result.final_position_error * 1e3:.3f} mm / "
      f"{result.final_orientation_error * 1e3:.3f} mrad, RCM drift {result.rcm_drift:.1e} m")
summary = save_run(result, out)
print("log:", summary["log"])
