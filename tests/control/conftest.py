"""Markers of the control tests: ``slow`` runs only with RCMARM_SLOW=1 (e.g. the 200-target
task-priority reach test; its numbers also come from benchmarks/compare_priority.py)."""

from __future__ import annotations

import os

import pytest


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long statistical runs (set RCMARM_SLOW=1)")


def pytest_collection_modifyitems(config, items):
    if os.environ.get("RCMARM_SLOW"):
        return
    skip = pytest.mark.skip(reason="slow: set RCMARM_SLOW=1 to run")
    for item in items:
        if item.get_closest_marker("slow") is not None:
            item.add_marker(skip)
