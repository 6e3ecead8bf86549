"""Vector-map crops against a brute-force computation; the map is off by default."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from bevtraj.data.collate import collate_samples
from bevtraj.data.dataset import WindowDataset
from bevtraj.data.map_crop import VectorMapConfig, crop_vector_map
from bevtraj.data.schema import DataError, Scene, Window
from bevtraj.data.vector_map import MapType, SceneMap, build_scene_map
from bevtraj.data.windows import make_sample
from bevtraj.geometry import SE2, resample_uniform

T = 100
LANE = int(MapType.LANE)


def to_frame(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """World -> the frame of ``pose``, written out by hand."""
    x, y, theta = pose
    d = points - np.array([x, y])
    c, s = math.cos(theta), math.sin(theta)
    return np.stack((c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]), -1)


def random_map(rng: np.random.Generator, count: int = 30) -> SceneMap:
    lines = []
    for _ in range(count):
        start = rng.uniform(-120, 120, 2)
        steps = rng.normal(0, 1, (rng.integers(2, 12), 2)) * rng.uniform(2, 15)
        lines.append(np.concatenate((start[None], start + np.cumsum(steps, axis=0))))
    types = rng.integers(0, 6, count).tolist()
    return build_scene_map(lines, types, None, "random")


@pytest.mark.parametrize("seed", range(4))
def test_crop_matches_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = random_map(rng)
    ego = (float(rng.uniform(-20, 20)), float(rng.uniform(-20, 20)), float(rng.uniform(-np.pi, np.pi)))
    target = (ego[0] + 8.0, ego[1] - 3.0, float(rng.uniform(-np.pi, np.pi)))
    cfg = VectorMapConfig(range_m=40.0, max_polylines=1000, points_per_polyline=7, point_spacing_m=2.0)
    out = crop_vector_map(m, SE2(*ego), SE2(*target), cfg)

    # Brute force: every resampled point inside the ego square, in the target frame (crosswalk
    # outlines closed first).
    expected = []
    for line, kind in zip(m.polylines, m.types, strict=True):
        if kind == int(MapType.CROSSWALK):
            line = np.concatenate((line, line[:1]))
        dense = resample_uniform(line, 2.0)
        keep = (np.abs(to_frame(dense, ego)) <= 40.0).all(axis=1)
        expected += [(*p, kind) for p in to_frame(dense[keep], target)]
    valid = out["map_points_valid"]
    rows, cols = np.nonzero(valid)
    got = np.column_stack((out["map_polylines"][rows, cols], out["map_types"][rows]))
    want = np.array(expected).reshape(-1, 3)
    gap = np.linalg.norm(got[:, None, :2] - want[None, :, :2], axis=-1) + 1e9 * (
        got[:, None, 2] != want[None, :, 2]
    )
    assert gap.min(axis=1).max() < 1e-3 and gap.min(axis=0).max() < 1e-3  # the same point sets
    assert (out["map_mask"] == valid.any(axis=1)).all()
    assert not out["map_polylines"][~valid].any()
    # Nearest to the target first.
    dist = np.where(valid, np.linalg.norm(out["map_polylines"], axis=-1), np.inf).min(axis=1)
    k = int(out["map_mask"].sum())
    assert (np.diff(dist[:k]) >= -1e-5).all()
    assert (out["map_types"][k:] == int(MapType.OTHER)).all()


def test_pieces_chain_lanes_and_truncation_keeps_the_nearest() -> None:
    lane_a = np.stack((np.linspace(0, 30, 31), np.zeros(31)), 1)  # 30 m: pieces of 9 m at P = 10
    lane_b = np.stack((np.linspace(30, 60, 31), np.zeros(31)), 1)
    m = SceneMap((lane_a, lane_b), np.array([LANE, LANE]), ((1,), ()))
    cfg = VectorMapConfig(range_m=100.0, max_polylines=16, points_per_polyline=10, point_spacing_m=1.0)
    out = crop_vector_map(m, SE2(0, 0, 0), SE2(0, 0, 0), cfg)
    k = int(out["map_mask"].sum())
    assert k == 8  # 4 pieces per lane (30 m / 9 m)
    starts = out["map_polylines"][:k, 0, 0]
    assert starts.tolist() == [0, 9, 18, 27, 30, 39, 48, 57]  # nearest to the target (origin) first
    succ = out["map_successors"][:k, 0]
    assert succ.tolist() == [1, 2, 3, 4, 5, 6, 7, -1]  # lane a's last piece continues into lane b
    # A joint point is shared, so the lane stays continuous.
    assert np.allclose(out["map_polylines"][0, 9], out["map_polylines"][1, 0])
    few = crop_vector_map(m, SE2(0, 0, 0), SE2(0, 0, 0), VectorMapConfig(100.0, 3, 10, 1.0))
    assert few["map_polylines"][:, 0, 0].tolist() == [0, 9, 18]
    assert few["map_successors"][:, 0].tolist() == [1, 2, -1]  # successor cropped away: dropped


def test_a_crop_without_lanes_is_empty_and_masked() -> None:
    m = SceneMap((np.array([[500.0, 0.0], [510.0, 0.0]]),), np.array([LANE]), ((),))
    cfg = VectorMapConfig(max_polylines=5, points_per_polyline=4, max_successors=2)
    out = crop_vector_map(m, SE2(0, 0, 0), SE2(1, 2, 0.3), cfg)
    assert out["map_polylines"].shape == (5, 4, 2) and out["map_successors"].shape == (5, 2)
    assert not out["map_mask"].any() and not out["map_points_valid"].any()
    assert (out["map_successors"] == -1).all()
    empty = crop_vector_map(build_scene_map([], [], None, "x"), SE2(0, 0, 0), SE2(0, 0, 0), cfg)
    assert not empty["map_mask"].any()


def test_config_is_checked() -> None:
    with pytest.raises(DataError):
        VectorMapConfig(range_m=0)
    with pytest.raises(DataError):
        VectorMapConfig(points_per_polyline=1)
    with pytest.raises(DataError):
        VectorMapConfig(point_spacing_m=float("nan"))


def lane_scene(name: str = "lanes", with_map: bool = True) -> Scene:
    t = np.arange(T) * 0.1
    pos = np.stack((np.stack((5 + 8 * t, 0 * t), -1), np.stack((-10 + 8 * t, 0 * t), -1)))
    lane = np.stack((np.linspace(-50, 200, 251), np.zeros(251)), 1)
    return Scene(
        name=name,
        source="memory",
        timestamps=t,
        agent_ids=("car", "ego"),
        agent_types=np.zeros(2, dtype=np.int64),
        sizes=np.ones((2, 3)),
        positions=pos,
        headings=np.zeros((2, T)),
        valid=np.ones((2, T), bool),
        ego_index=1,
        keyframe=np.ones(T, bool),
        vector_map=SceneMap((lane,), np.array([LANE]), ((),)) if with_map else None,
    )


def test_make_sample_without_a_map_is_unchanged_and_with_one_adds_only_map_fields() -> None:
    scene = lane_scene()
    plain = make_sample(scene, Window("lanes", 30, 0))
    mapped = make_sample(scene, Window("lanes", 30, 0), vector_map=VectorMapConfig(max_polylines=8))
    assert plain.map_polylines is None and plain.map_mask is None and plain.map_successors is None
    for name, value in vars(plain).items():
        if not name.startswith("map_"):
            other = getattr(mapped, name)
            assert np.array_equal(value, other) if isinstance(value, np.ndarray) else value == other
    assert mapped.map_polylines is not None and mapped.map_polylines.shape == (8, 20, 2)
    # The lane is the target's x axis: y = 0 in the target frame, from -50 m ahead of the ego.
    pts = mapped.map_polylines[mapped.map_points_valid]
    assert np.allclose(pts[:, 1], 0.0) and pts[:, 0].min() == pytest.approx((14 - 50) - 29, abs=1e-4)
    batch = collate_samples([plain, plain])
    assert batch.map_polylines is None and batch.map_successors is None
    mapped_batch = collate_samples([mapped, mapped])
    assert mapped_batch.map_polylines is not None and mapped_batch.map_polylines.shape == (2, 8, 20, 2)
    assert (
        mapped_batch.map_successors is not None
        and mapped_batch.map_successors.dtype.is_floating_point is False
    )
    with pytest.raises(DataError, match="map_polylines"):
        collate_samples([plain, mapped])


def test_a_scene_without_a_map_is_refused_or_skipped() -> None:
    from tests.eval.test_evaluate import MemorySource

    bare = lane_scene("bare", with_map=False)
    with pytest.raises(DataError, match="vector map"):
        make_sample(bare, Window("bare", 30, 0), vector_map=VectorMapConfig())
    source = MemorySource([lane_scene("mapped"), bare], keyframes_only=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = WindowDataset(source, "all", sensors=False, vector_map=VectorMapConfig())
    assert any("skipped 1 of 2" in str(w.message) and "no vector map" in str(w.message) for w in caught)
    assert len(ds) > 0 and ds[0].map_mask is not None
    with pytest.raises(DataError, match="none of its 1 scenes"):
        WindowDataset(MemorySource([bare]), "all", sensors=False, vector_map=VectorMapConfig())
