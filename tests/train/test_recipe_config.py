"""Recipe switches in the experiment config (``loss=``, ``architecture=``, ``train.freeze_sensor``,
``sensor.mode=labels``, the decoder / loss choices) and the label-raster sensor encoder."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from bevtraj.baselines.mlp import MLPBaseline, MLPConfig
from bevtraj.conventions import FUTURE_STEPS, NUM_AGENT_FEATURES, PAST_STEPS, BEVClass
from bevtraj.data.schema import Batch
from bevtraj.model.bevtraj import BEVTraj
from bevtraj.model.config import LossConfig, loss_preset
from bevtraj.model.sensor_encoder import SensorEncoder, sensor_encoder_preset
from bevtraj.train.config import ConfigError, from_dict, load_config, to_dict
from bevtraj.train.module import build_model

# ---------- loss recipes ----------


def test_loss_recipes_pick_the_preset_losses() -> None:
    assert load_config("tiny").loss is None
    paper = load_config("tiny", ["loss=paper"])
    assert paper.loss == "paper" and paper.model.loss == loss_preset("paper") == LossConfig()
    wta = load_config("tiny", ["loss=wta"])
    assert wta.loss == "wta" and wta.model.loss == loss_preset("wta")
    assert wta.model.loss.recipe == "wta" and wta.model.loss.goal_loss == "smooth_l1"
    # The recipe only changes the loss.
    assert wta.model.d_model == paper.model.d_model and wta.model.decoder == paper.model.decoder


@pytest.mark.parametrize(
    "overrides",
    [["loss=paper", "model.loss.kl_weight=3"], ["model.loss.kl_weight=3", "loss=paper"]],
)
def test_explicit_loss_values_win_over_the_recipe(overrides: list[str]) -> None:
    cfg = load_config("tiny", overrides)
    assert cfg.model.loss == replace(loss_preset("paper"), kl_weight=3.0)


def test_explicit_values_on_top_of_wta() -> None:
    cfg = load_config("tiny", ["loss=wta", "model.loss.goal_weight=7", "model.loss.shared_winner=false"])
    assert cfg.model.loss == replace(loss_preset("wta"), goal_weight=7.0, shared_winner=False)


def test_loss_recipe_from_a_yaml_file(tmp_path: Path) -> None:
    path = tmp_path / "exp.yaml"
    path.write_text("extends: tiny\nloss: wta\nmodel:\n  loss:\n    cls_weight: 0.25\n")
    cfg = load_config(path)
    assert cfg.model.loss == replace(loss_preset("wta"), cls_weight=0.25)
    # The command line still wins over the file.
    cfg = load_config(path, ["loss=paper"])
    assert cfg.model.loss == replace(loss_preset("paper"), cls_weight=0.25)


def test_unknown_loss_recipe_raises() -> None:
    with pytest.raises(ConfigError, match=r"loss.*bogus"):
        load_config("tiny", ["loss=bogus"])


def test_recipe_survives_the_checkpoint_round_trip() -> None:
    cfg = load_config("tiny", ["loss=wta", "model.loss.sigma_weight=0.5", "architecture=mlp"])
    back = from_dict(to_dict(cfg))
    assert back.loss == "wta" and back.architecture == "mlp"
    assert back.model.loss == replace(loss_preset("wta"), sigma_weight=0.5)


# ---------- architecture ----------


def test_mlp_architecture_builds_the_baseline() -> None:
    cfg = load_config("tiny", ["architecture=mlp", "mlp.hidden_dim=32", "model.num_modes=4"])
    assert cfg.architecture == "mlp" and cfg.uses_sensors is False
    model = build_model(cfg)
    assert isinstance(model, MLPBaseline)
    assert model.num_modes == 4 and model.cfg == replace(MLPConfig(), hidden_dim=32)
    assert load_config("tiny").uses_sensors is True  # the fused tiny encoder reads sensors


def test_unknown_architecture_raises() -> None:
    with pytest.raises(ConfigError, match=r"architecture.*bogus"):
        load_config("tiny", ["architecture=bogus"])


def test_bad_mlp_config_raises() -> None:
    with pytest.raises(ConfigError, match="num_layers"):
        load_config("tiny", ["architecture=mlp", "mlp.num_layers=1"])


# ---------- freeze_sensor / sensor modes ----------


def test_freeze_sensor_needs_sensor_init() -> None:
    with pytest.raises(ConfigError, match="sensor_init"):
        load_config("tiny", ["train.freeze_sensor=true"])
    cfg = load_config("tiny", ["train.freeze_sensor=true", "train.sensor_init=/x/pretrain.ckpt"])
    assert cfg.train.freeze_sensor and cfg.train.sensor_init == "/x/pretrain.ckpt"


def test_freeze_sensor_needs_a_model_that_reads_sensors() -> None:
    with pytest.raises(ConfigError, match="freeze_sensor"):
        load_config("tiny", ["train.freeze_sensor=true", "train.sensor_init=/x.ckpt", "sensor.mode=labels"])
    with pytest.raises(ConfigError, match="freeze_sensor"):
        load_config("tiny", ["train.freeze_sensor=true", "train.sensor_init=/x.ckpt", "architecture=mlp"])


def test_sensor_cache_frames_must_be_positive() -> None:
    with pytest.raises(ConfigError, match="sensor_cache_frames"):
        load_config("tiny", ["train.sensor_cache_frames=0"])


def test_labels_mode_uses_the_label_channels_and_no_sensors() -> None:
    cfg = load_config("tiny", ["sensor.mode=labels"])
    assert cfg.model.bev_channels == len(BEVClass)
    assert cfg.uses_sensors is False
    assert load_config("tiny").model.bev_channels == load_config("tiny").sensor.out_channels != len(BEVClass)
    model = build_model(cfg)
    assert isinstance(model, BEVTraj) and isinstance(model.sensor_encoder, SensorEncoder)
    assert model.sensor_encoder.mode == "labels" and model.sensor_encoder.out_channels == len(BEVClass)
    assert not list(model.sensor_encoder.parameters())


# ---------- decoder / loss choices ----------


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("model.decoder.anchor=bogus", "decoder.anchor"),
        ("model.loss.mode_target=bogus", "loss.mode_target"),
        ("model.loss.recipe=bogus", "loss.recipe"),
        ("model.loss.goal_loss=bogus", "loss.goal_loss"),
        ("model.decoder.steps_per_token=7", "steps_per_token"),
    ],
)
def test_bad_choices_raise_naming_the_key(override: str, key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config("tiny", [override])


def test_good_choices_are_kept() -> None:
    cfg = load_config(
        "tiny",
        [
            "model.decoder.anchor=goal",
            "model.decoder.cumulative=true",
            "model.decoder.steps_per_token=5",
            "model.normalize=true",
            "model.loss.mode_target=best",
        ],
    )
    dec = cfg.model.decoder
    assert (dec.anchor, dec.cumulative, dec.steps_per_token) == ("goal", True, 5)
    assert cfg.model.normalize is True and cfg.model.loss.mode_target == "best"


# ---------- the label-raster sensor encoder ----------


def _label_batch(labels: torch.Tensor | None, b: int = 2) -> Batch:
    return Batch(
        agents_past=torch.zeros(b, 2, PAST_STEPS, NUM_AGENT_FEATURES),
        agents_past_valid=torch.ones(b, 2, PAST_STEPS, dtype=torch.bool),
        agents_future=torch.zeros(b, 2, FUTURE_STEPS, 4),
        agents_future_valid=torch.ones(b, 2, FUTURE_STEPS, dtype=torch.bool),
        agent_mask=torch.ones(b, 2, dtype=torch.bool),
        agent_types=torch.zeros(b, 2, dtype=torch.long),
        ego_slot=torch.ones(b, dtype=torch.long),
        future_keyframe=torch.ones(b, FUTURE_STEPS, dtype=torch.bool),
        target_to_ego=torch.zeros(b, 3),
        target_world=torch.zeros(b, 3, dtype=torch.float64),
        bev_labels=labels,
    )


def _labels(size: int, seed: int = 0) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    return torch.from_numpy(rng.integers(0, 2, size=(2, len(BEVClass), size, size), dtype=np.uint8))


def test_labels_encoder_area_averages_to_the_grid() -> None:
    enc = SensorEncoder(sensor_encoder_preset("tiny", mode="labels"))
    assert enc.grid.size == 64 and enc.out_channels == len(BEVClass)
    labels = _labels(128)
    got = enc(_label_batch(labels))
    assert got.shape == (2, len(BEVClass), 64, 64) and got.dtype == torch.float32
    raw = labels.numpy().astype(np.float64)
    want = raw.reshape(2, len(BEVClass), 64, 2, 64, 2).mean(axis=(3, 5))  # 2 x 2 block means
    np.testing.assert_allclose(got.numpy(), want, rtol=0, atol=1e-7)
    assert set(np.unique(got.numpy())) <= {0.0, 0.25, 0.5, 0.75, 1.0}


def test_labels_encoder_passes_grid_sized_labels_through() -> None:
    enc = SensorEncoder(sensor_encoder_preset("tiny", mode="labels"))
    labels = _labels(64, seed=1)
    got = enc(_label_batch(labels))
    assert got.dtype == torch.float32 and torch.equal(got, labels.float())


def test_labels_encoder_rejects_missing_or_wrong_labels() -> None:
    enc = SensorEncoder(sensor_encoder_preset("tiny", mode="labels"))
    with pytest.raises(ValueError, match="bev_labels"):
        enc(_label_batch(None))
    wrong = torch.zeros(2, len(BEVClass) + 1, 64, 64, dtype=torch.uint8)
    with pytest.raises(ValueError, match="bev_labels"):
        enc(_label_batch(wrong))
