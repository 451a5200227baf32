"""The API reference (issue 25.5): docs/conf.py builds it with Sphinx from the docstrings, with
the prose pages, warnings as errors (CI's last step). Here: every public function, class and
method of the documented packages has a docstring (the build flags one that has none), the
pending list holds only names still without one, every prose page is in the table of contents,
and, where Sphinx is installed (the docs extra), the build itself passes with no warning."""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _conf():
    spec = importlib.util.spec_from_file_location("rcmarm_docs_conf", DOCS / "conf.py")
    assert spec is not None and spec.loader is not None
    conf = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(conf)
    return conf


def _documented_modules() -> list[str]:
    """The modules the reference pages document (``automodule`` directives)."""
    names = []
    for page in sorted((DOCS / "api").glob("*.md")):
        names += re.findall(r"^\.\. automodule:: (\S+)$", page.read_text(), re.M)
    return names


def _public(modname: str):
    """(qualified name, kind, object) of every public function, class and method that autodoc
    documents for the module (its own and re-exported rcmarm objects)."""
    mod = importlib.import_module(modname)
    for name, obj in vars(mod).items():
        if name.startswith("_") or not (inspect.isclass(obj) or inspect.isfunction(obj)):
            continue
        if not getattr(obj, "__module__", "").startswith("rcmarm"):
            continue
        yield f"{modname}.{name}", "class" if inspect.isclass(obj) else "function", obj
        if inspect.isclass(obj):
            for mname, m in vars(obj).items():
                if mname.startswith("_"):
                    continue
                f = m.__func__ if isinstance(m, (staticmethod, classmethod)) else m
                if inspect.isfunction(f):
                    yield f"{modname}.{name}.{mname}", "method", getattr(obj, mname)


def test_every_prose_page_is_in_the_reference():
    index = (DOCS / "index.md").read_text()
    for page in DOCS.glob("*.md"):
        if page.name != "index.md":
            assert re.search(rf"^{page.stem}$", index, re.M), page.name
    assert "api/index" in index


def test_the_documented_modules_cover_the_packages():
    mods = set(_documented_modules())
    for pkg in ("model", "kinematics", "control", "sim", "scene", "drive", "geometry", "export",
                "study"):
        assert f"rcmarm.{pkg}" in mods
    assert {"rcmarm", "rcmarm.exceptions", "rcmarm.viz.figures", "rcmarm.viz.reproduce"} <= mods


def test_the_public_api_has_docstrings():
    pending = _conf().PENDING
    missing, seen = [], set()
    for modname in _documented_modules():
        if modname == "rcmarm":
            continue  # its page names load_robot and Robot (documented below as rcmarm.robot)
        for qual, kind, obj in _public(modname):
            seen.add(qual)
            if not (inspect.getdoc(obj) or "").strip() and qual not in pending:
                missing.append(f"{kind} {qual}")
    assert missing == []
    # a name waiting for its docstring is still a public member, still without one
    done = [q for q in pending if q in seen and any(
        (inspect.getdoc(o) or "").strip() for qq, _, o in _public(q.rsplit(".", 2)[0]) if qq == q)]
    assert done == [], "take these off docs/conf.py PENDING"
    assert pending <= seen, pending - seen


@pytest.mark.skipif(importlib.util.find_spec("sphinx") is None
                    or importlib.util.find_spec("myst_parser") is None,
                    reason="the docs extra (sphinx, myst-parser) is not installed")
def test_the_reference_builds_with_no_warning(tmp_path):
    r = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                        str(DOCS), str(tmp_path / "html")], capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-4000:]
    html = (tmp_path / "html" / "api" / "control.html").read_text()
    assert "TaskPriority" in html and "make_controller" in html
