"""``rcmarm simulate --scene``, the safety figure, and the compiled backend's refusal."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from rcmarm.cli import main

EXAMPLE = Path(__file__).parents[2] / "examples" / "two_arms_scene.toml"


def test_simulate_scene_writes_the_run(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["simulate", "--scene", str(EXAMPLE), "--max-time", "0.7", "--out", str(out),
               "--json"])
    assert rc == 3  # the arms cannot swap places: not reached (the exit code of a single run)
    summary = json.loads(capsys.readouterr().out)
    assert set(summary["status"]) == {"v1", "psm"}
    assert summary["min_margin"]["arms v1-psm"] >= -1e-6  # never closer than d_safe
    assert summary["active_share"]["arms v1"] > 0  # the crossing targets made it act
    for name in ("scene_run.npz", "safety.png", "summary.json"):
        assert (out / name).stat().st_size > 0
    with np.load(out / "scene_run.npz") as z:
        assert z["q_v1"].shape[1] == 11 and z["q_psm"].shape[1] == 7
        assert z["t"].shape[0] == z["q_v1"].shape[0]
    assert not list(out.glob("*.tmp*"))  # written whole: no temporary file left


@pytest.mark.parametrize("argv, what", [
    (["simulate", "--scene", "nope.toml"], "scene"),
    (["simulate", "arm_v1", "--scene", str(EXAMPLE)], "give no MODEL"),
    (["simulate", "--scene", str(EXAMPLE), "--target", "0", "0", "0"], "not allowed"),
])
def test_simulate_scene_bad_input_is_one_line(argv, what, capsys, tmp_path):
    assert main(argv + ["--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert what in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_safety_figure_writes_a_png(tmp_path):
    from rcmarm.viz.safety import plot_safety, sphere_path_figure

    t = np.linspace(0, 1, 50)
    p = plot_safety(t, {"a": 0.01 - 0.01 * t}, tmp_path / "s.png", {"a": t > 0.5})
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fig = sphere_path_figure({"tip": np.c_[t, t, t] * 0.01}, [0.005, 0.005, 0.0], 0.002)
    assert len(fig.axes) == 1


def test_simulate_with_a_safety_stack_plots_its_margins(tmp_path, capsys):
    """A stack file with a half-space 2 cm below the tip, the target 3 cm below: the run
    stops at the plane (no progress), and safety.png shows the margin."""
    robot = rcmarm.load_robot()
    z = float(robot.pose(robot.home, "tip")[2, 3]) - 0.02
    stack = tmp_path / "stack.toml"
    stack.write_text(f"""tasks = [{{ type = "rcm" }},
  {{ type = "forbidden_halfspace", point = [0.0, 0.0, {z}], normal = [0.0, 0.0, 1.0] }},
  {{ type = "pose" }}, {{ type = "limit_avoidance" }}, {{ type = "joint_limits" }}]
""")
    out = tmp_path / "run"
    rc = main(["simulate", "--mode", "full", "--stack", str(stack), "--offset", "0.01", "0",
               "-0.03", "--out", str(out), "--max-time", "2.5", "--exit-zero"])
    assert rc == 0
    assert (out / "safety.png").stat().st_size > 0
    with np.load(out / "run.npz") as r:
        Q = r["q"]
    tip_z = robot.fk_batch(Q, "tip")[:, 2, 3]
    assert tip_z.min() >= z + 0.004 + 0.002 - 1e-6  # the tip capsule's radius and d_safe
    assert "no progress" in capsys.readouterr().out
