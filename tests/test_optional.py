"""The optional extras (``viz``, ``qp``): the core works without them, and a feature whose extra
is missing fails with a :class:`MissingDependencyError` naming the extra (one line and exit code
2 in the CLI).

The packages are made missing for real: each check runs in a fresh interpreter whose
``sitecustomize`` puts a meta-path finder in front of every other, so that importing a blocked
package raises ``ModuleNotFoundError`` as it does where the package is not installed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import rcmarm
from rcmarm._optional import EXTRAS, require
from rcmarm.exceptions import MissingDependencyError, RcmarmError

VIZ = ("matplotlib", "mpl_toolkits", "PIL", "viser")
QP = ("qpsolvers", "quadprog")

SITECUSTOMIZE = '''
import importlib.abc
import os
import sys

_BLOCKED = frozenset(os.environ["RCMARM_TEST_BLOCK"].split(","))


class _Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in _BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, _Blocker())
'''

HQP_MSG = "the hqp algorithm needs qpsolvers and quadprog: pip install 'rcmarm[qp]'"
PLOT_MSG = "plotting needs matplotlib: pip install 'rcmarm[viz]'"
VIEWER_MSG = "the viewer needs viser: pip install 'rcmarm[viz]'"


@pytest.fixture
def blocked(tmp_path):
    """``run(blocked_packages, args)``: run ``python args`` with those packages missing."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(SITECUSTOMIZE)

    def run(block: tuple[str, ...], args: list[str], timeout: float = 120):
        # sitecustomize first; then the rcmarm under test (the one this process imported)
        path = [str(site), str(Path(rcmarm.__file__).parents[1]), os.environ.get("PYTHONPATH")]
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in path if p)}
        env["RCMARM_TEST_BLOCK"] = ",".join(block)
        return subprocess.run([sys.executable, *args], capture_output=True, text=True,
                              timeout=timeout, cwd=tmp_path, env=env)

    return run


def _python(code: str) -> list[str]:
    return ["-c", textwrap.dedent(code)]


def _cli(*args: str) -> list[str]:
    return ["-m", "rcmarm.cli", *args]


# ------------------------------------------------------------------ the helper itself
def test_message_names_the_extra():
    with pytest.raises(MissingDependencyError) as ei:
        with require("qp", "the hqp algorithm", needs="qpsolvers and quadprog"):
            raise ModuleNotFoundError("No module named 'qpsolvers'", name="qpsolvers")
    assert str(ei.value) == HQP_MSG
    assert isinstance(ei.value, RcmarmError) and isinstance(ei.value, ImportError)
    assert ei.value.name == "qpsolvers"
    assert isinstance(ei.value.__cause__, ModuleNotFoundError)


def test_default_needs_is_the_distribution_name():
    with pytest.raises(MissingDependencyError, match=r"^writing a GIF needs pillow: "
                                                     r"pip install 'rcmarm\[viz\]'$"):
        with require("viz", "writing a GIF"):
            raise ModuleNotFoundError("No module named 'PIL'", name="PIL")


def test_a_broken_install_keeps_the_original_error():
    # matplotlib is there but a dependency of its own is not: say so
    with pytest.raises(MissingDependencyError) as ei:
        with require("viz", "plotting", needs="matplotlib"):
            raise ModuleNotFoundError("No module named 'kiwisolver'", name="kiwisolver")
    assert str(ei.value) == f"{PLOT_MSG} (ModuleNotFoundError: No module named 'kiwisolver')"
    with pytest.raises(MissingDependencyError, match=r"\(ImportError: cannot import name"):
        with require("viz", "plotting", needs="matplotlib"):
            raise ImportError("cannot import name 'Foo' from 'matplotlib'", name="matplotlib")


def test_other_errors_pass_through():
    with pytest.raises(ZeroDivisionError):
        with require("viz", "plotting"):
            1 / 0  # noqa: B018
    with require("viz", "plotting"):
        import numpy  # noqa: F401  (present: nothing happens)


