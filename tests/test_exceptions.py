"""One exception module (issue #22.5): every error and warning class of rcmarm is defined in
``rcmarm/exceptions.py`` with a builtin base, exported at the top level and importable from its
older module; bad arguments raise rcmarm errors naming the valid choices."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from rcmarm import exceptions as exc
from rcmarm.control.solvers import DampedLeastSquares
from rcmarm.kinematics.fast import compiled_model
from rcmarm.kinematics.so3 import is_rotation

PKG = Path(rcmarm.__file__).resolve().parent

#: Exception classes defined elsewhere, with the reason: they are the CLI's control flow, not
#: errors rcmarm raises to a caller.
ELSEWHERE = {
    "rcmarm/cli/_base.py:UsageError": "the CLI's usage error, printed as one line (exit 2)",
    "rcmarm/cli/_base.py:Terminated": "SIGTERM turned into an exception in the CLI",
}

BUILTINS = (ValueError, KeyError, RuntimeError, ImportError, TypeError)


def _classes() -> list[type]:
    return [v for v in vars(exc).values() if isinstance(v, type)
            and issubclass(v, (exc.RcmarmError, exc.RcmarmWarning)) and v.__module__ == exc.__name__]


def test_every_error_class_is_in_exceptions_py():
    """No module but exceptions.py defines an exception or warning class (AST of the source)."""
    found = []
    for p in sorted(PKG.rglob("*.py")):
        if p.name == "exceptions.py" and p.parent == PKG:
            continue
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef):
                bases = {ast.unparse(b).rpartition(".")[2] for b in node.bases}
                if any(b.endswith(("Error", "Exception", "Warning", "Refused", "Diverged",
                                   "Disabled", "Compilable")) or b == "BaseException"
                       for b in bases):
                    key = f"{p.relative_to(PKG.parent).as_posix()}:{node.name}"
                    if key not in ELSEWHERE:
                        found.append(key)
    assert not found, found


def test_every_class_is_exported_with_a_builtin_base():
    classes = _classes()
    names = {c.__name__ for c in classes}
    assert {"TargetRefused", "DriveError", "SceneError", "ArmDisabled", "NotCompilable",
            "ModelMismatchError", "TeleopRefused", "ProtocolError", "RerunError",
            "PlantDiverged", "MeshError", "ViewerError", "StudyError", "InvalidArgumentError",
            "UnknownChoiceError", "RcmarmWarning", "SlowPathWarning"} <= names
    for c in classes:
        assert getattr(rcmarm, c.__name__) is c, c
        if issubclass(c, exc.RcmarmError) and c is not exc.RcmarmError:
            assert issubclass(c, BUILTINS), f"{c.__name__} has no builtin base"
    assert issubclass(exc.RcmarmWarning, UserWarning)
    assert set(exc.error_classes()) == {c for c in classes if issubclass(c, exc.RcmarmError)}


def test_the_older_paths_name_the_same_classes():
    from rcmarm.control.controller import SlowPathWarning
    from rcmarm.drive.protocol import ProtocolError
    from rcmarm.drive.teleop import TeleopRefused
    from rcmarm.model import RcmarmWarning
    from rcmarm.model.compare import ModelMismatchError
    from rcmarm.sim.mujoco_plant import PlantDiverged
    from rcmarm.sim.recipe import RerunError
    from rcmarm.study import StudyError
    from rcmarm.study.cluster import StudyError as StudyError2
    from rcmarm.teleop import TeleopRefused as TeleopRefused2
    from rcmarm.viz.meshes import MeshError
    from rcmarm.viz.viewer import ViewerError

    for old in (SlowPathWarning, ProtocolError, TeleopRefused, RcmarmWarning,
                ModelMismatchError, PlantDiverged, RerunError, StudyError, StudyError2,
                TeleopRefused2, MeshError, ViewerError):
        assert getattr(rcmarm, old.__name__) is old
    assert issubclass(PlantDiverged, RuntimeError) and issubclass(RerunError, ValueError)
    assert issubclass(TeleopRefused, rcmarm.DriveError)
    assert TeleopRefused("no", angle=0.5).angle == 0.5
    assert math.isnan(TeleopRefused("no").angle)


def test_arm_jacobian_choices(arm_v1):
    q = arm_v1.home
    with pytest.raises(rcmarm.UnknownChoiceError) as e:
        arm_v1.arm_jacobian(q, "car9")
    assert isinstance(e.value, ValueError) and e.value.valid == ["car5", "car6", "rcm", "all"]
    assert str(e.value) == "unknown arm Jacobian 'car9'; valid: car5, car6, rcm, all"
    with pytest.raises(rcmarm.UnknownChoiceError) as e:
        arm_v1.arm_jacobian(q, "all", method="exact")
    assert isinstance(e.value, ValueError) and e.value.valid == ["geometric", "literal"]
    assert "'exact'" in str(e.value) and "geometric, literal" in str(e.value)
    assert arm_v1.arm_jacobian(q, "all", method="literal").shape[0] == 6  # the valid ones run


@pytest.mark.parametrize("sigma0, lambda_max", [(0, 0.02), (-1e-3, 0.02), (0.02, -1.0),
                                                (math.nan, 0.02), (0.02, math.nan),
                                                (math.inf, 0.02), (0.02, math.inf)])
def test_damped_least_squares_refuses_bad_parameters(sigma0, lambda_max):
    with pytest.raises(rcmarm.ControlError, match="sigma0 must be > 0") as e:
        DampedLeastSquares(sigma0, lambda_max)
    assert isinstance(e.value, ValueError) and repr(sigma0) in str(e.value)


def test_damped_least_squares_takes_good_parameters():
    s = DampedLeastSquares(0.05, 0.0)
    assert s.damping(0.0) == 0.0
    assert DampedLeastSquares(0.05, 0.1).damping(0.0) == pytest.approx(0.1)


def test_fk_batch_out_and_chunk_errors(arm_v1):
    fm = compiled_model(arm_v1)
    Q = np.tile(arm_v1.home, (3, 1))
    for bad in (np.zeros((3, 4, 4)), np.zeros((3, fm.n_frames, 4, 4), dtype=np.float32),
                np.zeros((3, fm.n_frames, 4, 4)).transpose(0, 1, 3, 2), [[0.0]]):
        with pytest.raises(rcmarm.InvalidArgumentError, match="out must be") as e:
            fm.fk_batch(Q, out=bad)
        assert isinstance(e.value, ValueError)
    out = np.zeros((3, fm.n_frames, 4, 4))
    assert fm.fk_batch(Q, out=out) is out and np.allclose(out[1], arm_v1.fk(arm_v1.home))
    from rcmarm.kinematics.fast import fk_chunks

    with pytest.raises(rcmarm.InvalidArgumentError, match="chunk must be >= 1, got 0"):
        next(iter(fk_chunks(arm_v1, Q, 0, chunk=0)))
    with pytest.raises(rcmarm.InvalidArgumentError, match="n_configs"):
        next(iter(fk_chunks(arm_v1, lambda s, e: Q[s:e], 0)))


def test_is_rotation_shape():
    assert is_rotation(np.eye(3))
    with pytest.raises(rcmarm.InvalidArgumentError, match="3x3") as e:
        is_rotation(np.eye(4))
    assert isinstance(e.value, ValueError)


def test_unknown_extra_and_plant():
    from rcmarm._optional import require
    from rcmarm.sim.plant import make_plant

    with pytest.raises(rcmarm.UnknownChoiceError, match="unknown extra 'nope'"):
        with require("nope", "x"):
            pass
    with pytest.raises(rcmarm.ConfigurationError, match="kinematic, mujoco"):
        make_plant("nope")
