"""Capsules fitted to the links' meshes (issue #12): how tight, and how long the fit takes.

    python benchmarks/bench_capsule_fit.py                     # the bundled PSM Classic
    python benchmarks/bench_capsule_fit.py arm_v1 dvrk_psm_classic

For every link of each model with usable geometry (``rcmarm.geometry.link_capsules``): the
source (``<collision>`` or ``<visual>``), the distinct vertices, the fitted radius and segment
length, the capsule's volume against the convex hull's (scipy, Qhull) with the axis refinement
and without it (the best of the principal and coordinate axes only), the largest distance of a
vertex from the segment less the radius (≤ 0: every vertex inside), and the fit's wall time
(one run, cold; the machine is shared: read the times as orders of magnitude).

Prints markdown tables (docs/safety.md, "Capsules fitted to the links' geometry").
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from scipy.spatial import ConvexHull

import rcmarm
from rcmarm.geometry import capsule_volume, fit_capsule
from rcmarm.geometry.fit import segment_distances
from rcmarm.geometry.links import fit_link
from rcmarm.model.urdf import RcmarmWarning


def table(model: str) -> list[str]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RcmarmWarning)  # meshes that are not bundled
        robot = rcmarm.load_robot(model)
    rows = ["| link | source | vertices | radius [mm] | segment [mm] | capsule [cm³] | hull [cm³] "
            "| capsule / hull | without refinement | worst vertex − r [µm] | read + fit [ms] |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    total = 0.0
    for link in robot.urdf.links:
        t0 = time.perf_counter()
        f = fit_link(robot, link.name)
        dt = time.perf_counter() - t0
        total += dt
        if f.capsule is None or f.vertices is None:
            continue
        c, V = f.capsule, f.vertices
        hull = ConvexHull(V).volume
        vol = capsule_volume(c.a, c.b, c.radius)
        a0, b0, r0 = fit_capsule(V, refine=False)
        worst = float(np.max(segment_distances(V, c.a, c.b))) - c.radius
        rows.append(f"| `{link.name}` | {f.source} | {len(np.unique(V, axis=0))} | "
                    f"{1e3 * c.radius:.1f} | {1e3 * np.linalg.norm(np.subtract(c.b, c.a)):.1f} | "
                    f"{1e6 * vol:.1f} | {1e6 * hull:.1f} | {vol / hull:.2f} | "
                    f"{capsule_volume(a0, b0, r0) / hull:.2f} | {1e6 * worst:.1e} | "
                    f"{1e3 * dt:.0f} |")
    rows.append(f"\n{model}: every link fitted in {total:.2f} s")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="*", default=["dvrk_psm_classic"])
    args = ap.parse_args()
    for m in args.models:
        print(f"\n### {m}\n")
        print("\n".join(table(m)))


if __name__ == "__main__":
    main()
