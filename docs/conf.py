"""Sphinx configuration: the API reference from the docstrings, with the prose pages.

Build (the ``docs`` extra): ``sphinx-build -W --keep-going -b html docs docs/_build/html``;
warnings are errors, and a public function, class or method without a docstring is a warning.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
os.environ.setdefault("MPLBACKEND", "Agg")

project = "rcmarm"
author = "the rcmarm developers"
copyright = "the rcmarm developers"  # noqa: A001 (Sphinx's name)

extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode", "myst_parser"]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "img"]
html_theme = "alabaster"
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]

autodoc_default_options = {"members": True, "imported-members": True, "undoc-members": True,
                           "member-order": "bysource"}
autodoc_typehints = "description"
autodoc_typehints_format = "short"
autodoc_preserve_defaults = True
autodoc_mock_imports: list[str] = []
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
napoleon_use_ivar = True  # "Attributes:" as fields: a dataclass's fields are documented once

# The prose pages link to the source files (../src/..., ../examples/...) for GitHub readers:
# those links leave the documentation tree, so they are not cross-references to check.
suppress_warnings = ["myst.xref_missing"]


#: Public methods allowed without a docstring (none: every public function, class and method of
#: the reference has one). A name here that has a docstring is a warning too.
PENDING: set[str] = set()


def _flag_missing(app, what, name, obj, options, lines):
    """A public function, class or method of the reference without a docstring is a warning
    (an error under -W): the reference is the docstrings."""
    from sphinx.util import logging

    documented = any(s.strip() for s in lines)
    if name in PENDING:
        if documented:
            logging.getLogger("rcmarm.docs").warning(
                f"{name} has a docstring now: take it off conf.PENDING", type="rcmarm")
        return
    if what in ("function", "class", "method") and not documented:
        logging.getLogger("rcmarm.docs").warning(f"{what} {name} has no docstring",
                                                  type="rcmarm", subtype="docstring")


def _skip_foreign(app, what, name, obj, skip, options):
    """Document rcmarm's own objects only (a module's imports of typing or numpy are not its
    API)."""
    module = getattr(obj, "__module__", None)
    if isinstance(module, str) and not module.startswith("rcmarm"):
        return True
    return None


def setup(app):
    app.connect("autodoc-process-docstring", _flag_missing)
    app.connect("autodoc-skip-member", _skip_foreign)
