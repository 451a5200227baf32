"""A tour of the kinematics of the bundled Arm V1.0: FK, coupling, the document's Jacobians.

    python examples/kinematics_tour.py
"""

import numpy as np

import rcmarm

robot = rcmarm.load_robot()  # the bundled Arm V1.0 (arm_v1.toml + arm_v1.urdf)
print(robot)
print("actuated joints:", ", ".join(robot.actuated_joint_names))
print("coupling A (eq. 2):", robot.coupling.A.shape, "- column of Joint7:",
      robot.coupling.A[:, robot.joint_id("Joint7")][6:9])

q = robot.home.copy()
q[robot.joint_id("Joint7")] = 0.2  # pitch the parallelogram
X_eef = robot.pose(q, "Link13")  # end effector: origin of the distal wrist axis
X_rcm = robot.pose(q, "rcm")
print("end effector position [m]:", np.round(X_eef[:3, 3], 4))
print("RCM position [m]:        ", np.round(X_rcm[:3, 3], 4))

# The document's Jacobians (eqs. 7-14), base frame, rows [v; w]
for which in ("car5", "car6", "rcm", "all"):
    J = robot.arm_jacobian(q, which)
    cols = [robot.actuated_joint_names[i] for i in robot.arm.indices(which)]
    print(f"J_{which}: {J.shape}, columns {cols[0]}..{cols[-1]}")

# The geometric J_all equals the exact frame Jacobian; the draft's literal one does not.
J_all = robot.arm_jacobian(q, "all")
J_exact = robot.jacobian(q, "Link13")
J_lit = robot.arm_jacobian(q, "all", method="literal")
print("|J_all - J_exact| =", np.abs(J_all - J_exact).max())
print("|J_literal - J_exact| =", np.abs(J_lit - J_exact).max(), "(see docs/kinematics.md)")

# The RCM property: the instrument axis passes through the RCM point for every roll/pitch
print(robot.check_rcm())

# Batched FK: many configurations in one call
Q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (10000, robot.n))
P = robot.fk_batch(Q, "Link13")[:, :3, 3]
print("workspace sample: tip x range [m]", P[:, 0].min().round(3), P[:, 0].max().round(3))
