"""Shared fixtures: the models under test (loaded once, see ``helpers.load_model``).

Models: the bundled Arm V1.0 (``rcmarm.load_robot()``, skipped while it is not bundled), the dVRK
PSM (``tests/data/dvrk_psm``), and three example-robot-data arms (Panda, UR5, Kinova Gen2).
Test modules import shared code from ``helpers`` (never from ``conftest``: other conftest files
share that module name).
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest

import rcmarm
from helpers import (  # tests/ is on sys.path (rootdir conftest)
    ARM_MODELS,
    MODELS,
    SLOW_TESTS,
    load_model,
)


@pytest.fixture(params=MODELS)
def model(request) -> rcmarm.Robot:
    """Every test model in turn."""
    return load_model(request.param)


@pytest.fixture(params=ARM_MODELS)
def arm_model(request) -> rcmarm.Robot:
    """Every model with an arm description (the bundled arm and the PSM)."""
    return load_model(request.param)


@pytest.fixture
def arm_v1() -> rcmarm.Robot:
    return load_model("arm_v1")


@pytest.fixture
def psm() -> rcmarm.Robot:
    return load_model("psm")


@pytest.fixture
def rng(request) -> np.random.Generator:
    """A generator seeded from the test's id, so that reruns are reproducible."""
    return np.random.default_rng(zlib.crc32(request.node.nodeid.encode()))


def pytest_collection_modifyitems(config, items):
    """Mark the tests of :data:`helpers.SLOW_TESTS` ``slow``."""
    root = config.rootpath
    for item in items:
        rel = item.path.relative_to(root).as_posix() if item.path.is_relative_to(root) else ""
        name = getattr(item, "originalname", None) or item.name
        if name in SLOW_TESTS.get(rel, ()):
            item.add_marker(pytest.mark.slow)
