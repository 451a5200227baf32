"""Layering of the package (issue #9): the source is parsed, nothing is imported.

- ``rcmarm.model`` (URDF, tree, coupling, arm description) imports nothing of the layers above
  it: ``rcmarm.kinematics``, ``control``, ``sim``, ``viz``, nor the facade ``rcmarm.robot``
  and the CLI — at module level or inside functions, absolute or relative.
- ``rcmarm.kinematics`` computes on the tree and the coupling; :class:`rcmarm.Robot`
  (``rcmarm/robot.py``) binds them. Nothing else reaches into the robot's internals: no
  ``._fast`` (the compiled model is ``rcmarm.kinematics.fast.compiled_model(robot)``) and no
  ``.tree.`` (``robot.joint_frame``, ``robot.frame_parents``, ``robot.arm.insertion_axis``...);
  ``robot.tree`` may only be handed, as an argument, to a kinematics function.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

import rcmarm

PKG = Path(rcmarm.__file__).resolve().parent
SRC = PKG.parent
FORBIDDEN_IN_MODEL = ("rcmarm.kinematics", "rcmarm.control", "rcmarm.sim", "rcmarm.viz",
                      "rcmarm.robot", "rcmarm.cli")

#: Files that still reach into the robot's internals, being migrated by their owners; the
#: replacement of each use is given. Empty it as they land (an entry whose file is clean is
#: checked like any other file).
ALLOWED_INTERNALS: set[str] = {
    # "rcmarm/...py",  # being migrated: `robot._fast.x` -> `compiled_model(robot).x`
}

_INTERNALS = re.compile(r"\._fast\b|\.tree\.")


def _modules(sub: str | None = None) -> list[Path]:
    root = PKG if sub is None else PKG / sub
    return sorted(root.rglob("*.py"))


def _rel(path: Path) -> str:
    return path.relative_to(SRC).as_posix()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imported(path: Path, text: str | None = None) -> list[tuple[int, str]]:
    """Every module an import statement (anywhere in the file) or an ``import_module`` /
    ``__import__`` call with a literal name refers to, resolved to absolute names; ``text``
    instead of the file's (a module at ``path``)."""
    if text is None:
        text = path.read_text(encoding="utf-8")
    tree = ast.parse(text, filename=str(path))
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            # `from .. import kinematics` names a module too
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
        elif isinstance(node, ast.Call) and node.args:
            fn = node.func
            fname = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
            arg = node.args[0]
            if (fname in ("import_module", "__import__") and isinstance(arg, ast.Constant)
                    and isinstance(arg.value, str)):
                out.append((node.lineno, arg.value))
    return out


def _is_under(mod: str, prefix: str) -> bool:
    return mod == prefix or mod.startswith(prefix + ".")


def test_model_modules_exist():
    names = {p.name for p in _modules("model")}
    assert {"urdf.py", "tree.py", "coupling.py", "arm.py", "loader.py"} <= names
    assert "robot.py" not in names  # the facade lives in rcmarm/robot.py


@pytest.mark.parametrize("path", _modules("model"), ids=_rel)
def test_model_imports_no_upper_layer(path):
    bad = [f"{_rel(path)}:{line}: imports {mod}" for line, mod in _imported(path)
           if any(_is_under(mod, p) for p in FORBIDDEN_IN_MODEL)]
    assert not bad, "\n".join(bad)


def test_the_import_check_sees_relative_and_nested_imports():
    src = ("from ..kinematics.fast import FastModel\n"
           "def f():\n    from .. import viz\n    import rcmarm.control\n"
           "    importlib.import_module('rcmarm.sim')\n"
           "from .tree import KinematicTree\n")
    mods = {m for _, m in _imported(PKG / "model" / "probe.py", src)}
    for m in ("rcmarm.kinematics.fast", "rcmarm.viz", "rcmarm.control", "rcmarm.sim",
              "rcmarm.model.tree"):
        assert m in mods


def _internal_uses(path: Path) -> list[str]:
    text = path.read_text(encoding="utf-8")
    out = [f"{_rel(path)}:{i}: {line.strip()}" for i, line in enumerate(text.splitlines(), 1)
           if _INTERNALS.search(line)]
    # `robot.tree` other than as a call argument (aliasing it, subscripting it...)
    tree = ast.parse(text, filename=str(path))
    args = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            args.update(id(a) for a in node.args)
            args.update(id(k.value) for k in node.keywords)
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr in ("tree", "_fast")
                and id(node) not in args):
            out.append(f"{_rel(path)}:{node.lineno}: .{node.attr} used other than as an "
                       "argument")
    return out


_OUTSIDE = [p for p in _modules() if not _rel(p).startswith("rcmarm/kinematics/")
            and _rel(p) != "rcmarm/robot.py"]


@pytest.mark.parametrize("path", _OUTSIDE, ids=_rel)
def test_no_module_outside_kinematics_reaches_into_robot_internals(path):
    uses = _internal_uses(path)
    if uses and _rel(path) in ALLOWED_INTERNALS:
        pytest.skip("being migrated:\n" + "\n".join(uses))
    assert not uses, "\n".join(uses)


def test_public_import_paths():
    import rcmarm.model as model
    from rcmarm.robot import Robot, load_robot

    assert rcmarm.Robot is Robot and rcmarm.load_robot is load_robot
    assert not hasattr(model, "Robot")
    assert model.RcmArm is rcmarm.model.arm.RcmArm
