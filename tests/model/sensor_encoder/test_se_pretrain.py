"""BEV segmentation pre-training: IoU function, loss, the loop on synthetic road batches, checkpoints."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from sensor_encoder_helpers import synthetic_road_batch

from bevtraj.model.sensor_encoder import sensor_encoder_preset
from bevtraj.model.sensor_encoder.seg_head import (
    CLASS_NAMES,
    BEVSegHead,
    iou_counts,
    iou_from_counts,
    labels_to_grid,
)
from bevtraj.train.pretrain import (
    PretrainConfig,
    build_segmentation_model,
    load_pretrained_encoder,
    predict_first_sample,
    pretrain,
    read_pretrain_checkpoint,
)
from bevtraj.viz.pretrain import plot_history, plot_prediction


def test_iou_matches_a_hand_computation() -> None:
    probs = torch.tensor(
        [
            [
                [[0.9, 0.2, 0.6], [0.1, 0.7, 0.4]],
                [[0.1, 0.1, 0.1], [0.1, 0.1, 0.1]],
                [[0.8, 0.8, 0.8], [0.8, 0.8, 0.8]],
            ]
        ]
    )
    labels = torch.tensor(
        [[[[1, 1, 0], [0, 1, 0]], [[0, 0, 0], [0, 0, 0]], [[1, 0, 0], [0, 0, 0]]]], dtype=torch.uint8
    )
    inter, union = iou_counts(probs, labels, 0.5)
    # class 0: predicted {00, 02, 11}, truth {00, 01, 11} -> I = 2, U = 4
    # class 1: nothing predicted nor true -> U = 0 -> NaN; class 2: I = 1, U = 6
    assert inter.tolist() == [2, 0, 1] and union.tolist() == [4, 0, 6]
    ious = iou_from_counts(inter, union)
    assert ious[0] == pytest.approx(0.5) and math.isnan(ious[1]) and ious[2] == pytest.approx(1 / 6)
    # Over a batch the counts add up (not the per-sample IoUs).
    i2, u2 = iou_counts(torch.cat([probs, probs]), torch.cat([labels, torch.zeros_like(labels)]), 0.5)
    assert i2.tolist() == [2, 0, 1] and u2.tolist() == [4 + 3, 0, 6 + 6]


def test_labels_are_max_pooled_to_a_coarser_grid() -> None:
    labels = torch.zeros(1, 4, 8, 8, dtype=torch.uint8)
    labels[0, 1, 3, 5] = 1  # a one-cell lane divider survives the 2x downsampling
    coarse = labels_to_grid(labels, 4)
    assert coarse.shape == (1, 4, 4, 4)
    assert torch.nonzero(coarse[0, 1]).tolist() == [[1, 2]]


def test_seg_head_losses_prefer_the_right_answer() -> None:
    labels = (torch.rand(2, 4, 16, 16) > 0.7).to(torch.uint8)
    good = (labels.float() * 2 - 1) * 5
    for loss in ("focal", "bce"):
        head = BEVSegHead(8, 8, loss=loss)
        assert head.loss(good, labels) < head.loss(-good, labels)
        assert head(torch.randn(2, 8, 16, 16)).shape == (2, 4, 16, 16)


def test_pretraining_learns_a_synthetic_road_and_saves_a_loadable_checkpoint(tmp_path: Path) -> None:
    enc_cfg = sensor_encoder_preset("tiny", mode="lidar")
    train = [synthetic_road_batch(2, points=8000, seed=s) for s in range(8)]
    val = [synthetic_road_batch(2, points=8000, seed=100 + s) for s in range(2)]
    cfg = PretrainConfig(
        encoder=enc_cfg, epochs=6, lr=5e-3, head_channels=16, loss="focal", warmup_fraction=0.0
    )
    out = tmp_path / "seg.ckpt"
    result = pretrain(cfg, train, val, out=out, progress=False)
    first, last = result.history[0], result.history[-1]
    assert last["train_loss"] < 0.5 * first["train_loss"]
    assert last["val_loss"] < 0.5 * first["val_loss"]
    # Untrained, the head predicts nothing (IoU 0); a few dozen steps find the road and the walkways.
    assert first["val_drivable"] < 0.1
    assert last["val_drivable"] > 0.7, result.history
    assert last["val_walkway"] > 0.5, result.history
    # The checkpoint rebuilds the same encoder.
    state = read_pretrain_checkpoint(out)
    assert state["epoch"] == 6 and len(state["history"]) == 6
    encoder = load_pretrained_encoder(out).eval()
    result.model.eval()
    with torch.no_grad():
        torch.testing.assert_close(encoder(val[0]), result.model.encoder(val[0]))


def test_a_fused_checkpoint_gives_its_lidar_branch(tmp_path: Path) -> None:
    from bevtraj.model.sensor_encoder.seg_head import BEVSegHead as Head
    from bevtraj.train.pretrain import SegmentationModel, save_checkpoint

    cfg = PretrainConfig(encoder=sensor_encoder_preset("tiny"))
    from bevtraj.model.sensor_encoder import build_sensor_encoder

    enc = build_sensor_encoder(cfg.encoder)
    path = tmp_path / "fused.ckpt"
    save_checkpoint(path, SegmentationModel(enc, Head(32, 8)), cfg, 1, [])
    lidar = load_pretrained_encoder(path, mode="lidar")
    assert lidar.lidar is not None and lidar.camera is None
    assert enc.lidar is not None
    for key, value in enc.lidar.state_dict().items():
        assert torch.equal(lidar.lidar.state_dict()[key], value)


def test_missing_labels_and_bad_checkpoints_are_reported(tmp_path: Path) -> None:
    from bevtraj.data.schema import DataError

    batch = synthetic_road_batch(1, points=100)
    batch.bev_labels = None
    cfg = PretrainConfig(encoder=sensor_encoder_preset("tiny", mode="lidar"), head_channels=8)
    with pytest.raises(DataError, match="needs BEV labels"):
        pretrain(cfg, [batch], [batch], progress=False)
    bad = tmp_path / "bad.ckpt"
    torch.save({"weights": 1}, bad)
    with pytest.raises(DataError, match="not a sensor-encoder pre-training checkpoint"):
        read_pretrain_checkpoint(bad)


def test_empty_sets_are_refused_and_the_rate_follows_the_warmup_cosine(tmp_path: Path) -> None:
    from bevtraj.data.schema import DataError
    from bevtraj.train.schedule import WarmupCosine

    cfg = PretrainConfig(
        encoder=sensor_encoder_preset("tiny", mode="lidar"), head_channels=8, epochs=2, warmup_fraction=0.25
    )
    batches = [synthetic_road_batch(1, points=200, seed=s) for s in range(2)]
    with pytest.raises(DataError, match="training set is empty"):
        pretrain(cfg, [], batches, progress=False)
    with pytest.raises(DataError, match="validation set is empty"):
        pretrain(cfg, batches, [], progress=False)
    rates: list[float] = []
    step = torch.optim.AdamW.step

    def record(self: torch.optim.AdamW, *args: object, **kwargs: object) -> object:
        rates.append(self.param_groups[0]["lr"])
        return step(self, *args, **kwargs)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(torch.optim.AdamW, "step", record)
        pretrain(cfg, batches, batches[:1], progress=False)
    # 2 epochs x 2 batches: warm-up of round(0.25 * 4) = 1 step, then the cosine to final_lr.
    expected = WarmupCosine(cfg.lr, cfg.final_lr, 1, 4)
    assert rates == [expected(i) for i in range(4)]
    assert rates[0] == cfg.lr and rates[-1] < cfg.lr


def test_the_first_sample_is_predicted_in_eval_mode_and_both_pictures_are_drawn(tmp_path: Path) -> None:
    from bevtraj.data.schema import DataError

    cfg = PretrainConfig(encoder=sensor_encoder_preset("tiny", mode="lidar"), head_channels=8)
    model = build_segmentation_model(cfg)
    batch = synthetic_road_batch(2, points=500)
    labels, probs = predict_first_sample(model, batch)
    size = model.encoder.grid.size
    assert not model.training and labels.shape == probs.shape == (len(CLASS_NAMES), size, size)
    assert batch.bev_labels is not None
    np.testing.assert_array_equal(labels, labels_to_grid(batch.bev_labels, size)[0].numpy())
    assert ((probs >= 0) & (probs <= 1)).all()
    picture = plot_prediction(labels, probs, model.encoder.grid.range_m, str(tmp_path / "pred.png"))
    assert picture == tmp_path / "pred.png" and picture.read_bytes()[:4] == b"\x89PNG"
    row = {"train_loss": 0.5, "val_loss": 0.4, "val_mean_iou": 0.3, **{f"val_{n}": 0.3 for n in CLASS_NAMES}}
    curve = plot_history([{"epoch": 1.0, **row}, {"epoch": 2.0, **row}], tmp_path / "curve.png")
    assert curve.read_bytes()[:4] == b"\x89PNG"
    batch.bev_labels = None
    with pytest.raises(DataError, match="needs BEV labels"):
        predict_first_sample(model, batch)


def test_pretraining_does_not_log_lightnings_advert(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    batches = [synthetic_road_batch(2, points=2000, seed=s) for s in range(2)]
    cfg = PretrainConfig(encoder=sensor_encoder_preset("tiny", mode="lidar"), epochs=1, head_channels=8)
    with caplog.at_level(logging.INFO):
        pretrain(cfg, batches, batches[:1], progress=False)
    messages = [record.getMessage() for record in caplog.records]
    assert any("GPU available" in m for m in messages)  # Lightning's own start-up lines still show
    assert not any("litlogger" in m for m in messages)
