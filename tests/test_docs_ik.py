"""docs/ik.md runs as written: its ```python blocks, in order, in one namespace (each asserts
what it claims)."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).parents[1] / "docs" / "ik.md"
BLOCKS = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S)


def test_the_python_blocks_run(capsys):
    assert BLOCKS, "docs/ik.md has no python block"
    ns: dict = {}
    for code in BLOCKS:
        exec(compile(code, str(DOC), "exec"), ns)  # noqa: S102  (the doc's own code)
    assert ns["status"] == "converged" and ns["res"].converged
    assert ns["res"].rcm_error <= 1e-6
    assert len(capsys.readouterr().out.splitlines()) == 2
