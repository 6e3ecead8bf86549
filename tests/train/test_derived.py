"""Followers of the experiment config: copied from their owner, and refused when set against it."""

from __future__ import annotations

from pathlib import Path

import pytest

from bevtraj.train.config import ConfigError, from_dict, load_config, to_dict
from bevtraj.train.derived import FOLLOWERS, lookup


@pytest.mark.parametrize(
    ("override", "follower", "owner"),
    [
        ("model.encoder.d_model=128", "model.encoder.d_model", "model.d_model"),
        ("model.decoder.sgcp_bda.d_model=32", "model.decoder.sgcp_bda.d_model", "model.d_model"),
        ("model.encoder.bda.range_m=40", "model.encoder.bda.range_m", "sensor.bev_range_m"),
        ("model.bev_range_m=60", "model.bev_range_m", "sensor.bev_range_m"),
        ("model.bev_size=32", "model.bev_size", "sensor.bev_size"),
        ("model.bev_channels=7", "model.bev_channels", "sensor.out_channels"),
    ],
)
def test_a_follower_set_against_its_owner_is_refused_naming_both(
    override: str, follower: str, owner: str
) -> None:
    with pytest.raises(ConfigError) as err:
        load_config("tiny", [override])
    message = str(err.value)
    assert follower in message and owner in message and "\n" not in message


def test_a_follower_set_in_a_file_is_refused_too(tmp_path: Path) -> None:
    path = tmp_path / "exp.yaml"
    path.write_text("extends: tiny\nmodel:\n  encoder:\n    d_model: 96\n")
    with pytest.raises(ConfigError, match=r"model\.encoder\.d_model=96 contradicts model\.d_model=64"):
        load_config(path)


def test_owners_reach_every_follower() -> None:
    cfg = load_config("tiny", ["model.d_model=96", "sensor.bev_range_m=60", "sensor.bev_size=32"])
    for follower, owner in FOLLOWERS.items():
        assert lookup(cfg, follower) == lookup(cfg, owner), (follower, owner)
    assert cfg.model.bev_range_m == 60.0 and cfg.model.encoder.bda.grid_size == 32


def test_a_follower_that_agrees_with_its_owner_is_accepted() -> None:
    cfg = load_config("tiny", ["model.d_model=96", "model.encoder.d_model=96"])
    assert cfg.model.encoder.d_model == 96


def test_a_saved_config_loads_back_unchanged() -> None:
    # Checkpoints store every follower; they agree with their owners, so nothing is refused.
    cfg = load_config("demo", ["sensor.bev_range_m=40"])
    assert to_dict(from_dict(to_dict(cfg))) == to_dict(cfg)
