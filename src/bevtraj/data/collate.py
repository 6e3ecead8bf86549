"""The one collate function of every source: a list of :class:`Sample` -> a :class:`Batch`."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import fields
from typing import Any

import numpy as np
import torch

from bevtraj.conventions import AgentType
from bevtraj.data.schema import Batch, DataError, Sample
from bevtraj.typing import NDArray

# Optional per-sample arrays that are stacked as they are (all samples or none).
_OPTIONAL_STACKED = (
    "images",
    "intrinsics",
    "cam_to_ego",
    "camera_valid",
    "bev_labels",
    "map_polylines",
    "map_points_valid",
    "map_types",
    "map_mask",
    "map_successors",
)
_OPTIONAL_DTYPES: dict[str, torch.dtype] = {
    "images": torch.uint8,
    "intrinsics": torch.float32,
    "cam_to_ego": torch.float32,
    "camera_valid": torch.bool,
    "bev_labels": torch.uint8,
    "map_polylines": torch.float32,
    "map_points_valid": torch.bool,
    "map_types": torch.int64,
    "map_mask": torch.bool,
    "map_successors": torch.int64,
}


def collate_samples(samples: Sequence[Sample]) -> Batch:
    """Stack samples into a batch.

    Agent slots are padded to the largest N of the batch (padding masked, type OTHER); LiDAR is
    zero-padded to the largest P with ``lidar_mask``; images, calibration, camera validity, BEV
    labels and the vector-map crop (``map_*``, fixed sizes) are stacked when every sample has them
    and are None when no sample has them.

    Args:
        samples: B >= 1 samples.

    Returns:
        The batch (shapes in :class:`Batch`).

    Raises:
        DataError: On an empty list, or when only some samples carry an optional input, or the
            optional inputs have different shapes.
    """
    if len(samples) == 0:
        raise DataError("collate_samples: got an empty list of samples")
    n = max(len(s.agent_ids) for s in samples)

    def agents(name: str, fill: float | int | bool = 0) -> torch.Tensor:
        return torch.from_numpy(np.stack([_pad_slots(getattr(s, name), n, fill) for s in samples]))

    lidar, lidar_mask = _collate_lidar(samples)
    optional = {name: _collate_optional(samples, name) for name in _OPTIONAL_STACKED}
    return Batch(
        agents_past=agents("agents_past").float(),
        agents_past_valid=agents("agents_past_valid", False).bool(),
        agents_future=agents("agents_future").float(),
        agents_future_valid=agents("agents_future_valid", False).bool(),
        agent_mask=agents("agent_mask", False).bool(),
        agent_types=agents("agent_types", int(AgentType.OTHER)).long(),
        ego_slot=torch.tensor([s.ego_slot for s in samples], dtype=torch.int64),
        future_keyframe=torch.from_numpy(np.stack([np.asarray(s.future_keyframe, bool) for s in samples])),
        target_to_ego=torch.from_numpy(np.stack([s.target_to_ego for s in samples]).astype(np.float32)),
        target_world=torch.from_numpy(np.stack([s.target_world for s in samples]).astype(np.float64)),
        lidar=lidar,
        lidar_mask=lidar_mask,
        **optional,
        sample_ids=[s.sample_id for s in samples],
        scenes=[s.scene for s in samples],
        target_ids=[s.target_id for s in samples],
        time_indices=[int(s.time_index) for s in samples],
        tags=[frozenset(s.tags) for s in samples],
    )


def split_batch(batch: Batch, size: int) -> Iterator[Batch]:
    """Consecutive sub-batches of at most ``size`` samples (tensors sliced along B, metadata too).

    Args:
        batch: A batch of B samples.
        size: Samples per sub-batch (>= 1).

    Yields:
        ceil(B / size) batches, in order; a batch of at most ``size`` samples is yielded as it is.
    """
    if size < 1:
        raise ValueError(f"split_batch: size must be >= 1, got {size}")
    b = batch.batch_size
    if b <= size:
        yield batch
        return
    for start in range(0, b, size):
        rows = slice(start, min(start + size, b))
        parts: dict[str, Any] = {}
        for f in fields(batch):
            value = getattr(batch, f.name)
            parts[f.name] = value[rows] if isinstance(value, torch.Tensor | list) else value
        yield Batch(**parts)


def _pad_slots(array: NDArray, n: int, fill: float | int | bool) -> NDArray:
    """Pad axis 0 (agent slots) of ``array`` to ``n`` with ``fill``."""
    array = np.asarray(array)
    if array.shape[0] == n:
        return array
    pad = np.full((n - array.shape[0], *array.shape[1:]), fill, dtype=array.dtype)
    return np.concatenate((array, pad), axis=0)


def _presence(samples: Sequence[Sample], name: str) -> bool:
    """True when every sample has ``name``, False when none has; DataError when only some do."""
    have = [getattr(s, name) is not None for s in samples]
    if all(have):
        return True
    if any(have):
        with_it = [s.sample_id for s, h in zip(samples, have, strict=True) if h][:2]
        without = [s.sample_id for s, h in zip(samples, have, strict=True) if not h][:2]
        raise DataError(
            f"collate_samples: {name} present in some samples (e.g. {with_it}) but not in others "
            f"(e.g. {without}); a batch must be uniform"
        )
    return False


def _collate_lidar(samples: Sequence[Sample]) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    if not _presence(samples, "lidar"):
        return None, None
    clouds = [np.asarray(s.lidar, dtype=np.float32) for s in samples]
    for s, cloud in zip(samples, clouds, strict=True):
        if cloud.ndim != 2 or cloud.shape[1] != 5:
            raise DataError(
                f"collate_samples: sample {s.sample_id} lidar has shape {cloud.shape}, not (P, 5)"
            )
    p = max(1, max(len(c) for c in clouds))
    lidar = np.zeros((len(clouds), p, 5), dtype=np.float32)
    mask = np.zeros((len(clouds), p), dtype=bool)
    for i, cloud in enumerate(clouds):
        lidar[i, : len(cloud)] = cloud
        mask[i, : len(cloud)] = True
    return torch.from_numpy(lidar), torch.from_numpy(mask)


def _collate_optional(samples: Sequence[Sample], name: str) -> torch.Tensor | None:
    if not _presence(samples, name):
        return None
    arrays = [np.asarray(getattr(s, name)) for s in samples]
    shapes = {a.shape for a in arrays}
    if len(shapes) != 1:
        raise DataError(f"collate_samples: {name} shapes differ across the batch: {sorted(shapes)}")
    return torch.from_numpy(np.stack(arrays)).to(_OPTIONAL_DTYPES[name])
