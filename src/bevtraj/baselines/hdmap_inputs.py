"""Tokens of the HD-map baseline (:mod:`bevtraj.baselines.hdmap`): agent histories and map polylines.

Everything stays in the target frame, in units of :data:`bevtraj.model.scaling.MOTION_SCALE_M`. The
map range (``HDMapConfig.map_range_m``, the square ``|x|, |y| <= range`` of the ego frame at "now",
the paper's fair HD-map setting) is enforced here as well as by the crop, so a batch cut with a
wider crop is read exactly as if it had been cut at the model's range:

* an agent other than the target whose last valid past position lies outside the range is masked
  out (the target is always kept: it is the one being predicted);
* a map point outside the range is invalid.

Bad map input is repaired and counted (:class:`MapInputStats`): points with NaN / inf coordinates
are invalid; a polyline piece left with no two consecutive valid points (a single point) has no
segment and is dropped; a window whose crop holds no usable polyline is predicted from the agents
alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from bevtraj.conventions import AgentFeature
from bevtraj.data.schema import Batch, DataError
from bevtraj.model.scaling import MOTION_SCALE_M, agent_feature_scale

POINT_FEATURES = 5
"""Per map point: x, y (scaled), unit direction of its segment dx, dy, validity."""


@dataclass(frozen=True)
class MapInputStats:
    """What :func:`map_points` repaired in one batch (counts of polyline slots and windows).

    Attributes:
        nonfinite: Polylines that held NaN / inf points (those points ignored).
        single_point: Polylines dropped for having no two consecutive valid points.
        out_of_range: Polylines dropped because every point lies beyond the map range.
        empty_windows: Windows left without any usable polyline.
    """

    nonfinite: int
    single_point: int
    out_of_range: int
    empty_windows: int

    def as_counts(self) -> dict[str, int]:
        """Non-zero counts under the names ``evaluate`` prints (``predictor: ...``)."""
        named = {
            "map polylines with NaN/inf points (points ignored)": self.nonfinite,
            "map polylines with fewer than 2 valid points dropped": self.single_point,
            "map polylines beyond the map range dropped": self.out_of_range,
            "windows without any map polyline": self.empty_windows,
        }
        return {k: v for k, v in named.items() if v}


def to_ego(points: torch.Tensor, target_to_ego: torch.Tensor) -> torch.Tensor:
    """Target-frame points (B, ..., 2) -> the ego frame at "now" (``target_to_ego`` (B, 3) x, y, yaw)."""
    pose = target_to_ego.to(points.dtype)
    c, s = pose[:, 2].cos(), pose[:, 2].sin()
    shape = (-1,) + (1,) * (points.dim() - 2)
    x, y = points[..., 0], points[..., 1]
    ex = c.view(shape) * x - s.view(shape) * y + pose[:, 0].view(shape)
    ey = s.view(shape) * x + c.view(shape) * y + pose[:, 1].view(shape)
    return torch.stack((ex, ey), dim=-1)


def in_range(points_ego: torch.Tensor, range_m: float) -> torch.Tensor:
    """(..., 2) ego-frame points -> (...) bool, inside the square ``|x|, |y| <= range_m`` (inf: all)."""
    if range_m == float("inf"):
        return torch.ones(points_ego.shape[:-1], dtype=torch.bool, device=points_ego.device)
    return (points_ego.abs() <= range_m).all(dim=-1)


def agent_inputs(batch: Batch, range_m: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-agent flattened histories and the agents the model may attend to.

    Args:
        batch: The batch (target in slot 0).
        range_m: Map range; other agents beyond it (last valid past position, ego frame) are masked.

    Returns:
        ``features`` (B, N, PAST_STEPS * (F + 1)): every ``AgentFeature`` column scaled to order one
        (:func:`~bevtraj.model.scaling.agent_feature_scale`) and a validity flag per step, zeros at
        invalid steps; ``mask`` (B, N) bool (slot 0 always True).
    """
    past = batch.agents_past
    valid = batch.agents_past_valid & batch.agent_mask[..., None]
    scale = agent_feature_scale(past.shape[-1]).to(past)
    v = valid[..., None].to(past.dtype)
    clean = torch.where(valid[..., None], past * scale, torch.zeros_like(past))
    features = torch.cat((clean, v), dim=-1).flatten(2)
    steps = torch.arange(past.shape[2], device=past.device).expand_as(valid)
    last = torch.where(valid, steps, torch.full_like(steps, -1)).max(dim=2).values  # (B, N)
    cols = [int(AgentFeature.X), int(AgentFeature.Y)]
    xy = past[..., cols].gather(2, last.clamp(min=0)[..., None, None].expand(-1, -1, 1, 2)).squeeze(2)
    xy = torch.where((last >= 0)[..., None], xy, torch.zeros_like(xy))
    mask = (last >= 0) & in_range(to_ego(xy, batch.target_to_ego), range_m)
    mask[:, 0] = True
    return features, mask


