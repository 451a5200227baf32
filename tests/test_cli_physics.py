"""The physics command line: ``rcmarm simulate --plant mujoco`` and ``rcmarm export mjcf``
(real MuJoCo; bad input is one line on stderr and exit code 2)."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from rcmarm.cli import main
from rcmarm.sim.log import load_run

OFFSET = ["--offset", "0.02", "0.01", "-0.03", "0", "0", "0.3"]  # the README's main job


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_simulate_mujoco_reaches_the_readme_target(capsys, tmp_path):
    out = tmp_path / "run"
    rc, stdout, err = run(capsys, "simulate", *OFFSET, "--plant", "mujoco",
                          "--gravity-compensation", "--port-stiffness", "500",
                          "--port-damping", "5", "--out", str(out), "--json")
    assert rc == 0, err
    s = json.loads(stdout)
    assert s["status"] == "converged" and s["plant"] == "mujoco"
    assert s["final_position_error"] <= s["params"]["p_eps"]
    assert s["max_port_force"] > 0 and s["max_shaft_distance"] > 0
    assert s["max_tracking_error"] > 0
    for name in ("plant.npz", "plant.png", "errors.png", "summary.json", "log.csv"):
        assert (out / name).is_file()
    with np.load(out / "plant.npz") as z:
        assert set(z.files) >= {"t", "q_des", "port_force", "shaft_distance"}
        summary, arrays = load_run(out)  # the viewer's replay reads the run as any other
        assert z["q_des"].shape == arrays["q"].shape
    assert summary["plant"] == "mujoco"


def test_simulate_mujoco_text_with_gravity_and_latency(capsys, tmp_path):
    rc, stdout, err = run(capsys, "simulate", *OFFSET, "--plant", "mujoco", "--noise", "1e-5",
                          "--latency", "2", "--no-plots", "--out", str(tmp_path / "r"))
    assert rc == 0, err
    assert stdout.startswith("converged")
    assert "RCM drift at the shaft line (plant)" in stdout and "tracking error" in stdout


@pytest.mark.parametrize("argv, word", [
    (["--port-stiffness", "100"], "--port-stiffness needs --plant mujoco"),
    (["--plant", "mujoco", "--physics-dt", "0.0007"], "no whole number of physics steps"),
    (["--plant", "mujoco", "--servo-tau", "0.01"], "servo-tau"),
    (["--plant", "mujoco", "--port-stiffness", "-1"], "port_stiffness"),
    (["--latency", "-3"], "latency"),
    (["--plant", "bullet"], "invalid choice"),
])
def test_bad_plant_options_exit_2(capsys, tmp_path, argv, word):
    rc, stdout, err = run(capsys, "simulate", *OFFSET, *argv, "--no-plots",
                          "--out", str(tmp_path / "r"))
    assert rc == 2 and stdout == ""
    assert len(err.strip().splitlines()) == 1 and word in err and "Traceback" not in err


def test_export_mjcf(capsys, tmp_path):
    rc, stdout, err = run(capsys, "export", "mjcf", "--out", str(tmp_path / "x"), "--json")
    assert rc == 0, err
    info = json.loads(stdout)
    m = mujoco.MjModel.from_xml_path(info["xml"])
    assert m.nu == len(info["joints"]) == 11 and info["coupled"] == ["Joint8", "Joint9"]
    assert info["meshes"] == 14 and m.nmesh == 14
    rc, stdout, err = run(capsys, "export", "mjcf", "dvrk_psm_si", "--out",
                          str(tmp_path / "psm"))
    assert rc == 0 and "no <inertial> in the URDF for" in stdout
    rc, stdout, err = run(capsys, "export", "mjcf", "no_such_arm", "--out", str(tmp_path / "n"))
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "no_such_arm" in err
