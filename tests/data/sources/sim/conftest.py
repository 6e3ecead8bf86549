"""The small world config shared by the sim source tests."""

from __future__ import annotations

import pytest

from bevtraj.sim.config import WorldConfig


@pytest.fixture(scope="session")
def tiny_config() -> WorldConfig:
    return WorldConfig.preset("tiny")
