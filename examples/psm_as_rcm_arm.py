"""Any URDF arm of the same kind: the dVRK PSM described by a small TOML beside its URDF.

    python examples/psm_as_rcm_arm.py
"""

from pathlib import Path

import numpy as np

import rcmarm
from rcmarm.sim import simulate

toml = Path(__file__).resolve().parents[1] / "tests" / "data" / "dvrk_psm" / "psm.toml"
robot = rcmarm.load_robot(toml)  # warns once: the dVRK meshes are not bundled
print(robot, "- mimic joints resolved:", robot.coupling.mimics().keys())
print(robot.check_rcm())
q = robot.home.copy()
q[[0, 1, 4]] += [0.2, -0.1, 0.3]
X_ref = robot.pose(q, robot.arm.eef_frame)
r = simulate(robot, None, X_ref, mode="spherical")
print(r.status, r.steps, "steps; RCM drift", r.rcm_drift, "m; final q",
      np.round(r.q[-1], 3))
