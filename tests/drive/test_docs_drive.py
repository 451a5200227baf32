"""docs/drive.md against the code: every command of the protocol is documented, and its first
example runs as written."""

import re
from pathlib import Path

from rcmarm.drive.protocol import ARM_COMMANDS, SERVER_COMMANDS

DOC = (Path(__file__).parents[2] / "docs" / "drive.md").read_text()


def test_every_command_is_documented():
    missing = [c for c in [*ARM_COMMANDS, *SERVER_COMMANDS]
               if not re.search(rf"`{re.escape(c)}[(`]", DOC)]
    assert not missing, f"docs/drive.md does not name {missing}"


def test_the_first_example_runs():
    code = re.search(r"```python\n(.*?)```", DOC, re.S).group(1)
    exec(compile(code, "docs/drive.md", "exec"), {})


def test_the_readme_example_runs():
    readme = (Path(__file__).parents[2] / "README.md").read_text()
    code = re.search(r"## Driving an arm\n.*?```python\n(.*?)```", readme, re.S).group(1)
    exec(compile(code, "README.md", "exec"), {})
