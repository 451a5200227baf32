"""Drive the bundled arm remotely through a square in the patient (docs/drive.md).

Run it as it is: it starts ``rcmarm serve`` in a child process (the arm's 1 kHz loop runs
there) and drives the arm through the network, as a client in another program, on another
machine or in a ROS bridge would. Give ``--address tcp://HOST:PORT`` to drive a server that is
already running instead. The corners' errors are written to OUT/square.csv.

    python examples/drive_square.py [OUT] [--address tcp://127.0.0.1:5555] [--side 0.01]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import rcmarm


def start_server() -> tuple[subprocess.Popen, str]:
    """``rcmarm serve --port 0`` in a child process; its address from the first line."""
    p = subprocess.Popen([sys.executable, "-m", "rcmarm.cli", "serve", "--port", "0"],
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    line = p.stdout.readline()  # "rcmarm serve: arm 'arm' (...) at tcp://127.0.0.1:PORT"
    if " at tcp://" not in line:
        p.kill()
        raise SystemExit(f"the server did not start: {line!r}")
    return p, line.rsplit(" at ", 1)[1].strip()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="drive_square_out")
    ap.add_argument("--address", help="a running server (default: start one)")
    ap.add_argument("--side", type=float, default=0.01, help="side of the square [m]")
    args = ap.parse_args()

    server = None
    address = args.address
    if address is None:
        server, address = start_server()
    try:
        arm = rcmarm.connect(address, "arm")
        print(f"connected to {arm.name!r} at {address}: joints {', '.join(arm.joint_names)}")
        X0 = arm.measured_cp()  # the tool's pose, base frame
        # The square: in the base frame's x-y plane, 2 cm deeper than the tool is now.
        s = args.side
        corners = [(0, 0), (s, 0), (s, s), (0, s), (0, 0)]
        rows = []
        drift = 0.0
        for k, (dx, dy) in enumerate(corners):
            X = X0.copy()
            X[:3, 3] += [dx, dy, -0.02]
            move = arm.move_cp(X)  # a straight line, within the move limits, the RCM held
            while move.is_busy():
                drift = max(drift, arm.incision_distance())
                time.sleep(0.005)
            err = float(np.linalg.norm(arm.measured_cp()[:3, 3] - X[:3, 3]))
            rows.append((k, dx, dy, move.status, err))
            print(f"corner {k}: {move.status}, {err * 1e3:.4f} mm from the target "
                  f"({move.duration:.2f} s planned)")
            if move.status != "done":
                print(f"the move did not finish: {move.reason}")
                return 1
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        tmp = out / "square.csv.tmp"
        tmp.write_text("corner,dx_m,dy_m,status,error_m\n"
                       + "".join(f"{k},{dx},{dy},{st},{e:.9g}\n" for k, dx, dy, st, e in rows))
        tmp.replace(out / "square.csv")
        stats = arm.timing_stats()
        print(f"converged: {len(rows)} corners, largest error {max(r[4] for r in rows) * 1e3:.4f}"
              f" mm, RCM drift {drift * 1e3:.2e} mm; loop p99 {stats['p99'] * 1e3:.3f} ms")
        arm.close()
    finally:
        if server is not None:
            server.terminate()
            server.wait(timeout=10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
