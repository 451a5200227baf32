"""Plans evaluated per second: a 200-port, 3-arm problem (the endoscope and two PSMs on the
box abdomen of tests/plan), on 2 Dask workers side by side with the same evaluation in one
process (``scheduler="process"``); the peak memory of this process (the workers hold one
task's data at a time: docs/planning.md, "Search at scale").

    PYTHONPATH=src python benchmarks/bench_planning.py
"""

from __future__ import annotations

import resource
import time

import numpy as np
import trimesh

from rcmarm.plan.patient import body_from_mesh, check_ports, targets_in
from rcmarm.plan.search import PlanParams, dvrk_plan_arms, plan_procedure


def problem():
    m = trimesh.creation.box(extents=[0.4, 0.4, 0.3])
    body = body_from_mesh(m.vertices, m.faces)
    g = np.arange(-7, 7) * 0.02 + 0.01  # 14 x 14 = 196 ports, plus 4
    X, Y = np.meshgrid(g, g, indexing="ij")
    P = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, 0.15)])
    P = np.vstack([P, [[0.0, 0.0, 0.15], [0.15, 0.0, 0.15], [0.0, 0.15, 0.15],
                       [-0.15, 0.0, 0.15]]])
    ports = check_ports(body, P, np.tile([0.0, 0.0, -1.0], (len(P), 1)))
    tg = targets_in(body, np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]]))
    arms = dvrk_plan_arms()
    return body, ports, tg, arms


def main() -> None:
    body, ports, tg, arms = problem()
    params = PlanParams(n_samples=2048, top=50)
    out = {}
    for label, kw in (("1 process", {"scheduler": "process"}),
                      ("2 workers", {"scheduler": None, "workers": 2, "progress": False})):
        t = time.perf_counter()
        r = plan_procedure(body, ports, tg, arms, params, **kw)
        dt = time.perf_counter() - t
        out[label] = r
        print(f"{label:>10}: {dt:7.1f} s, stages {r.meta['seconds']}")
        print(f"{label:>10}: {dt:7.1f} s, {r.meta['n_feasible']} feasible plans of "
              f"{r.meta['survivors']} surviving ports: {r.meta['n_feasible'] / dt:,.0f} plans/s")
    print("same table on both:", out["1 process"].equal(out["2 workers"]))
    print(f"peak memory of this process: "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
