"""The target-centred BEV patch (model.encoder.target_patch): points, sampling, sharing, zero start."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from test_scene_encoder import D, cfg, make_batch

from bevtraj.geometry import BEVGrid
from bevtraj.model.scene_encoder.encoder import SceneContextEncoder
from bevtraj.model.scene_encoder.target_patch import TargetPatch, patch_points

GRID = BEVGrid(range_m=20.0, size=8)


def test_patch_points_are_the_cell_centres_ahead_of_the_target() -> None:
    pts = patch_points(4, 8.0).numpy()
    # Side 16 m in 4 cells of 4 m: x centres -2, 2, 6, 10 (from -R/2 to 3R/2), y centres -6 .. 6.
    assert pts.shape == (16, 2)
    np.testing.assert_allclose(pts[:4], [[-2, -6], [-2, -2], [-2, 2], [-2, 6]])
    np.testing.assert_allclose(pts[::4, 0], [-2, 2, 6, 10])


def test_samples_match_grid_sample_at_the_hand_transformed_points() -> None:
    patch = TargetPatch(D, 3, GRID, cells=4, half_m=8.0)
    bev = torch.randn(2, 3, 8, 8, generator=torch.Generator().manual_seed(1))
    pose = torch.tensor([[3.0, -2.0, 0.7], [-5.0, 1.0, -2.5]])
    got = patch.sample(bev, pose)  # (B, C, 4, 4)
    local = patch_points(4, 8.0).numpy().astype(np.float64)
    for b in range(2):
        x, y, th = pose[b].tolist()
        ego = local @ np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]]) + [x, y]
        # DESIGN.md's grid: rows run along -x (forward is up), columns along -y, over [-R, R].
        uv = torch.tensor(-ego[:, ::-1] / GRID.range_m, dtype=torch.float32).view(1, 1, -1, 2)
        want = F.grid_sample(bev[b : b + 1], uv, mode="bilinear", padding_mode="zeros", align_corners=False)
        torch.testing.assert_close(got[b], want.view(3, 4, 4), atol=1e-5, rtol=1e-5)


def test_windows_of_one_frame_read_the_shared_map_as_their_own_copy() -> None:
    patch = TargetPatch(D, 3, GRID, cells=4, half_m=8.0)
    maps = torch.randn(2, 3, 8, 8)
    frames = torch.tensor([1, 0, 1])
    pose = torch.tensor([[3.0, -2.0, 0.7], [-5.0, 1.0, -2.5], [0.0, 4.0, 1.0]])
    torch.testing.assert_close(patch.sample(maps, pose, frames), patch.sample(maps[frames], pose))


def test_the_patch_starts_at_zero_changes_only_the_target_and_learns() -> None:
    torch.manual_seed(0)
    with_patch = SceneContextEncoder(cfg(target_patch=4, target_patch_m=8.0)).eval()
    plain = SceneContextEncoder(cfg()).eval()
    missing = plain.load_state_dict(with_patch.state_dict(), strict=False)
    assert all(key.startswith("target_patch.") for key in missing.unexpected_keys)
    batch, bev = make_batch(), torch.randn(2, D, 8, 8)
    torch.testing.assert_close(with_patch(batch, bev).agent_features, plain(batch, bev).agent_features)
    out = with_patch(batch, bev)
    out.agent_features[:, 0].sum().backward()
    assert with_patch.target_patch is not None
    last = with_patch.target_patch.net[-1]
    assert isinstance(last, torch.nn.Linear) and last.weight.grad is not None
    assert last.weight.grad.abs().sum() > 0


def test_bad_patch_sizes_are_refused() -> None:
    with pytest.raises(ValueError, match="multiple of 4"):
        TargetPatch(D, 3, GRID, cells=6, half_m=8.0)
    with pytest.raises(ValueError, match="target_patch_m"):
        TargetPatch(D, 3, GRID, cells=4, half_m=0.0)
