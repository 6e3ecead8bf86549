"""Small worlds shared by the sim tests (built once per session: tests stay fast)."""

from __future__ import annotations

import pytest

from bevtraj.sim.config import SensorConfig, WorldConfig
from bevtraj.sim.world import World, build_world


@pytest.fixture(scope="session")
def tiny_config() -> WorldConfig:
    return WorldConfig.preset("tiny")


@pytest.fixture(scope="session")
def clean_config() -> WorldConfig:
    """Noise-free sensors, so geometry can be checked exactly (on seed 3's busy T junction: the
    roundabout layout is left out so that scene stays the one the sensor tests were sized for)."""
    return WorldConfig.preset("tiny").with_updates(
        layouts=("road", "t_junction", "cross", "double"),
        p_rain=0.0,
        sensors=SensorConfig(
            lidar_beams=32,
            lidar_azimuth_res_deg=1.0,
            lidar_sweeps=1,
            lidar_dropout=0.0,
            lidar_range_noise_m=0.0,
            image_height=64,
            image_width=112,
        ),
    )


@pytest.fixture(scope="session")
def clean_world(clean_config: WorldConfig) -> World:
    return build_world(3, clean_config)
