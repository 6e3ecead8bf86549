"""The packaged presets (configs/presets/*.yaml): the paper's numbers, the tiny sizes, bad names."""

from __future__ import annotations

import pytest

from bevtraj.conventions import BEVClass
from bevtraj.model.config import ModelConfig, model_preset, resolve
from bevtraj.model.presets import PRESETS
from bevtraj.model.sensor_encoder.config import SensorEncoderConfig, sensor_encoder_preset


def test_the_paper_preset_is_the_papers_sizes_and_the_dataclass_defaults() -> None:
    paper = model_preset("paper")
    # Sec. III / IV-B of the paper.
    assert (paper.d_model, paper.num_modes, paper.future_steps) == (256, 10, 60)
    assert (paper.bev_channels, paper.bev_size, paper.bev_range_m) == (512, 128, 51.2)
    assert (paper.encoder.pre_encoder_layers, paper.encoder.local_layers) == (2, 6)
    assert (paper.encoder.bda.num_queries, paper.encoder.bda.num_layers) == (256, 3)
    assert (paper.decoder.sgcp_bda.num_queries, paper.decoder.num_refine_layers) == (256, 5)
    assert (paper.decoder.anchor, paper.decoder.cumulative, paper.normalize) == ("none", False, False)
    assert paper.decoder.goal_center == "cv"
    assert paper.loss.recipe == "paper" and paper.loss.mode_target == "posterior"
    # The dataclass defaults are the same values, so a config without a preset means the paper.
    assert paper == resolve(ModelConfig())
    assert sensor_encoder_preset("paper") == SensorEncoderConfig()


def test_the_tiny_preset_sizes_follow_their_owners() -> None:
    tiny = model_preset("tiny")
    assert (tiny.d_model, tiny.num_modes, tiny.bev_size) == (64, 6, 64)
    assert tiny.bev_channels == len(BEVClass)  # the label raster's classes
    assert tiny.encoder.d_model == tiny.encoder.bda.d_model == tiny.decoder.sgcp_bda.d_model == 64
    assert tiny.decoder.sgcp_bda.grid_size == tiny.encoder.bda.grid_size == 64
    assert not tiny.decoder.sgcp_bda.learnable_reference
    sensor = sensor_encoder_preset("tiny")
    assert (sensor.bev_size, sensor.out_channels) == (64, 32)
    assert sensor_encoder_preset("tiny", mode="lidar").mode == "lidar"


@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_file_builds(name: str) -> None:
    assert isinstance(model_preset(name), ModelConfig)
    assert isinstance(sensor_encoder_preset(name), SensorEncoderConfig)


def test_unknown_presets_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown model preset 'huge'"):
        model_preset("huge")
    with pytest.raises(ValueError, match="unknown sensor encoder preset 'huge'"):
        sensor_encoder_preset("huge")
