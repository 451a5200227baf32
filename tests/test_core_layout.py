"""The compiled core's layout (issue #22): ``src/rcmarm/_core/`` holds one unit per concern.

- no unit (``.c``) or header (``.h``) is above ~1,200 lines;
- the build (setup.py's Extension ``rcmarm._core``, read by running setup.py with
  ``setuptools.setup`` replaced) compiles exactly the ``.c`` files of the folder and depends on
  exactly its headers, and the old monolith ``_core.c`` is gone;
- the sdist ships the headers (MANIFEST.in), every header has an include guard, and every
  ``#include "..."`` of a unit names a header of the folder;
- the extension imported is built from these units (its ``Model``, ``StackStep`` and module
  functions are there): docs/architecture.md's table lists each unit.
"""

from __future__ import annotations

import re
import runpy
from pathlib import Path

import pytest
import setuptools

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "src" / "rcmarm" / "_core"
MAX_LINES = 1200

pytestmark = pytest.mark.skipif(not (ROOT / "setup.py").exists() or not CORE.is_dir(),
                                reason="needs the source tree")


def _units() -> list[Path]:
    return sorted(CORE.glob("*.c"))


def _headers() -> list[Path]:
    return sorted(CORE.glob("*.h"))


def _lines(p: Path) -> int:
    return len(p.read_text(encoding="utf-8").splitlines())


def test_the_folder_has_units_and_headers():
    names = {p.name for p in _units()}
    # the concerns of the issue: model and FK, batches, the fold, linear algebra, the twist,
    # the steppers, the stack and its task families, the module glue
    for expected in ("module.c", "model.c", "batch.c", "fold.c", "linalg.c", "twist.c",
                     "stack.c", "tasks_motion.c", "tasks_fixtures.c", "tasks_rates.c"):
        assert expected in names, expected
    assert "stepper.c" not in names  # resolved rates run on the stack's step (one SVD, one core)
    assert {"core.h", "kinematics.h", "linalg.h", "stack.h"} <= {p.name for p in _headers()}
    assert not (ROOT / "src" / "rcmarm" / "_core.c").exists(), "the monolith is back"


@pytest.mark.parametrize("path", _units() + _headers(), ids=lambda p: p.name)
def test_no_unit_above_the_limit(path):
    n = _lines(path)
    assert 0 < n <= MAX_LINES, f"{path.name}: {n} lines (at most {MAX_LINES})"


def test_every_unit_is_in_the_build(monkeypatch):
    captured: dict = {}
    monkeypatch.chdir(ROOT)
    monkeypatch.setattr(setuptools, "setup", lambda **kw: captured.update(kw))
    runpy.run_path(str(ROOT / "setup.py"))
    (ext,) = [e for e in captured["ext_modules"] if e.name == "rcmarm._core"]
    built = {(ROOT / s).resolve() for s in ext.sources}
    assert built == {p.resolve() for p in _units()}
    assert len(ext.sources) == len(built)  # each unit once
    assert {(ROOT / s).resolve() for s in ext.depends} == {p.resolve() for p in _headers()}


def test_the_sdist_ships_the_units():
    manifest = (ROOT / "MANIFEST.in").read_text(encoding="utf-8")
    assert re.search(r"^recursive-include src/rcmarm/_core .*\*\.h", manifest, re.M)
    assert re.search(r"^recursive-include src/rcmarm/_core .*\*\.c", manifest, re.M)


@pytest.mark.parametrize("path", _headers(), ids=lambda p: p.name)
def test_headers_have_include_guards(path):
    text = path.read_text(encoding="utf-8")
    m = re.search(r"^#ifndef (\w+)\n#define \1\n", text, re.M)
    assert m, f"{path.name}: no include guard"
    assert text.rstrip().endswith("#endif /* " + m.group(1) + " */")


def test_includes_name_the_folders_headers():
    headers = {p.name for p in _headers()}
    for p in _units() + _headers():
        for inc in re.findall(r'^#include "([^"]+)"', p.read_text(encoding="utf-8"), re.M):
            assert inc in headers, (p.name, inc)


def test_architecture_doc_lists_every_unit():
    doc = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    for p in _units() + _headers():
        assert f"`{p.name}`" in doc, p.name


def test_the_extension_is_built_from_the_units():
    from rcmarm import _core

    # one name from each unit's share of the Python API
    for name in ("Model", "StackStep", "TASK_TYPES", "_dls", "_svd_full", "_sincos",
                 "simd", "_set_simd", "set_errors", "CONSTANTS", "STEP_STATUSES"):
        assert hasattr(_core, name), name
    assert set(_core.Model.__dict__) >= {"pose", "fk_all", "poses", "jacobian", "fk_rows",
                                          "jacobian_rows", "fold_rows"}
    assert not hasattr(_core, "Stepper")  # resolved rates: StackStep's DLS row


def test_an_unbuilt_core_says_so(tmp_path):
    """The source folder without the extension: ImportError naming the build, not an
    AttributeError of the empty namespace package src/rcmarm/_core/ later."""
    import shutil
    import subprocess
    import sys

    pkg = ROOT / "src" / "rcmarm"
    dst = tmp_path / "rcmarm"
    shutil.copytree(pkg, dst, ignore=shutil.ignore_patterns("*.so", "*.pyd", "__pycache__"))
    assert (dst / "_core").is_dir() and not list(dst.glob("_core.*.so"))
    r = subprocess.run([sys.executable, "-c", "import rcmarm"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60,
                       env={"PYTHONPATH": str(tmp_path), "PATH": ""})
    assert r.returncode != 0
    assert "ImportError: rcmarm._core, the compiled core, is not built" in r.stderr
