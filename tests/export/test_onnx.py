"""ONNX export: onnxruntime on CPU matches PyTorch to 1e-4 on real windows; bad input is one line."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime")

from bevtraj.cli import main
from bevtraj.data.collate import collate_samples
from bevtraj.data.dataset import WindowDataset
from bevtraj.data.sources.base import make_source
from bevtraj.export.onnx_export import export_onnx, verify_onnx
from bevtraj.export.runtime import OnnxPredictor
from bevtraj.export.spec import ExportError, OpsetError
from bevtraj.prediction import Prediction
from bevtraj.train.predictor import CheckpointPredictor

AV2_LIDAR_LOG = "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"  # LiDAR sweeps at steps 116 and 117


def assert_match(got: Prediction, expected: Prediction, tol: float = 1e-4) -> None:
    for name in ("trajs", "probs", "goals"):
        a, b = getattr(got, name), getattr(expected, name)
        assert a.shape == b.shape, name
        assert float((a - b).abs().max()) <= tol, f"{name}: max |onnx - torch| = {float((a - b).abs().max())}"


@pytest.fixture(scope="module")
def mini_val(scenarionet_root: Path) -> WindowDataset:
    return WindowDataset(
        make_source("scenarionet", scenarionet_root), "mini_val", max_agents=12, sensors=False
    )


@pytest.mark.parametrize("overrides", [("model.use_bev=false",), ("sensor.mode=precomputed",)])
def test_trajectory_model_matches_pytorch_on_scenarionet(
    make_checkpoint: Callable[..., Path], mini_val: WindowDataset, tmp_path: Path, overrides: tuple[str, ...]
) -> None:
    ckpt = make_checkpoint(*overrides)
    info = export_onnx(ckpt, tmp_path / "model.onnx", batch_size=4)
    assert info.kind == ("none" if "use_bev" in overrides[0] else "bev")
    n = CheckpointPredictor(ckpt).config.data.max_agents
    assert info.inputs["agents_past"] == (4, n, 21, 16) and n > 12  # the checkpoint's N slots
    # 6 windows spread over the split, with N = 12 slots: the runtime pads them to the exported N and
    # splits them into 4 + 2 (padded to 4); padding must change nothing.
    batch = collate_samples([mini_val[i] for i in np.linspace(0, len(mini_val) - 1, 6).astype(int)])
    if info.kind == "bev":
        gen = torch.Generator().manual_seed(1)
        batch.bev_features = torch.randn(6, *info.inputs["bev"][1:], generator=gen)
    expected = CheckpointPredictor(ckpt).predict(batch)
    onnx_predictor = OnnxPredictor(info.path)
    assert onnx_predictor.kind == info.kind and onnx_predictor.batch_size == 4
    assert_match(onnx_predictor.predict(batch), expected)
    if info.kind == "none":  # `bevtraj export --verify`: the same comparison on the example inputs
        diffs = verify_onnx(info.path, ckpt)
        assert set(diffs) == {"trajs", "probs", "goals"} and max(diffs.values()) <= 1e-4


def test_lidar_path_matches_pytorch_on_av2(
    make_checkpoint: Callable[..., Path], av2_root: Path, tmp_path: Path
) -> None:
    ckpt = make_checkpoint("sensor.mode=lidar")
    predictor = CheckpointPredictor(ckpt)
    scene = make_source("av2", av2_root).load_scene(AV2_LIDAR_LOG)
    valid = [agent for agent, ok in zip(scene.agent_ids, scene.valid[:, 116], strict=True) if ok]
    batch = predictor.scene_batch(scene, 116, agents=valid[:3])  # 3 windows: split into 2 + 1 (padded)
    assert batch.lidar is not None and batch.lidar.shape[1] > 90_000  # the real sweep, ~99k points
    info = export_onnx(ckpt, tmp_path / "lidar.onnx", batch_size=2, max_points=100_000)
    assert info.kind == "lidar" and info.inputs["lidar"] == (2, 100_000, 5)
    expected = predictor.predict(batch)
    runtime = OnnxPredictor(info.path)
    assert_match(runtime.predict(batch), expected)
    # step 117 aggregates two sweeps (~199k points): more than exported, refused naming the limit
    with pytest.raises(ExportError, match="more than the 100000"):
        runtime.predict(predictor.scene_batch(scene, 117, agents=valid[:1]))


@pytest.mark.parametrize(
    ("overrides", "kind", "message"),
    [
        (("model.use_bev=false",), "lidar", "has no BEV input or sensor encoder"),
        (("sensor.mode=precomputed",), "lidar", "no sensor encoder that reads sensors"),
        ((), "lidar", "camera lift-splat"),
        ((), "auto", "camera lift-splat"),
        (("sensor.mode=lidar",), "none", "use --input bev or lidar"),
    ],
)
def test_kind_the_checkpoint_cannot_give(
    make_checkpoint: Callable[..., Path], tmp_path: Path, overrides: tuple[str, ...], kind: str, message: str
) -> None:
    with pytest.raises(ExportError, match=message):
        export_onnx(make_checkpoint(*overrides), tmp_path / "x.onnx", kind=kind)
    assert not (tmp_path / "x.onnx").exists()


def test_opset_that_cannot_express_an_op(make_checkpoint: Callable[..., Path], tmp_path: Path) -> None:
    with pytest.raises(OpsetError, match="outside the exporter's range"):
        export_onnx(make_checkpoint("model.use_bev=false"), tmp_path / "x.onnx", opset=30)
    with pytest.raises(OpsetError, match=r"opset 13 cannot express .*scaled_dot_product_attention"):
        export_onnx(make_checkpoint("model.use_bev=false"), tmp_path / "x.onnx", opset=13)
    with pytest.raises(OpsetError, match=r"opset 17 cannot express aten::scatter_reduce 'amax'.*>= 18"):
        export_onnx(make_checkpoint("sensor.mode=lidar"), tmp_path / "x.onnx", opset=17, max_points=1000)
    assert not (tmp_path / "x.onnx").exists()


def test_cli_export_errors_are_one_line(
    make_checkpoint: Callable[..., Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ckpt = str(make_checkpoint("model.use_bev=false"))
    assert main(["export", ckpt, "--out", str(tmp_path / "x.onnx"), "--input", "lidar"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bevtraj export: error: checkpoint") and err.count("\n") == 1
    assert main(["export", str(tmp_path / "missing.ckpt"), "--out", str(tmp_path / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert "missing.ckpt: no such file" in err and err.count("\n") == 1
    assert main(["export", ckpt, "--out", str(tmp_path / "x.onnx"), "--opset", "12"]) == 2
    err = capsys.readouterr().err
    assert "opset 12 cannot express" in err and err.count("\n") == 1
