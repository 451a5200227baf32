"""rcmarm's task-priority controller driving a ROS arm through the ``ros`` plant.

``python closed_loop.py NS OFFSET_JSON``: an rcmarm.Arm on the arm served at NS, with the
stack rcm, forbidden sphere, pose, ... (the sphere in the straight line's way); one move_cp.
Prints one JSON object: the move's status, the goal, the final measured pose, the sphere.
"""

import json
import sys
import warnings

import rcmarm
from rcmarm.control import TaskPriority
from rcmarm.control.stack import below_rcm, build_stack
from rcmarm.control.tasks import ForbiddenSphere
from rcmarm.ros.plant import RosPlant

warnings.simplefilter("ignore")
ns = sys.argv[1]
use_sphere = sys.argv[2] == "sphere"
robot = rcmarm.load_robot("dvrk_psm_classic")
X0 = robot.pose(robot.home, robot.arm.eef_frame)
tip = X0[:3, 3]
target = X0.copy()
target[:3, 3] += [0.04, 0.01, -0.005]
center = tip + [0.02, 0.004, -0.0025]
sphere = ForbiddenSphere(center, radius=0.006)
tasks = below_rcm(build_stack().tasks, [sphere]) if use_sphere else build_stack().tasks
arm = rcmarm.Arm(robot, plant=RosPlant(ns), controller=TaskPriority(tasks), mode="full")
arm.start()
try:
    h = arm.move_cp(target)
    h.wait(60)
    out = {"status": h.status, "reason": getattr(h, "reason", ""), "fault": arm.fault,
           "goal": target[:3, 3].tolist(), "measured": arm.measured_cp()[:3, 3].tolist(),
           "center": center.tolist(), "radius": 0.006, "d_safe": sphere.d_safe,
           "published": arm.plant.published}
finally:
    arm.stop()
print(json.dumps(out))
