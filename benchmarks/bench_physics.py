"""Physics in the loop: the arm in MuJoCo under rcmarm's controller (docs/physics.md).

    python benchmarks/bench_physics.py [--reaches 50] [--seed 0] [--model arm_v1]
                                       [--figure docs/img/physics_compare.png]

Prints Markdown tables:

1. speed: a 5 s reach (six waypoints) and a 5 s tracked trajectory at 1 kHz control, 0.5 ms
   physics; real-time factor per plant, beside MuJoCo's bare mj_step of the same model (the
   anchor, same process);
2. the README's default reach per plant: status, final error, RCM drift, port force, tracking;
3. servo bandwidth and gravity compensation against tracking (the default reach);
4. ``--reaches`` random reachable targets, spherical and full: converged count, final
   error, RCM drift and peak port force, kinematic vs MuJoCo.
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import mujoco
import numpy as np

import rcmarm
from rcmarm.control import make_controller
from rcmarm.export import to_mjcf
from rcmarm.sim import simulate
from rcmarm.sim.mujoco_plant import MujocoPlant

PORT = {"port_stiffness": 500.0, "port_damping": 5.0}  # N/m, N s/m
PLANTS = {
    "kinematic": lambda: None,
    "mujoco": lambda: MujocoPlant(**PORT),
    "mujoco + gravity comp.": lambda: MujocoPlant(gravity_compensation=True, **PORT),
}


def reachable_target(robot, rng, frac=0.12):
    """FK of a random configuration near home over the spherical arm's joints (as
    benchmarks/convergence.py): a target both the spherical and the full mode can reach."""
    ctrl = make_controller("spherical", robot=robot)
    js = list(ctrl.mode.joints(robot))
    span = np.minimum(robot.upper - robot.lower, 2 * np.pi)[js]
    q = robot.home.copy()
    q[js] += rng.uniform(-frac, frac, len(js)) * span
    return robot.pose(np.clip(q, robot.lower, robot.upper), robot.arm.eef_frame)


def default_target(robot):
    X = robot.pose(robot.home, robot.arm.eef_frame)
    X[:3, 3] += [0.02, 0.01, -0.03]
    return X


def plant_figures(r):
    s = r.summary()
    drift = s.get("max_shaft_distance", r.rcm_drift)
    return (s.get("max_tracking_error", 0.0), drift, s.get("max_port_force", 0.0))


def speed(robot):
    """Real-time factor: simulated time / wall time of a 5 s reach (six reaches back and forth
    between home and the default target, waypoints reached in turn), and of a 5 s tracked
    trajectory (a 1 cm circle; the controller's feed-forward of the trajectory costs the same
    on every plant), 1 kHz control, 0.5 ms physics; the bare mj_step loop of the same model
    (10 000 steps = 5 s) in the same process is the anchor."""
    X0 = default_target(robot)
    Xh = robot.pose(robot.home, robot.arm.eef_frame)
    reach = [X0, Xh] * 3
    T = 5.0

    def circle(t):
        X = X0.copy()
        X[:3, 3] += 0.01 * np.array([math.cos(2 * math.pi * t / T) - 1.0,
                                     math.sin(2 * math.pi * t / T), 0.0])
        return X

    m = to_mjcf(robot).compile()
    d = mujoco.MjData(m)
    bare = math.inf
    for _ in range(3):
        d.qpos[:] = robot.q_urdf(robot.home)
        d.ctrl[:] = robot.home
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, 10000)
        bare = min(bare, time.perf_counter() - t0)
    print("### Speed: real-time factor, 1 kHz control, 0.5 ms physics (best of 3)\n")
    print("| run | plant | simulated [s] | wall [s] | real-time factor | wall per simulated "
          "s, × bare mj_step |")
    print("|---|---|---|---|---|---|")
    print(f"| bare `mj_step` × 10 000 (the anchor) | - | 5.000 | {bare:.3f} | {T / bare:.0f}× "
          "| 1.0 |")
    plants = {"kinematic (inline)": (lambda: None, 1), "mujoco": (lambda: MujocoPlant(), 1),
              "mujoco, log every 10th step": (lambda: MujocoPlant(), 10),
              "mujoco + gravity comp.": (lambda: MujocoPlant(gravity_compensation=True), 1),
              "mujoco + port (force every physics step)": (lambda: MujocoPlant(**PORT), 1)}
    for run, target, T_max in (("5 s reach (6 waypoints)", reach, 10.0),
                               ("5 s trajectory", circle, T)):
        for name, (make, every) in plants.items():
            best, sim_t = math.inf, 0.0
            for _ in range(3):
                plant = make()
                t0 = time.perf_counter()
                r = simulate(robot, None, target, mode="spherical", max_time=T_max,
                             plant=plant, log_every=every)
                best = min(best, time.perf_counter() - t0)
                sim_t = r.steps * r.params["dt"]
            assert r.status in ("converged", "completed"), r.reason
            print(f"| {run} | {name} | {sim_t:.3f} | {best:.3f} | {sim_t / best:.0f}× | "
                  f"{best / sim_t / (bare / T):.2f} |")
    t0 = time.perf_counter()
    MujocoPlant().start(robot, robot.home)
    print(f"\nStarting the MuJoCo plant (export, two compiles): "
          f"{(time.perf_counter() - t0) * 1e3:.0f} ms, included above.\n")


def default_reach(robot):
    X = default_target(robot)
    print("### The default reach (README: offset 0.02 0.01 −0.03 m), port 500 N/m, 5 N s/m\n")
    print("| mode | plant | status | steps | final pos. error [mm] | RCM drift [mm] | "
          "peak port force [N] | max tracking error [mrad, mm] |")
    print("|---|---|---|---|---|---|---|---|")
    runs = {}
    for mode in ("spherical", "full"):
        for name, make in PLANTS.items():
            r = simulate(robot, None, X, mode=mode, plant=make())
            trk, drift, force = plant_figures(r)
            print(f"| {mode} | {name} | {r.status} | {r.steps} | "
                  f"{r.final_position_error * 1e3:.4f} | {drift * 1e3:.3g} | {force:.3g} | "
                  f"{trk * 1e3:.3g} |")
            if mode == "spherical":
                runs[name] = r
    extra = {"latency 2 + noise 20 µrad": dict(noise=2e-5, latency=2, seed=1)}
    for name, kw in extra.items():
        r = simulate(robot, None, X, mode="spherical", plant=MujocoPlant(**PORT), **kw)
        trk, drift, force = plant_figures(r)
        print(f"| spherical | mujoco, {name} | {r.status} | {r.steps} | "
              f"{r.final_position_error * 1e3:.4f} | {drift * 1e3:.3g} | {force:.3g} | "
              f"{trk * 1e3:.3g} |")
    print()
    return runs


def gains(robot):
    X = default_target(robot)
    print("### Servo bandwidth and gravity compensation (default reach, spherical, port on)\n")
    print("| bandwidth [Hz] | gravity comp. | status | steps | final pos. error [mm] | "
          "RCM drift [mm] | peak port force [N] | max tracking error [mrad, mm] | "
          "sag at start [mm, mrad] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for bw in (5.0, 10.0, 20.0, 40.0):
        for comp in (False, True):
            plant = MujocoPlant(servo_bandwidth=bw, gravity_compensation=comp, **PORT)
            r = simulate(robot, None, X, mode="spherical", plant=plant)
            trk, drift, force = plant_figures(r)
            # the sag: the arm at rest under gravity, 0.3 s after the start
            p = MujocoPlant(servo_bandwidth=bw, gravity_compensation=comp)
            p.start(robot, robot.home)
            for _ in range(300):
                p.advance(0.001)
            sag = np.abs(p.read().q - robot.home).max()
            print(f"| {bw:g} | {'yes' if comp else 'no'} | {r.status} | {r.steps} | "
                  f"{r.final_position_error * 1e3:.4f} | {drift * 1e3:.3g} | {force:.3g} | "
                  f"{trk * 1e3:.3g} | {sag * 1e3:.3g} |")
    print()


def random_reaches(robot, n, seed):
    print(f"### {n} random reachable targets (seed {seed}), port 500 N/m, 5 N s/m\n")
    print("| mode | plant | converged | median steps | worst final pos. error [mm] | "
          "worst RCM drift [mm] | worst peak port force [N] | wall [s] |")
    print("|---|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(seed)
    targets = [reachable_target(robot, rng) for _ in range(n)]
    for mode in ("spherical", "full"):
        for name, make in PLANTS.items():
            t0 = time.perf_counter()
            rs = [simulate(robot, None, X, mode=mode, plant=make(), max_time=10.0)
                  for X in targets]
            wall = time.perf_counter() - t0
            ok = [r for r in rs if r.converged]
            figs = [plant_figures(r) for r in rs]
            others = sorted({r.status for r in rs} - {"converged"})
            why = f" ({', '.join(others)})" if others else ""
            print(f"| {mode} | {name} | {len(ok)}/{n}{why} | "
                  f"{int(np.median([r.steps for r in ok])) if ok else '-'} | "
                  f"{max((r.final_position_error for r in ok), default=math.nan) * 1e3:.4f} | "
                  f"{max(f[1] for f in figs) * 1e3:.3g} | {max(f[2] for f in figs):.3g} | "
                  f"{wall:.1f} |")
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reaches", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default=None)
    ap.add_argument("--figure", default=None, help="write the comparison figure (PNG) here")
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        robot = rcmarm.load_robot(args.model)
    print(f"model {robot.name}, MuJoCo {mujoco.__version__}, numpy {np.__version__}\n")
    speed(robot)
    runs = default_reach(robot)
    gains(robot)
    random_reaches(robot, args.reaches, args.seed)
    if args.figure:
        from rcmarm.viz.physics import plot_compare

        path = plot_compare(runs, args.figure, title=f"{robot.name}: the default reach, "
                                                      "spherical, kinematic vs MuJoCo")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
