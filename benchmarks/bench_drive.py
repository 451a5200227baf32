"""Driving an arm: the 1 kHz loop's timing, the server's round trip, a streamed servo_cp.

    python benchmarks/bench_drive.py            # ~30 s
    python benchmarks/bench_drive.py --quick    # ~10 s

Bundled Arm V1.0, kinematic plant, compiled spherical step, on this machine:

1. the loop idle at 1 kHz for 10 s (no command: the hold path), then while a client in the same
   process streams ``servo_cp`` at 1 kHz: period mean, p50, p99, max, the step's own time, and
   the overruns (a period whose step ended after the next one was due);
2. ``measured_cp()`` through ``rcmarm serve`` (the server in a child process, as a user runs
   it) on loopback: round-trip p50 / p99 / max;
3. ``servo_cp`` streamed at 1 kHz for 5 s through that server: the set-points sent, received by
   the arm, applied by its loop (one per period at most; a newer one arriving in the same
   period replaces an older one), and the backlog (received − sent at the end: always 0 with
   request/reply).

Goals (issue #11): loop p99 <= 1.2 ms and no overrun in 10 s idle; round trip p99 <= 1 ms;
>= 99 % of the streamed set-points applied. Prints a markdown table (docs/drive.md).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import time

import numpy as np

import rcmarm


def sleep_loop(seconds: float) -> dict:
    """The anchor: a bare Python loop sleeping to 1 kHz deadlines, nothing else (what the
    machine's timers and scheduler give any thread here)."""
    n = int(seconds * 1000)
    starts = np.empty(n)
    nxt = time.perf_counter()
    for i in range(n):
        starts[i] = time.perf_counter()
        nxt += 1e-3
        d = nxt - time.perf_counter()
        if d > 0:
            time.sleep(d)
    p = np.diff(starts)
    return {"total": n, "mean": p.mean(), "p50": np.median(p), "p99": np.quantile(p, 0.99),
            "max": p.max(), "compute_mean": 0.0, "compute_p99": 0.0,
            "overruns": int((p > 2e-3).sum())}


def loop_timing(seconds: float, stream: bool, realtime: bool = False) -> dict:
    with rcmarm.Arm(realtime=realtime) as arm:
        time.sleep(0.2)
        X0 = arm.measured_cp()
        arm.reset_timing()
        t0 = time.perf_counter()
        n = 0
        while (t := time.perf_counter() - t0) < seconds:
            if stream:
                X = X0.copy()
                X[:3, 3] += 0.01 * np.array([math.cos(3.1 * t) - 1, math.sin(3.1 * t), 0])
                arm.servo_cp(X)
                n += 1
                time.sleep(max(0.0, t0 + n * 1e-3 - time.perf_counter()))
            else:
                time.sleep(0.1)
        out = arm.timing_stats().as_dict()
        out["realtime"] = arm.realtime_active
        return out


def start_server(*flags: str) -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen([sys.executable, "-m", "rcmarm.cli", "serve", "--port", "0", *flags],
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    line = p.stdout.readline()
    return p, line.rsplit(" at ", 1)[1].strip()


def round_trip(arm, n: int) -> np.ndarray:
    for _ in range(200):  # warm up
        arm.measured_cp()
    t = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        arm.measured_cp()
        t[i] = time.perf_counter() - t0
    return t


def stream(arm, seconds: float) -> dict:
    X0 = arm.measured_cp()
    start = arm.stream_stats()
    sent = 0
    t0 = time.perf_counter()
    late = 0
    while (t := time.perf_counter() - t0) < seconds:
        X = X0.copy()
        X[:3, 3] += 0.01 * np.array([math.cos(3.1 * t) - 1, math.sin(3.1 * t), 0])
        arm.servo_cp(X, [-0.031 * math.sin(3.1 * t), 0.031 * math.cos(3.1 * t), 0, 0, 0, 0])
        sent += 1
        delay = t0 + sent * 1e-3 - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        else:
            late += 1
    time.sleep(0.05)
    end = arm.stream_stats()
    return {"sent": sent, "late_sends": late,
            "received": end["received"] - start["received"],
            "applied": end["applied"] - start["applied"]}


_FLOOD = """
import sys, time, rcmarm
arm = rcmarm.connect(sys.argv[1], timeout=10.0)
n, t0 = 0, time.perf_counter()
while time.perf_counter() - t0 < float(sys.argv[2]):
    arm.measured_cp()
    n += 1
print(n / (time.perf_counter() - t0), flush=True)
"""

_CROWD = """
import sys, time, rcmarm
arms = [rcmarm.connect(sys.argv[1], timeout=10.0) for _ in range(int(sys.argv[3]))]
n, t0 = 0, time.perf_counter()
while time.perf_counter() - t0 < float(sys.argv[2]):  # each polls at ~20 Hz
    for a in arms:
        a.measured_jp()
        n += 1
    time.sleep(0.05)
print(n / (time.perf_counter() - t0), flush=True)
"""


# The anchor load: the same request/reply traffic between two processes that have nothing to
# do with the arm (a msgpack echo doing a 4x4 product, flooded by one client), beside the
# served loop. What it does to the loop is the machine's scheduling, not the server's.
_ECHO = """
import sys, time, zmq, msgpack, numpy as np
s = zmq.Context().socket(zmq.ROUTER)
s.bind(sys.argv[1])
t0 = time.perf_counter()
while time.perf_counter() - t0 < float(sys.argv[2]):
    if s.poll(50):
        f = s.recv_multipart()
        m = msgpack.unpackb(f[-1])
        s.send_multipart([f[0], b"", msgpack.packb({"id": m["id"], "ok": True,
                                                    "result": (np.eye(4) @ np.eye(4)).tolist()})])
"""

_ECHO_FLOOD = """
import sys, time, zmq, msgpack
s = zmq.Context().socket(zmq.REQ)
s.connect(sys.argv[1])
n, t0 = 0, time.perf_counter()
while time.perf_counter() - t0 < float(sys.argv[2]):
    s.send(msgpack.packb({"id": n, "arm": "arm", "cmd": "measured_cp", "args": []}))
    s.recv()
    n += 1
print(n / (time.perf_counter() - t0), flush=True)
"""


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def starvation(seconds: float, rounds: int = 2, realtime: bool = False
               ) -> list[tuple[str, dict, float]]:
    """The served loop's timing idle, then with 50 clients polling at ~20 Hz each and one
    client polling ``measured_cp`` as fast as it can (each in its own process), then beside
    the anchor load (the same flood between two unrelated processes), alternated ``rounds``
    times: (label, timing, request rate [1/s])."""
    server, address = start_server(*(["--realtime"] if realtime else []))
    out = []
    try:
        mon = rcmarm.connect(address, timeout=10.0)
        time.sleep(0.5)
        for _ in range(rounds):
            mon.reset_timing()
            time.sleep(seconds)
            out.append(("idle", mon.timing_stats(), 0.0))
            procs = [subprocess.Popen([sys.executable, "-c", _CROWD, address,
                                       str(seconds + 1.0), "50"], stdout=subprocess.PIPE,
                                      text=True),
                     subprocess.Popen([sys.executable, "-c", _FLOOD, address,
                                       str(seconds + 1.0)], stdout=subprocess.PIPE, text=True)]
            time.sleep(1.0)  # connected and polling
            mon.reset_timing()
            time.sleep(seconds)
            st = mon.timing_stats()
            rates = [float(p.communicate(timeout=60)[0].strip() or 0) for p in procs]
            out.append(("50 clients + 1 flooding", st, sum(rates)))
            echo = f"tcp://127.0.0.1:{_free_port()}"
            procs = [subprocess.Popen([sys.executable, "-c", _ECHO, echo, str(seconds + 2.0)]),
                     subprocess.Popen([sys.executable, "-c", _ECHO_FLOOD, echo,
                                       str(seconds + 1.0)], stdout=subprocess.PIPE, text=True)]
            time.sleep(1.0)
            mon.reset_timing()
            time.sleep(seconds)
            st = mon.timing_stats()
            rate = float(procs[1].communicate(timeout=60)[0].strip() or 0)
            procs[0].wait(timeout=60)
            out.append(("anchor: unrelated processes flooding each other", st, rate))
        mon.close()
    finally:
        server.terminate()
        server.wait(timeout=10)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--starvation", action="store_true",
                    help="only the served loop idle vs flooded by clients")
    a = ap.parse_args()
    if a.starvation:
        seconds, rounds = (2.0, 3) if a.quick else (3.0, 6)
        print_starvation(seconds, rounds)
        print_starvation(seconds, rounds, realtime=True)
        return
    idle_s = 3.0 if a.quick else 10.0
    print(f"# rcmarm drive benchmark ({platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()})\n")
    bare = sleep_loop(idle_s)
    idle = loop_timing(idle_s, stream=False)
    rt = loop_timing(idle_s, stream=False, realtime=True)
    busy = loop_timing(idle_s / 2, stream=True)
    print("| loop at 1 kHz | periods | mean | p50 | p99 | max | step mean | step p99 | overruns |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = (("anchor: a bare Python sleep loop (overruns: periods > 2 ms)", bare),
            (f"Arm idle, {idle_s:g} s", idle),
            (f"Arm idle, realtime=True (SCHED_FIFO {'on' if rt['realtime'] else 'refused'})",
             rt),
            ("Arm, servo_cp streamed in-process", busy))
    for name, s in rows:
        print(f"| {name} | {s['total']} | {s['mean'] * 1e3:.3f} ms | {s['p50'] * 1e3:.3f} ms | "
              f"{s['p99'] * 1e3:.3f} ms | {s['max'] * 1e3:.3f} ms | "
              f"{s['compute_mean'] * 1e6:.1f} us | {s['compute_p99'] * 1e6:.1f} us | "
              f"{s['overruns']} |")

    server, address = start_server()
    try:
        arm = rcmarm.connect(address)
        rt = round_trip(arm, 2000 if a.quick else 10000)
        print("\n| through the server (loopback) | p50 | p99 | max |")
        print("|---|---|---|---|")
        print(f"| measured_cp() round trip | {np.median(rt) * 1e6:.0f} us | "
              f"{np.quantile(rt, 0.99) * 1e6:.0f} us | {rt.max() * 1e6:.0f} us |")
        seconds = 2.0 if a.quick else 5.0
        arm.reset_timing()
        res = stream(arm, seconds)
        stats = arm.timing_stats()
        arm.close()
    finally:
        server.terminate()
        server.wait(timeout=10)
    print(f"\n| servo_cp streamed at 1 kHz for {seconds:g} s | sent | received | applied | "
          "backlog | loop p99 | overruns |")
    print("|---|---|---|---|---|---|---|")
    print(f"| through the server | {res['sent']} | {res['received']} | {res['applied']} "
          f"({100 * res['applied'] / res['sent']:.2f} %) | {res['sent'] - res['received']} | "
          f"{stats['p99'] * 1e3:.3f} ms | {stats['overruns']} |")


def print_starvation(seconds: float, rounds: int, realtime: bool = False) -> None:
    rows = starvation(seconds, rounds, realtime=realtime)
    print(f"\n| the served loop{' (--realtime)' if realtime else ''}, {seconds:g} s each, "
          "alternated | periods | p99 | max | overruns "
          "| client requests/s |")
    print("|---|---|---|---|---|---|")
    for name, s, rate in rows:
        print(f"| {name} | {s['total']} | {s['p99'] * 1e3:.3f} ms | {s['max'] * 1e3:.3f} ms | "
              f"{s['overruns']} | {rate:.0f} |")
    idle = [s for n, s, _ in rows if n == "idle"]
    busy = [s for n, s, _ in rows if n.startswith("50")]
    anchor = [s for n, s, _ in rows if n.startswith("anchor")]
    # Each flooded window against the idle one just before it: the machine's own load drifts
    # over a run (other jobs), so pairs of neighbours, and their median, compare like with like
    ratios = [b["p99"] / i["p99"] for i, b in zip(idle, busy, strict=True)]
    print(f"\nflooded / idle p99, per pair: {', '.join(f'{r:.2f}x' for r in ratios)}; "
          f"median {float(np.median(ratios)):.2f}x (goal <= 1.2x); overruns "
          f"{sum(s['overruns'] for s in busy)} flooded vs {sum(s['overruns'] for s in idle)} idle")
    ratios = [a["p99"] / i["p99"] for i, a in zip(idle, anchor, strict=True)]
    print(f"anchor (unrelated processes) / idle p99, per pair: "
          f"{', '.join(f'{r:.2f}x' for r in ratios)}; median {float(np.median(ratios)):.2f}x; "
          f"overruns {sum(s['overruns'] for s in anchor)}")


if __name__ == "__main__":
    main()
