"""``rcmarm plan``: plan a procedure on a body mesh (docs/planning.md): the endoscope's and
the instruments' ports, ranked, written as plans.csv, plan.zarr (a verified store), the best
plan as scene.toml (``rcmarm simulate --scene`` / ``rcmarm view --scene``), plan.png and
summary.json; ``--view`` then shows the best plan on the body mesh in the browser."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

__all__ = ["register"]


def cmd_plan(args: argparse.Namespace) -> int:
    from ..outdir import claimed
    from ..plan.export import plan_scene
    from ..plan.patient import load_body, sample_ports, targets_in
    from ..plan.search import PlanParams, dvrk_plan_arms, plan_procedure
    from ..study.ports import Box, Ellipsoid
    from .study import _write_csv

    body = load_body(args.body, scale=args.scale)
    lo, hi = body.vertices.min(axis=0), body.vertices.max(axis=0)
    region = None if args.region is None else Box(tuple(args.region[:3]), tuple(args.region[3:]))
    ports = sample_ports(body, args.spacing, region, up=tuple(args.up),
                         max_tilt=math.radians(args.max_tilt))
    c = args.target
    tgt = targets_in(body, Ellipsoid(tuple(c[:3]), (c[3], c[3], c[3])) if c[3] > 0
                     else np.array([c[:3]]), n=args.n_targets)
    arms = dvrk_plan_arms(args.instruments, args.camera, args.instrument)
    params = PlanParams(min_spacing=args.min_spacing, n_samples=args.samples, top=args.top,
                        triangulation=(math.radians(args.band[0]), math.radians(args.band[1])))
    with claimed(args.out, "plan", "--out") as out:
        res = plan_procedure(body, ports, tgt, arms, params, scheduler=args.scheduler,
                             workers=args.workers, store=out / "plan.zarr",
                             resume=out / "tasks")
        files = [out / "plan.zarr"]
        if len(res):
            _write_csv(out / "plans.csv", res.rows())
            from ..plan.figures import plan_figure

            files += [out / "plans.csv", plan_scene(res, arms, body, out / "scene.toml"),
                      plan_figure(res, out / "plan.png")]
        summary = {"body": str(args.body), "bounds": [lo.tolist(), hi.tolist()],
                   "ports": len(ports), "targets": len(tgt), "plans": len(res),
                   "n_feasible": res.meta["n_feasible"], "survivors": res.meta["survivors"],
                   "best": res.plan(0) if len(res) else None,
                   "files": [str(f.resolve()) for f in files]}
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"plan on {args.body}: {len(ports)} ports, {len(tgt)} targets, "
          f"{res.meta['n_feasible']} feasible plan(s)")
    for i, row in enumerate(res.rows()[: args.print_top]):
        p = res.plan(i)
        print(f"  {i}: " + " ".join(f"{a}={k}" for a, k in p.items())
              + f" cost {row['cost']:.4f} spacing {row['spacing'] * 100:.1f} cm "
              f"triangulation {math.degrees(row['triangulation_min']):.0f}-"
              f"{math.degrees(row['triangulation_max']):.0f} deg "
              f"clearance {row['clearance'] * 1000:.1f} mm")
    if not len(res):
        print("  no feasible plan (see summary.json's survivors: the ports left per arm)")
    print(f"wrote {out}")
    if args.view and len(res):
        return _view(args, out / "scene.toml", body, res)
    return 0


def _view(args: argparse.Namespace, scene_file, body, res) -> int:
    """The best plan in the scene viewer, on the body mesh, until Ctrl-C."""
    from ..viz.plan3d import draw_plan
    from ..viz.scene_viewer import SceneViewer
    from .view import _serve

    viewer = SceneViewer(scene_file, host="127.0.0.1", port=args.port)
    draw_plan(viewer.server.scene, body.vertices, body.faces, res.ports, res.plan(0),
              res.targets, frame=body.frame, camera=res.arm_names[0])
    print(f"rcmarm plan: the best plan at {viewer.url}  (Ctrl-C to stop)", flush=True)
    return _serve(viewer)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``plan``."""
    p = sub.add_parser("plan", help="plan a procedure: endoscope and instrument ports on a "
                                    "body mesh (docs/planning.md)")
    p.add_argument("body", help="the body-surface mesh (STL, OBJ, PLY), patient frame [m]")
    p.add_argument("--out", required=True, help="output folder (plan.zarr, plans.csv, "
                                                "scene.toml, summary.json)")
    p.add_argument("--target", type=float, nargs=4, required=True,
                   metavar=("X", "Y", "Z", "R"), help="target sphere: centre and radius [m] "
                                                      "(R = 0: one point)")
    p.add_argument("--n-targets", type=int, default=5, help="points of the target (default 5)")
    p.add_argument("--region", type=float, nargs=6, default=None,
                   metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                   help="the box of the surface where ports may go [m] (default: all)")
    p.add_argument("--up", type=float, nargs=3, default=(0.0, 0.0, 1.0),
                   help="the side the arms come from (default 0 0 1)")
    p.add_argument("--max-tilt", type=float, default=60.0,
                   help="ports where the surface is within this of --up [deg] (default 60)")
    p.add_argument("--spacing", type=float, default=0.02,
                   help="candidate port spacing [m] (default 0.02)")
    p.add_argument("--scale", type=float, default=1.0, help="mesh units to m (0.001: mm)")
    p.add_argument("--min-spacing", type=float, default=0.08,
                   help="least distance between two ports of a plan [m] (default 0.08)")
    p.add_argument("--band", type=float, nargs=2, default=(45.0, 75.0),
                   help="triangulation band [deg] (default 45 75)")
    p.add_argument("--camera", default="dvrk_ecm_classic", help="the endoscope arm's model")
    p.add_argument("--instrument", default="dvrk_psm_classic", help="the instruments' model")
    p.add_argument("--instruments", type=int, default=2, choices=(1, 2, 3))
    p.add_argument("--samples", type=int, default=4096,
                   help="configurations of each arm's port study (default 4096)")
    p.add_argument("--top", type=int, default=50, help="plans kept (default 50)")
    p.add_argument("--print-top", type=int, default=5, help="plans printed (default 5)")
    p.add_argument("--scheduler", default="process",
                   help="'process' (default), or tcp://HOST:PORT of a Dask scheduler")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--view", action="store_true",
                   help="then show the best plan in the browser viewer, on the body mesh")
    p.add_argument("--port", type=int, default=8080, help="the viewer's port (default 8080)")
    p.set_defaults(func=cmd_plan)