def map_points(
    batch: Batch, range_m: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, MapInputStats]:
    """Point features of every map polyline slot, with the repairs of the module docstring.

    A point is usable when it is valid, finite and inside the range; a segment when both its ends
    are usable; a polyline slot when it has a usable segment. Features of unusable points are zeros.

    Args:
        batch: The batch with its ``map_*`` crop.
        range_m: Map range (ego frame); points beyond it are invalid.

    Returns:
        ``points`` (B, M, P, POINT_FEATURES): x, y in units of ``MOTION_SCALE_M``, the unit direction
        of the point's segment (the segment it starts, else the one it ends), 1 for a point on a
        usable segment; ``types`` (B, M) int64; ``mask`` (B, M) bool; the :class:`MapInputStats`.

    Raises:
        DataError: The batch carries no vector map.
    """
    if batch.map_polylines is None or batch.map_points_valid is None or batch.map_types is None:
        raise DataError(
            "architecture hdmap needs the vector map in the batch (Batch.map_*): build the windows "
            "with WindowDataset(..., vector_map=cfg.vector_map) or make_sample(vector_map=...)"
        )
    points = batch.map_polylines
    slot = batch.map_points_valid.clone()
    if batch.map_mask is not None:
        slot &= batch.map_mask[..., None]
    finite = torch.isfinite(points).all(dim=-1)
    nonfinite = (slot & ~finite).any(dim=-1)
    pts = torch.where(finite[..., None], points, torch.zeros_like(points))
    ok = slot & finite & in_range(to_ego(pts, batch.target_to_ego), range_m)
    seg_ok = ok[..., 1:] & ok[..., :-1]  # (B, M, P - 1)
    delta = pts[..., 1:, :] - pts[..., :-1, :]
    direction = torch.where(seg_ok[..., None], delta / delta.norm(dim=-1, keepdim=True).clamp(min=1e-6), 0.0)
    zero_seg = torch.zeros_like(seg_ok[..., :1])
    starts = torch.cat((seg_ok, zero_seg), dim=-1)  # the point starts a usable segment
    ends = torch.cat((zero_seg, seg_ok), dim=-1)  # the point ends one
    pad = torch.zeros_like(direction[..., :1, :])
    heading = torch.where(
        starts[..., None], torch.cat((direction, pad), dim=-2), torch.cat((pad, direction), dim=-2)
    )
    on = starts | ends
    xy = torch.where(on[..., None], pts / MOTION_SCALE_M, torch.zeros_like(pts))
    features = torch.cat((xy, heading, on[..., None].to(pts.dtype)), dim=-1)
    mask = seg_ok.any(dim=-1)
    had = (slot & finite).any(dim=-1)
    had_inside = ok.any(dim=-1)
    stats = MapInputStats(
        nonfinite=int(nonfinite.sum()),
        single_point=int((had_inside & ~mask).sum()),
        out_of_range=int((had & ~had_inside).sum()),
        empty_windows=int((~mask.any(dim=1)).sum()),
    )
    return features, batch.map_types, mask, stats


__all__ = ["POINT_FEATURES", "MapInputStats", "agent_inputs", "in_range", "map_points", "to_ego"]
