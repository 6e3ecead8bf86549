from __future__ import annotations

import pytest

from bevtraj.data.sources.sim.source import SimSource
from bevtraj.sim.config import SensorConfig, WorldConfig


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"lanes_per_direction": (-1, 2)}, "lanes_per_direction"),
        ({"lanes_per_direction": (1, 3)}, "lanes_per_direction"),
        ({"curve_radius_m": (5.0, 50.0)}, "curve_radius_m min 5.0 is impossible"),
        ({"curve_radius_m": (80.0, 40.0)}, "min <= max"),
        ({"num_vehicles": (5, 500)}, "does not fit"),
        ({"num_parked": (0, 400)}, "does not fit along the curbs"),
        ({"num_steps": 50}, "num_steps"),
        ({"layouts": ("spaghetti",)}, "unknown layouts"),
        ({"p_rain": 1.5}, "p_rain"),
        ({"roundabout_radius_m": (5.0, 20.0)}, "roundabout_radius_m must lie in [12.0, 30.0]"),
        ({"roundabout_radius_m": (12.0, 60.0)}, "roundabout_radius_m"),
        ({"roundabout_radius_m": (20.0, 14.0)}, "roundabout_radius_m must have min <= max"),
        ({"p_roundabout": -0.1}, "p_roundabout"),
        ({"map_size_m": -10.0}, "map_size_m"),
        ({"p_curve": 1.2}, "p_curve"),
        ({"bend_radius_m": (10.0, 900.0)}, "bend_radius_m must lie in [25.0, 100000.0]"),
        ({"p_straight_bend": -0.5}, "p_straight_bend"),
        ({"p_stop_sign": 2.0}, "p_stop_sign"),
        ({"p_signal": -1.0}, "p_signal"),
        ({"speed_class_shares": (0.5, 0.6, 0.2)}, "speed_class_shares must be 3 shares"),
        ({"speed_class_shares": (0.5, 0.5)}, "speed_class_shares"),
        ({"parking_occupancy": (0.5, 1.2)}, "parking_occupancy must lie in [0.0, 1.0]"),
        ({"parking_occupancy": (0.9, 0.5)}, "parking_occupancy must have min <= max"),
        ({"num_roadworks": (0, 99)}, "num_roadworks must lie in [0, 50]"),
        ({"num_roadworks": (0.5, 2)}, "num_roadworks must be a (min, max) pair of ints"),
        ({"crowd_median": -1.0}, "crowd_median must be in [0, 100]"),
        ({"p_crowded": 2.0}, "p_crowded"),
    ],
)
def test_invalid_world_config_is_refused(changes: dict, needle: str) -> None:
    with pytest.raises(ValueError, match="sim config") as err:
        WorldConfig(**changes)
    assert needle in str(err.value)


@pytest.mark.parametrize(
    "changes",
    [{"lidar_beams": 0}, {"lidar_elevation_deg": (10.0, -10.0)}, {"lidar_dropout": 1.0}, {"image_width": 2}],
)
def test_invalid_sensor_config_is_refused(changes: dict) -> None:
    with pytest.raises(ValueError, match="sim config"):
        SensorConfig(**changes)


def test_refused_before_generation(tmp_path) -> None:
    with pytest.raises(ValueError, match="unknown WorldConfig keys"):
        SimSource(root=tmp_path, config={"num_lanes": 3})
    with pytest.raises(ValueError, match="num_scenes"):
        SimSource(root=tmp_path, num_scenes={"train": -1})
    assert not any(tmp_path.iterdir())


def test_valid_presets_and_fingerprint() -> None:
    a, b = WorldConfig.preset("demo"), WorldConfig.preset("demo")
    assert a.fingerprint() == b.fingerprint() != WorldConfig.preset("tiny").fingerprint()
    assert WorldConfig.from_dict(a.to_dict()) == a
    steps = a.sensor_steps()
    assert steps[0] == 20 and steps[-1] <= a.num_steps - 61
