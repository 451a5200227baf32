"""Portable reruns (issue #23.6): a run is rerun from a moved project (the model's path
relative to the run), from a copy given its model with ``--model``, and from a bundled model's
name in any install; the model's hash is always checked (``robot=`` too); the recipe records
the instruction set and the kernels, and a rerun that differs says whether they changed."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from rcmarm import RerunError, load_robot
from rcmarm.sim.recipe import rerun
from rcmarm.sim.result import SimResult

SRC = Path(__file__).resolve().parents[2] / "src"
BUNDLED = Path(rcmarm.__file__).parent / "models" / "arm_v1"


def _cli(*argv: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(SRC))
    return subprocess.run([sys.executable, "-m", "rcmarm.cli", *argv], capture_output=True,
                          text=True, env=env, timeout=300)


def _project(root: Path) -> tuple[Path, Path]:
    """A project: its own copy of the arm's model and a run made with it."""
    m = root / "model"
    shutil.copytree(BUNDLED, m)
    robot = load_robot(m / "arm_v1.toml")
    X = robot.fk(robot.home)[-1].copy()
    X[:3, 3] += [0.005, 0, 0]
    r = rcmarm.sim.simulate(robot, robot.home, X, max_time=0.05)
    run = root / "runs" / "R"
    r.save(run)
    return m, run


def test_the_recipe_records_the_model_hash_the_kernels_and_a_relative_path(tmp_path):
    from rcmarm import _core
    from rcmarm.kinematics.fast import model_hash

    m, run = _project(tmp_path / "p")
    summary = json.loads((run / "summary.json").read_text())
    rec = summary["recipe"]
    assert rec["model_hash"] == model_hash(load_robot(m / "arm_v1.toml"))
    assert rec["kernel"]["simd"] == _core.simd() in ("avx2+fma", "baseline")
    assert summary["model_relative"] == os.path.join("..", "..", "model", "arm_v1.toml")


def test_a_moved_project_reruns_bit_for_bit(tmp_path):
    _, run = _project(tmp_path / "p")
    saved = SimResult.load(run)
    (tmp_path / "p").rename(tmp_path / "moved")
    again = rerun(tmp_path / "moved" / "runs" / "R")
    assert not rcmarm.sim.recipe.compare_results(saved, again)
    r = _cli("rerun", str(tmp_path / "moved" / "runs" / "R"))
    assert r.returncode == 0 and "reproduced" in r.stdout, r.stderr


def test_a_copied_run_reruns_with_model(tmp_path):
    m, run = _project(tmp_path / "p")
    colleague = tmp_path / "colleague"
    shutil.copytree(run, colleague / "R")
    shutil.copytree(m, colleague / "their_model")
    shutil.rmtree(tmp_path / "p")
    with pytest.raises(RerunError, match="--model"):
        rerun(colleague / "R")
    r = _cli("rerun", str(colleague / "R"))
    assert r.returncode == 2 and "--model" in r.stderr
    r = _cli("rerun", str(colleague / "R"), "--model", str(colleague / "their_model" /
                                                        "arm_v1.toml"))
    assert r.returncode == 0 and "reproduced" in r.stdout, r.stderr
    # a model that is not the run's is refused, naming the file that differs
    urdf = colleague / "their_model" / "arm_v1.urdf"
    urdf.write_text(urdf.read_text().replace("<robot", "<!-- edited -->\n<robot", 1))
    r = _cli("rerun", str(colleague / "R"), "--model", str(colleague / "their_model" /
                                                        "arm_v1.toml"))
    assert r.returncode == 2 and "not the run's model" in r.stderr and "arm_v1.urdf" in r.stderr


def test_a_bundled_model_is_found_by_its_name_in_any_install(tmp_path):
    robot = load_robot()
    r = rcmarm.sim.simulate(robot, robot.home, robot.fk(robot.home)[-1], max_time=0.02)
    r.save(tmp_path / "R")
    s = json.loads((tmp_path / "R" / "summary.json").read_text())
    # as written on another machine: the bundled files were elsewhere
    s["recipe"]["model"]["files"] = {f"/elsewhere/site-packages/rcmarm/models/arm_v1/{Path(k).name}": v
                                     for k, v in s["recipe"]["model"]["files"].items()}
    (tmp_path / "R" / "summary.json").write_text(json.dumps(s))
    assert not rcmarm.sim.recipe.compare_results(SimResult.load(tmp_path / "R"),
                                                 rerun(tmp_path / "R"))


def test_robot_given_is_checked_against_the_recorded_hash(tmp_path):
    _, run = _project(tmp_path / "p")
    psm = load_robot("dvrk_psm_classic")
    with pytest.raises(RerunError, match="not the run's model"):
        rerun(run, robot=psm)
    rerun(run, robot=load_robot(tmp_path / "p" / "model" / "arm_v1.toml"))


def test_a_rerun_that_differs_says_whether_the_kernels_changed(tmp_path):
    _, run = _project(tmp_path / "p")
    with np.load(run / "run.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["q"] = arrays["q"] + 1e-12  # the saved log no longer what this machine computes
    np.savez_compressed(run / "run.npz", **arrays)
    r = _cli("rerun", str(run))
    assert r.returncode == 1 and "the same kernels and versions" in r.stdout, r.stderr
    s = json.loads((run / "summary.json").read_text())
    s["recipe"]["kernel"]["simd"] = "avx512-of-another-cpu"
    (run / "summary.json").write_text(json.dumps(s))
    r = _cli("rerun", str(run), "--json")
    assert r.returncode == 1
    out = json.loads(r.stdout)
    assert any(c.startswith("simd: avx512-of-another-cpu -> ")
               for c in out["changed_since_the_run"])
