"""Layering of the package (issues #9, #22): the source is parsed, nothing is imported.

- Every module keeps to the layer order of :mod:`rcmarm._layers` (docs/architecture.md,
  "Layers"): its run-time imports (module level and inside functions, absolute or relative,
  ``import_module`` with a literal name) name its own unit or the units of lower layers; the
  imports under ``if TYPE_CHECKING:`` are annotations and are not bound by it. No two modules
  import each other at run time, directly or through others (``ALLOWED_CYCLES`` is empty).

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
from rcmarm._layers import ALLOWED_CYCLES, LAYER_OF, LAYERS, unit_of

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


# ---------------------------------------------------------------- the layer order (issue #22)
def _exists(mod: str) -> bool:
    """Is ``mod`` (``rcmarm.x.y``) a module or package of the source tree (or the compiled
    core)?"""
    rel = Path(*mod.split(".")[1:]) if "." in mod else Path()
    base = PKG / rel
    return (base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()
            or (base != PKG and any(PKG.glob(f"{rel.as_posix()}.*.so")))
            or base.with_suffix(".pyi").is_file())


def _module_of(mod: str) -> str:
    """The module a dotted name refers to: the longest prefix that is a module (``rcmarm.sim.
    log.SimResult`` -> ``rcmarm.sim.log``)."""
    while "." in mod and not _exists(mod):
        mod = mod.rpartition(".")[0]
    return mod


def _is_type_checking(test: ast.expr) -> bool:
    return ((isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
            or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def _runtime_imports(path: Path, text: str | None = None) -> list[tuple[int, str, bool]]:
    """``(line, module, in_function)`` for every rcmarm module a statement or literal
    ``import_module``/``__import__`` of ``path`` imports at run time (not under ``if
    TYPE_CHECKING:``), resolved to the module it names."""
    if text is None:
        text = path.read_text(encoding="utf-8")
    tree = ast.parse(text, filename=str(path))
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: list[tuple[int, str, bool]] = []

    def visit(node: ast.AST, in_fn: bool) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:  # the else branch runs
                visit(child, in_fn)
            return
        mods: list[str] = []
        if isinstance(node, ast.Import):
            mods = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # `from .. import _core` imports the module rcmarm._core, not rcmarm's facade
            subs = [f"{mod}.{a.name}" for a in node.names if _exists(f"{mod}.{a.name}")]
            mods = subs if len(subs) == len(node.names) else [mod, *subs]
        elif isinstance(node, ast.Call) and node.args:
            fn = node.func
            fname = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
            arg = node.args[0]
            if (fname in ("import_module", "__import__") and isinstance(arg, ast.Constant)
                    and isinstance(arg.value, str)):
                mods = [arg.value]
        for m in mods:
            if m == "rcmarm" or m.startswith("rcmarm."):
                out.append((node.lineno, _module_of(m), in_fn))
        inner = in_fn or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        for child in ast.iter_child_nodes(node):
            visit(child, inner)

    visit(tree, False)
    return out


def _upward(path: Path, text: str | None = None) -> list[str]:
    """The imports of ``path`` that break the layer order, one line each."""
    me = unit_of(_module_name(path))
    bad = []
    for line, mod, in_fn in _runtime_imports(path, text):
        u = unit_of(mod)
        if u == me:
            continue
        where = "inside a function" if in_fn else "at module level"
        if u not in LAYER_OF:
            bad.append(f"{_rel(path)}:{line}: imports {mod}, of no layer (rcmarm/_layers.py)")
        elif LAYER_OF[u] >= LAYER_OF[me]:
            how = "its own layer's" if LAYER_OF[u] == LAYER_OF[me] else "a higher layer's"
            bad.append(f"{_rel(path)}:{line}: {me} (layer {LAYER_OF[me]}) imports {mod} "
                       f"{where}, {how} unit {u} (layer {LAYER_OF[u]})")
    return bad


def _units() -> set[str]:
    """Every unit of the source tree: the subpackages and top-level modules of rcmarm."""
    out = {"rcmarm"}
    for p in PKG.iterdir():
        if p.is_dir() and (p / "__init__.py").is_file():
            out.add(p.name)
        elif p.suffix in (".py", ".pyi") and p.name != "__init__.py":
            out.add(p.stem)
        elif p.suffix == ".so":
            out.add(p.name.split(".")[0])
    return out


def test_every_unit_has_a_layer():
    missing = sorted(_units() - set(LAYER_OF))
    assert not missing, f"units without a layer in rcmarm/_layers.py: {', '.join(missing)}"
    stale = sorted(set(LAYER_OF) - _units())
    assert not stale, f"rcmarm/_layers.py names units that do not exist: {', '.join(stale)}"
    names = [u for layer in LAYERS for u, _ in layer]
    assert len(names) == len(set(names))  # each unit in one layer


@pytest.mark.parametrize("path", _modules(), ids=_rel)
def test_imports_keep_to_the_layer_order(path):
    bad = _upward(path)
    assert not bad, "\n".join(bad)


def _graph() -> dict[str, set[str]]:
    """Module -> the modules it imports at run time (not itself)."""
    g: dict[str, set[str]] = {}
    for p in _modules():
        me = _module_name(p)
        g[me] = {m for _, m, _ in _runtime_imports(p) if m != me}
    return g


def _cycles(g: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out = []
    for root in sorted(g):
        if root in index:
            continue
        work = [(root, iter(sorted(g.get(root, ()))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(g.get(w, ())))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = set()
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.add(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(frozenset(comp))
    return out


def test_no_import_cycles():
    cycles = [c for c in _cycles(_graph()) if c not in ALLOWED_CYCLES]
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(sorted(c)) for c in cycles)
    for c, why in ALLOWED_CYCLES.items():  # an allowed cycle says why, and still exists
        assert why.strip() and c in _cycles(_graph()), sorted(c)


def test_the_cycle_finder_finds_cycles():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e"}, "f": {"d"}}
    assert _cycles(g) == [frozenset("abc")]
    assert _cycles({"x": {"y"}, "y": set()}) == []


def test_the_layer_check_sees_function_level_and_relative_imports():
    """A function-level import of a higher layer is caught; a TYPE_CHECKING one is not; a
    ``from .. import _core`` names the compiled core, not the facade."""
    src = ("from typing import TYPE_CHECKING\n"
           "from .. import _core\n"
           "from ..control.params import ResolvedRatesParams\n"
           "if TYPE_CHECKING:\n    from ..viz.figures import Figure\n"
           "else:\n    import rcmarm.study\n"
           "def f():\n    from ..viz.safety import plot_safety\n"
           "    importlib.import_module('rcmarm.cli')\n"
           "    from .. import drive\n")
    probe = PKG / "sim" / "probe.py"
    bad = _upward(probe, src)
    assert any("rcmarm.viz.safety inside a function" in b for b in bad)
    assert any("rcmarm.cli inside a function" in b for b in bad)
    assert any("imports rcmarm.drive inside a function, a higher layer's" in b for b in bad)
    assert any("imports rcmarm.study at module level" in b for b in bad)
    assert not any("viz.figures" in b or "_core" in b or "control" in b for b in bad), bad
    assert len(bad) == 4, bad
    # the layer's peers are refused too: scene, study and drive do not import each other
    assert _upward(PKG / "scene" / "probe.py", "from ..drive import Arm\n")
    assert not _upward(PKG / "scene" / "probe.py", "from ..sim.log import atomic_write\n")


def test_the_layers_are_documented():
    """docs/architecture.md's "Layers" table lists the units of rcmarm/_layers.py, layer by
    layer, lowest first."""
    text = (SRC.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    section = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    rows = [r for r in section.splitlines() if re.match(r"^\| *\d+ *\|", r)]
    documented = [tuple(re.findall(r"`([a-z_]+)`", r.split("|")[2])) for r in rows]
    assert documented == [tuple(u for u, _ in layer) for layer in LAYERS]