def test_extras_match_pyproject():
    tomllib = pytest.importorskip("tomllib")
    meta = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]
    extras = meta["optional-dependencies"]
    for extra, dists in EXTRAS.items():
        assert [r.split(">")[0] for r in extras[extra]] == list(dists)
    assert extras["all"] == [f"rcmarm[{','.join(EXTRAS)}]"]
    assert "rcmarm[all]" in extras["test"]
    core = [r.split(">")[0] for r in meta["dependencies"]]
    assert core == ["numpy", "scipy", "defusedxml", "tqdm", "tomli"]


# ------------------------------------------------------------------ the core without extras
def test_blocker_works(blocked):
    proc = blocked(VIZ + QP, _python("import matplotlib"))
    assert proc.returncode == 1 and "ModuleNotFoundError: No module named 'matplotlib'" in \
        proc.stderr


def test_core_works_without_extras(blocked):
    proc = blocked(VIZ + QP, _python("""
        import sys
        import numpy as np
        import rcmarm
        import rcmarm.control, rcmarm.sim, rcmarm.viz, rcmarm.viz.meshes, rcmarm.cli
        from rcmarm.control import ResolvedRates, TaskPriority
        from rcmarm.sim import simulate

        robot = rcmarm.load_robot()
        q = robot.home
        X = robot.pose(q, "Link13")
        J = robot.jacobian(q, "Link13")
        J_rcm = robot.arm_jacobian(q, "rcm")
        X_ref = X.copy(); X_ref[:3, 3] += [0.02, 0.01, -0.03]
        r = simulate(robot, q, X_ref, mode="spherical")
        r_full = simulate(robot, q, X_ref, mode="full")  # default task priority: sns, no QP
        print(r.status, r_full.status, J.shape, J_rcm.shape)
        loaded = sorted(m for m in sys.modules
                        if m.partition(".")[0] in {"matplotlib", "PIL", "viser", "qpsolvers",
                                                   "quadprog", "mpl_toolkits"})
        print(loaded)
    """))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["converged converged (6, 11) (6, 6)", "[]"]


def test_cli_works_without_extras(blocked, tmp_path):
    for args in (["--help"], ["info"], ["fk", "--json"], ["jacobian", "--which", "rcm"]):
        proc = blocked(VIZ + QP, _cli(*args))
        assert proc.returncode == 0, (args, proc.stderr)
    out = tmp_path / "run"
    proc = blocked(VIZ + QP, _cli("simulate", "--offset", "0.02", "0.01", "-0.03", "--no-plots",
                                  "--out", str(out), "--json"))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["status"] == "converged"
    assert (out / "summary.json").is_file()
    assert not list(out.glob("*.png"))


# ------------------------------------------------------------------ each extra, missing
def test_hqp_without_qp(blocked):
    proc = blocked(QP, _python("""
        import rcmarm
        from rcmarm.control import TaskPriority
        from rcmarm.exceptions import MissingDependencyError
        try:
            TaskPriority(algorithm="hqp")
        except MissingDependencyError as e:
            print(type(e).__name__, isinstance(e, ImportError), e)
    """))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"MissingDependencyError True {HQP_MSG}"


def test_mesh_regions_without_coal(blocked):
    """The mesh tasks run on the compiled queries: without coal a forbidden mesh is built and
    holds the same distances; only the reference queries (coal's) name the extra."""
    proc = blocked(("coal",), _python("""
        import numpy as np
        from rcmarm.control.tasks import ForbiddenMesh
        from rcmarm.exceptions import MissingDependencyError
        t = ForbiddenMesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
                          [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
        print(round(t.mesh.signed_point([0.1, 0.1, 0.1]), 12),
              round(t.mesh.signed_point([0.0, 0.0, -0.5]), 12))
        try:
            t.mesh.segment_shape(0.1)
        except MissingDependencyError as e:
            print(type(e).__name__, e)
    """))
    assert proc.returncode == 0, proc.stderr
    dists, err = proc.stdout.strip().split("\n")
    assert [float(x) for x in dists.split()] == [-0.1, 0.5]  # the nearest faces: x = 0, z = 0
    assert err.startswith("MissingDependencyError the reference mesh queries")
    assert "pip install 'rcmarm[mesh]'" in err


