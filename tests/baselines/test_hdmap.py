"""The HD-map baseline: output contract, loss, that it overfits a small batch, the map range (crop and
model), bad map input (empty crops, NaN points, single points, no map), its config section, the data
path (crops only for this architecture) and ``bevtraj train`` / ``evaluate --model hdmap``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from bevtraj.baselines.hdmap import HDMapBaseline, HDMapConfig
from bevtraj.baselines.hdmap_inputs import agent_inputs, map_points
from bevtraj.cli import main
from bevtraj.conventions import FUTURE_STEPS
from bevtraj.data.collate import collate_samples
from bevtraj.data.map_crop import VectorMapConfig
from bevtraj.data.schema import Batch, DataError, Sample, Scene, Window
from bevtraj.data.vector_map import MapType, SceneMap
from bevtraj.data.windows import make_sample
from bevtraj.model.losses import mode_errors
from bevtraj.prediction import Predictor
from bevtraj.train.config import ConfigError, load_config

from .wta_check import assert_weighted_wta_loss

T, NOW = 100, 30
LANE = int(MapType.LANE)
SMALL = HDMapConfig(hidden_dim=32, ffn_dim=64, max_polylines=32)


def arc(radius: float, s0: float, s1: float, step: float = 0.5) -> np.ndarray:
    """The circle about (0, radius) through the origin (heading +x there; radius < 0 turns right),
    from arc length s0 to s1."""
    a = np.linspace(s0, s1, int((s1 - s0) / step) + 1) / radius
    return np.stack((radius * np.sin(a), radius - radius * np.cos(a)), 1)


def curve_scene(radius: float, speed: float, far: bool = True, name: str = "s") -> Scene:
    """A car on a left curve (its centreline a lane), a parked ego at (-5, 0), a parked car 80 m to
    the side (``far``) and a second, straight lane 80 m away."""
    t = (np.arange(T) - NOW) * 0.1
    a = speed * t / radius
    car = np.stack((radius * np.sin(a), radius - radius * np.cos(a)), 1)
    rows = [car, np.tile([-5.0, 0.0], (T, 1))] + ([np.tile([0.0, -80.0], (T, 1))] if far else [])
    headings = [a, np.zeros(T)] + ([np.zeros(T)] if far else [])
    n = len(rows)
    far_lane = np.stack((np.linspace(-40, 40, 81), np.full(81, -80.0)), 1)
    lanes = (arc(radius, -60.0, 120.0), far_lane)
    return Scene(
        name=name,
        source="memory",
        timestamps=np.arange(T) * 0.1,
        agent_ids=("car", "ego", "far")[:n],
        agent_types=np.zeros(n, dtype=np.int64),
        sizes=np.ones((n, 3)),
        positions=np.stack(rows),
        headings=np.stack(headings),
        valid=np.ones((n, T), bool),
        ego_index=1,
        keyframe=np.ones(T, bool),
        vector_map=SceneMap(lanes, np.array([LANE, LANE]), ((), ())),
    )


def batch_of(scenes: list[Scene], crop: VectorMapConfig | None = None) -> Batch:
    crop = crop or SMALL.crop()
    return collate_samples(
        [make_sample(s, Window(s.name, NOW, 0), max_agents=4, vector_map=crop) for s in scenes]
    )


def model(cfg: HDMapConfig = SMALL, k: int = 6, seed: int = 0) -> HDMapBaseline:
    torch.manual_seed(seed)
    return HDMapBaseline(cfg, num_modes=k).eval()


@pytest.mark.parametrize("fusion", ["early", "late"])
def test_forward_shapes_probabilities_and_sigmas(fusion: str) -> None:
    net = model(replace(SMALL, fusion=fusion))
    assert isinstance(net, Predictor)
    batch = batch_of([curve_scene(40.0, 10.0), curve_scene(-30.0, 6.0, name="s")])
    pred = net.predict(batch)
    assert pred.trajs.shape == (2, 6, FUTURE_STEPS, 5) and pred.probs.shape == (2, 6)
    assert pred.goals is None and bool(torch.isfinite(pred.trajs).all())
    torch.testing.assert_close(pred.probs.sum(-1), torch.ones(2))
    assert bool((pred.trajs[..., 2:4] >= SMALL.sigma_min).all())
    assert bool((pred.trajs[..., 4].abs() < 1).all())
    logits = pred.aux.layer_logits
    assert isinstance(logits, list) and len(logits) == 1
    torch.testing.assert_close(logits[0].softmax(-1), pred.probs)


def test_loss_terms_are_the_weighted_wta_terms() -> None:
    net = HDMapBaseline(replace(SMALL, reg_weight=2.0, sigma_weight=0.5, cls_weight=3.0), num_modes=4)
    batch = batch_of([curve_scene(40.0, 10.0), curve_scene(25.0, 8.0)])
    batch.agents_future_valid[1, 0, 30:] = False
    assert_weighted_wta_loss(net, batch, reg=2.0, sigma=0.5, cls=3.0)


def test_overfits_one_small_batch() -> None:
    torch.manual_seed(0)
    net = HDMapBaseline(SMALL, num_modes=6).train()
    curves = [(40.0, 10.0), (-25.0, 7.0), (60.0, 12.0), (1e4, 9.0)]  # radius, speed
    scenes = [curve_scene(r, v, name=f"s{i}") for i, (r, v) in enumerate(curves)]
    batch = batch_of(scenes)
    gt, valid = batch.agents_future[:, 0, :, :2], batch.agents_future_valid[:, 0]

    def measure() -> tuple[float, float]:
        with torch.no_grad():
            pred = net(batch)
            ade, _ = mode_errors(pred.trajs[..., :2], gt, valid)
            return float(net.loss(pred, batch)["total"]), float(ade.min(dim=1).values.mean())

    loss_before, ade_before = measure()
    opt = torch.optim.Adam(net.parameters(), lr=2e-3)
    for _ in range(150):
        opt.zero_grad()
        net.loss(net(batch), batch)["total"].backward()
        opt.step()
    loss_after, ade_after = measure()
    assert loss_after < 0.2 * loss_before, (loss_before, loss_after)
    assert ade_after < 0.08 * ade_before and ade_after < 2.0, (ade_before, ade_after)


def test_crop_of_the_config_honours_the_map_range() -> None:
    """The data cut for the model keeps the lane 80 m away only with ``map_range_m=inf``."""
    scene = curve_scene(40.0, 10.0)

    def lowest_y(cfg: HDMapConfig) -> float:
        b = batch_of([scene], cfg.crop())
        assert b.map_polylines is not None and b.map_points_valid is not None
        return float(b.map_polylines[b.map_points_valid].min(dim=0).values[1])

    assert lowest_y(SMALL) > -51.0  # the target frame is near the ego frame here
    assert lowest_y(replace(SMALL, map_range_m=float("inf"))) == pytest.approx(-80.0, abs=1.0)


def test_model_ignores_polylines_and_agents_beyond_the_map_range() -> None:
    """A batch cut with the full map and a far agent is read exactly as one cut at the model's range
    without that agent; the near lane and the near agents do matter."""
    net = model()
    full = batch_of([curve_scene(40.0, 10.0)], replace(SMALL, map_range_m=float("inf")).crop())
    cut = batch_of([curve_scene(40.0, 10.0, far=False)])
    assert full.map_mask is not None and cut.map_mask is not None
    assert int(full.map_mask.sum()) > int(cut.map_mask.sum())  # the far lane is in the full crop
    assert bool(full.agent_mask[0, 2]) and not bool(cut.agent_mask[0, 2])  # and the far agent
    _, agents = agent_inputs(full, SMALL.map_range_m)
    assert agents[0].tolist() == [True, True, False, False]
    a, b = net.predict(full), net.predict(cut)
    torch.testing.assert_close(a.trajs, b.trajs, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(a.probs, b.probs, atol=1e-6, rtol=1e-5)
    with_inf = model(replace(SMALL, map_range_m=float("inf")))
    assert not torch.allclose(with_inf.predict(full).trajs, with_inf.predict(cut).trajs, atol=1e-4)
    shifted = batch_of([curve_scene(40.0, 10.0, far=False)])
    assert shifted.map_polylines is not None
    shifted.map_polylines[..., 1] += 3.0
    assert not torch.allclose(net.predict(shifted).trajs, b.trajs, atol=1e-4)


@pytest.mark.parametrize("fusion", ["early", "late"])
def test_a_crop_without_lanes_is_predicted_from_the_agents(fusion: str) -> None:
    net = model(replace(SMALL, fusion=fusion))
    batch = batch_of([curve_scene(40.0, 10.0), curve_scene(30.0, 5.0)])
    assert batch.map_mask is not None and batch.map_points_valid is not None
    batch.map_mask[1] = False
    batch.map_points_valid[1] = False
    pred = net.predict(batch)
    assert bool(torch.isfinite(pred.trajs).all()) and bool(torch.isfinite(pred.probs).all())
    assert net.stats["windows without any map polyline"] == 1
    lone = net.predict(batch_of([curve_scene(40.0, 10.0)]))  # the other window is not disturbed
    torch.testing.assert_close(pred.trajs[:1], lone.trajs, atol=1e-5, rtol=1e-5)


def near_third_scene(name: str = "near") -> Scene:
    """``curve_scene`` with its third car parked 20 m to the side: inside the map range, but the
    last of the three by distance from the curving car (so a 2-slot window leaves it out)."""
    scene = curve_scene(40.0, 10.0, name=name)
    positions = np.array(scene.positions, copy=True)
    positions[2] = [0.0, -20.0]
    return replace(scene, positions=positions)


@pytest.mark.parametrize("fusion", ["early", "late"])
def test_a_window_is_predicted_alone_as_inside_any_batch(fusion: str) -> None:
    """A window's prediction does not depend on the other windows of its batch nor on how many
    padded agent slots the batch has (measured while looking for the demo / CLI gap: exact)."""
    net = model(replace(SMALL, fusion=fusion))
    scenes = [near_third_scene(), curve_scene(-30.0, 6.0, far=False, name="b"), curve_scene(60.0, 12.0)]
    crop = SMALL.crop()

    def sample(scene: Scene, slots: int) -> Sample:
        return make_sample(scene, Window(scene.name, NOW, 0), max_agents=slots, vector_map=crop)

    alone = net.predict(collate_samples([sample(scenes[0], 3)]))
    together = net.predict(collate_samples([sample(s, 8) for s in scenes]))  # 5 more padded slots
    torch.testing.assert_close(together.trajs[:1], alone.trajs, atol=1e-5, rtol=0)
    torch.testing.assert_close(together.probs[:1], alone.probs, atol=1e-5, rtol=0)


def test_a_checkpoint_is_evaluated_on_the_agent_slots_it_was_trained_with(
    make_checkpoint: Callable[..., Path],
) -> None:
    """``evaluate`` (so ``bevtraj evaluate --checkpoint``, which passes no ``max_agents``) cuts an
    HD-map checkpoint's windows with its ``data.max_agents``, as the demo and the training do, not
    with ``MAX_AGENTS``: the model attends to every agent in range, so a third agent 20 m away,
    which a 2-slot window leaves out, changes its predictions. (The demo's HD-map checkpoint,
    trained on 16 slots, scored minFDE1 16.26 through the demo and 14.74 through the CLI on 32.)"""
    from tests.eval.test_evaluate import MemorySource

    from bevtraj.eval.evaluate import evaluate
    from bevtraj.train.predictor import CheckpointPredictor

    small = ("hdmap.hidden_dim=16", "hdmap.ffn_dim=16", "hdmap.max_polylines=16")
    predictor = CheckpointPredictor(make_checkpoint("architecture=hdmap", "data.max_agents=2", *small))
    assert predictor.max_agents == 2
    source = MemorySource([near_third_scene()], keyframes_only=False)

    def score(**kw: int) -> dict[str, float]:
        return evaluate(predictor, source, "all", ("paper",), progress=False, **kw)["protocols"]["paper"]

    default, trained = score(), score(max_agents=2)
    assert default == trained
    assert score(max_agents=32) != trained  # the test can tell the two apart


def test_nan_points_are_ignored_and_counted() -> None:
    net = model()
    batch = batch_of([curve_scene(40.0, 10.0)])
    assert batch.map_polylines is not None and batch.map_points_valid is not None
    clean = batch_of([curve_scene(40.0, 10.0)])
    assert clean.map_points_valid is not None
    batch.map_polylines[0, 0, 5] = float("nan")
    batch.map_polylines[0, 1, 7, 0] = float("inf")
    clean.map_points_valid[0, 0, 5] = False
    clean.map_points_valid[0, 1, 7] = False
    pred = net.predict(batch)
    assert bool(torch.isfinite(pred.trajs).all())
    torch.testing.assert_close(pred.trajs, net.predict(clean).trajs)
    assert net.stats["map polylines with NaN/inf points (points ignored)"] == 2


def test_single_point_polylines_are_dropped_and_counted() -> None:
    net = model()
    batch = batch_of([curve_scene(40.0, 10.0)])
    masked = batch_of([curve_scene(40.0, 10.0)])
    assert batch.map_points_valid is not None and masked.map_mask is not None
    batch.map_points_valid[0, 2] = False
    batch.map_points_valid[0, 2, 4] = True  # one valid point left
    masked.map_mask[0, 2] = False
    _, _, mask, stats = map_points(batch, SMALL.map_range_m)
    assert not bool(mask[0, 2]) and stats.single_point == 1
    torch.testing.assert_close(net.predict(batch).trajs, net.predict(masked).trajs)
    assert net.stats["map polylines with fewer than 2 valid points dropped"] == 1


def test_a_batch_without_a_map_is_a_clear_error() -> None:
    scene = curve_scene(40.0, 10.0)
    batch = collate_samples([make_sample(scene, Window("s", NOW, 0), max_agents=4)])
    with pytest.raises(DataError, match="needs the vector map in the batch"):
        model().predict(batch)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"map_range_m": 0.0}, "map_range_m"),
        ({"map_range_m": float("nan")}, "map_range_m"),
        ({"max_polylines": 0}, "max_polylines"),
        ({"points_per_polyline": 1}, "points_per_polyline"),
        ({"num_heads": 5}, "num_heads"),
        ({"fusion": "middle"}, "fusion"),
        ({"dropout": 1.0}, "dropout"),
        ({"sigma_min": 0.0}, "sigma_min"),
    ],
)
def test_bad_config_is_rejected(kw: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        HDMapBaseline(HDMapConfig(**kw), num_modes=6)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="num_modes"):
        HDMapBaseline(HDMapConfig(), num_modes=0)


def test_packaged_config_and_the_map_range_key() -> None:
    from bevtraj.train.module import build_model

    demo, cfg = load_config("demo"), load_config("hdmap")
    assert cfg.architecture == "hdmap" and cfg.data.root == demo.data.root
    assert cfg.data.options == demo.data.options and cfg.optim.schedule_steps == cfg.train.max_steps
    assert cfg.hdmap.map_range_m == 50.0 and not cfg.uses_sensors
    assert cfg.vector_map == cfg.hdmap.crop() and cfg.vector_map.range_m == 50.0
    assert load_config("mlp").vector_map is None and demo.vector_map is None
    full = load_config("hdmap", ["hdmap.map_range_m=inf"])
    assert full.vector_map is not None and full.vector_map.range_m == float("inf")
    net = build_model(load_config("tiny", ["architecture=hdmap", "model.num_modes=4"]))
    assert isinstance(net, HDMapBaseline) and net.num_modes == 4
    with pytest.raises(ConfigError, match="map_range_m"):
        load_config("hdmap", ["hdmap.map_range_m=-5"])


def _real_overrides(root: Path, out: Path, architecture: str = "hdmap") -> list[str]:
    """``tiny`` (not the demo's sim options) on nuScenes-mini, a few windows, two steps."""
    return [
        f"architecture={architecture}",
        "data.source=scenarionet",
        f"data.root={root}",
        "data.options={stride: 8}",
        "data.train_split=mini_train",
        "data.val_split=mini_val",
        "data.max_train_samples=16",
        "data.max_val_samples=8",
        "data.batch_size=4",
        "train.max_steps=2",
        "optim.schedule_steps=2",
        "optim.warmup_steps=1",
        "train.val_every_n_steps=0",
        "train.progress_bar=false",
        f"train.out_dir={out}",
        "hdmap.hidden_dim=16",
        "hdmap.ffn_dim=16",
        "hdmap.max_polylines=16",
    ]


def test_the_data_path_cuts_crops_only_for_hdmap(scenarionet_root: Path, tmp_path: Path) -> None:
    from bevtraj.train.datamodule import build_datamodule

    hd = build_datamodule(load_config("tiny", _real_overrides(scenarionet_root, tmp_path))).dataset("val")[0]
    assert hd.map_polylines is not None and hd.map_polylines.shape == (16, 20, 2)
    assert hd.map_mask is not None and bool(hd.map_mask.any())
    plain_cfg = load_config("tiny", _real_overrides(scenarionet_root, tmp_path, "mlp"))
    plain = build_datamodule(plain_cfg).dataset("val")[0]
    assert plain.map_polylines is None and plain.map_mask is None


def test_train_and_evaluate_model_hdmap(
    scenarionet_root: Path,
    tmp_path: Path,
    make_checkpoint: Callable[..., Path],
    capsys: pytest.CaptureFixture[str],
) -> None:
    """``bevtraj train`` of ``architecture=hdmap`` writes a checkpoint that ``evaluate --model hdmap``
    scores; checkpoints of other architectures are refused, and so is ``--model mlp`` for it."""
    overrides = [*_real_overrides(scenarionet_root, tmp_path), "train.name=hd"]
    assert main(["train", "tiny", *overrides]) == 0
    ckpt = tmp_path / "hd" / "checkpoints" / "last.ckpt"
    assert ckpt.is_file()
    capsys.readouterr()
    base = ["evaluate", "--checkpoint", str(ckpt), "--source-option", "stride=8", "--no-progress"]
    assert main([*base, "--model", "hdmap", "--protocol", "paper", "--protocol", "nuscenes"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("model hdmap | scenarionet mini_val | ") and "minFDE10" in out and "minFDE_1" in out
    assert main([*base, "--model", "mlp"]) == 2
    assert "holds a 'hdmap' model, not 'mlp'" in capsys.readouterr().err
    mlp_ckpt = make_checkpoint("architecture=mlp")
    assert main(["evaluate", "--model", "hdmap", "--checkpoint", str(mlp_ckpt)]) == 2
    assert "holds a 'mlp' model, not 'hdmap'" in capsys.readouterr().err
    real = ["--source", "scenarionet", "--root", str(scenarionet_root), "--split", "mini_val"]
    assert main(["evaluate", "--model", "hdmap", *real]) == 2
    assert "--model hdmap needs --checkpoint" in capsys.readouterr().err
