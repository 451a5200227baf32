"""The same reach on the perfect plant and in MuJoCo (gravity, servos, the port in the tissue),
then the comparison figure.

    python examples/physics_reach.py [OUT_DIR]
"""

import sys
from pathlib import Path

import rcmarm
from rcmarm.sim import simulate
from rcmarm.sim.mujoco_plant import MujocoPlant
from rcmarm.viz.physics import plot_compare, plot_plant

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/example_physics")
robot = rcmarm.load_robot()
X_ref = robot.pose(robot.home, "Link13")
X_ref[:3, 3] += [0.02, 0.01, -0.03]

port = {"port_stiffness": 500.0, "port_damping": 5.0}  # the incision: 500 N/m, 5 N s/m
runs = {
    "kinematic": simulate(robot, None, X_ref),
    "mujoco": simulate(robot, None, X_ref, plant=MujocoPlant(**port)),
    "mujoco + gravity comp.": simulate(robot, None, X_ref,
                                       plant=MujocoPlant(gravity_compensation=True, **port)),
}
for name, r in runs.items():
    s = r.summary()
    print(f"{name:24s} {r.status} in {r.steps} steps, final error "
          f"{r.final_position_error * 1e3:.3f} mm, RCM drift {r.rcm_drift * 1e3:.3g} mm, "
          f"peak port force {s.get('max_port_force', 0.0):.3g} N")
print("wrote", plot_compare(runs, out / "compare.png"), plot_plant(runs["mujoco"],
                                                                   out / "plant.png"))