def test_hqp_without_a_qp_backend(blocked):
    """qpsolvers is there but no solver it can use (quadprog missing)."""
    proc = blocked(("quadprog",), _python("""
        import qpsolvers
        from rcmarm.control import TaskPriority
        from rcmarm.exceptions import MissingDependencyError
        if qpsolvers.available_solvers:
            print("skip: other QP solvers are installed:", qpsolvers.available_solvers)
        else:
            try:
                TaskPriority(algorithm="hqp")
            except MissingDependencyError as e:
                print(e)
    """))
    assert proc.returncode == 0, proc.stderr
    if proc.stdout.startswith("skip:"):
        pytest.skip(proc.stdout.strip())
    assert proc.stdout.strip() == HQP_MSG


def _one_line_error(proc, message: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == f"rcmarm: error: {message}\n"
    assert proc.stdout == ""


def test_cli_hqp_without_qp(blocked, tmp_path):
    out = tmp_path / "run"
    proc = blocked(QP, _cli("simulate", "--mode", "full", "--algorithm", "hqp", "--offset",
                            "0.01", "0", "0", "--no-plots", "--out", str(out)))
    _one_line_error(proc, HQP_MSG)
    assert not out.exists()  # refused before simulating


def test_cli_plots_without_matplotlib(blocked, tmp_path):
    out = tmp_path / "run"
    proc = blocked(("matplotlib", "mpl_toolkits"),
                   _cli("simulate", "--offset", "0.01", "0", "0", "--out", str(out)))
    _one_line_error(proc, PLOT_MSG)
    assert not out.exists()  # refused before simulating
    proc = blocked(("matplotlib",), _cli("figure", "home", "--out", str(tmp_path / "h.png")))
    _one_line_error(proc, PLOT_MSG)
    assert not (tmp_path / "h.png").exists()


def test_viz_python_api_without_matplotlib(blocked):
    proc = blocked(("matplotlib",), _python("""
        from rcmarm.exceptions import MissingDependencyError
        for name in ("rcmarm.viz.figures", "rcmarm.viz.animation"):
            try:
                __import__(name)
            except MissingDependencyError as e:
                print(e)
        try:
            from rcmarm.viz import plot_run
        except ImportError as e:
            print(type(e).__name__, e)
    """))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == [PLOT_MSG, PLOT_MSG, f"MissingDependencyError {PLOT_MSG}"]


def test_gif_without_pillow(blocked):
    """Matplotlib itself imports pillow: without it, plotting fails and says why."""
    proc = blocked(("PIL",), _python("""
        from rcmarm.exceptions import MissingDependencyError
        try:
            import rcmarm.viz.animation
        except MissingDependencyError as e:
            print(e)
    """))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() in (
        f"{PLOT_MSG} (ModuleNotFoundError: No module named 'PIL')",  # matplotlib needs PIL
        "writing a GIF needs pillow: pip install 'rcmarm[viz]'",
        "")  # a matplotlib that imports PIL lazily: the import works


def test_viewer_without_viser(blocked):
    proc = blocked(("viser",), _python("""
        from rcmarm.viz.viewer import Viewer
        from rcmarm.exceptions import MissingDependencyError
        try:
            Viewer(port=0)
        except MissingDependencyError as e:
            print(e)
    """))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == VIEWER_MSG


def test_cli_view_without_viser(blocked):
    proc = blocked(("viser",), _cli("view", "--port", "0"), timeout=60)
    _one_line_error(proc, VIEWER_MSG)


STUDY = ("dask", "distributed", "zarr", "pyarrow")


def test_studies_without_the_study_extra(blocked, tmp_path):
    """The core imports without Dask, Zarr and pyarrow; a study names the extra."""
    proc = blocked(VIZ + QP + STUDY, _python("""
        import rcmarm, rcmarm.cli, rcmarm.study, rcmarm.sim
        print("ok")
    """))
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr
    proc = blocked(STUDY, _cli("workspace", "--out", str(tmp_path / "w"), "--n", "1024"))
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("rcmarm: error: running a study on Dask needs dask and "
                                   "distributed: pip install 'rcmarm[study]'"), proc.stderr
    proc = blocked(STUDY, _cli("sweep", "--random-offsets", "2", "0.01", "--single-process",
                               "--out", str(tmp_path / "s.parquet")))
    assert proc.returncode == 2 and "pip install 'rcmarm[study]'" in proc.stderr, proc.stderr
