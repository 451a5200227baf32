"""Fixtures of the figure tests."""

from __future__ import annotations

import pytest

import rcmarm


@pytest.fixture(scope="module")
def robot() -> rcmarm.Robot:
    """The bundled Arm V1.0, once per module (a module's own ``robot`` fixture overrides it)."""
    return rcmarm.load_robot()
