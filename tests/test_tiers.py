"""The quick tier's list of slow tests (tests/helpers.py ``SLOW_TESTS``) names tests that exist:
a renamed or removed test must leave the list too, or the quick tier would silently run it."""

from __future__ import annotations

import ast
from pathlib import Path

from helpers import SLOW_TESTS

ROOT = Path(__file__).resolve().parent.parent


def _test_functions(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {n.name for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.name.startswith("test")}


def test_every_slow_entry_names_a_test():
    assert SLOW_TESTS
    for rel, names in SLOW_TESTS.items():
        path = ROOT / rel
        assert path.is_file(), f"SLOW_TESTS: {rel} does not exist"
        missing = set(names) - _test_functions(path)
        assert not missing, f"SLOW_TESTS: {rel} has no {sorted(missing)}"
        assert len(set(names)) == len(names), rel
