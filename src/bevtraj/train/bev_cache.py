"""The BEV of a frozen sensor encoder, computed once per sensor frame (``train.freeze_sensor``).

With the pre-trained sensor encoder kept fixed (eval mode: no augmentation, BatchNorm statistics
frozen, no gradients), its output is a pure function of the sensor frame, and every target of a
frame shares it. Caching it per (scene, time) turns the most expensive part of a training step into a
dictionary lookup after the first pass over the frames; the values are exactly what the encoder
would compute again.
"""

from __future__ import annotations

import torch
from torch import nn

from bevtraj.data.dataset import FrameKey
from bevtraj.data.schema import Batch
from bevtraj.lru import LRUCache


class FrozenBEVCache:
    """Per-frame BEV maps of a frozen encoder, least recently used first out.

    Args:
        capacity: Frames kept (a frame of the tiny preset is 0.5 MB, of the paper preset 32 MB).
    """

    def __init__(self, capacity: int) -> None:
        self._maps: LRUCache[FrameKey, torch.Tensor] = LRUCache(capacity, name="FrozenBEVCache: capacity")
        self.hits = 0
        self.misses = 0
        self.sealed = False  # every frame was encoded beforehand: a miss is an error, not an encoding

    def __contains__(self, key: FrameKey) -> bool:
        """Whether the frame's map is kept (does not change the order)."""
        return key in self._maps

    @property
    def capacity(self) -> int:
        """Frames kept."""
        return self._maps.capacity

    def __len__(self) -> int:
        return len(self._maps)

    @torch.no_grad()
    def bev(self, encoder: nn.Module, batch: Batch) -> torch.Tensor:
        """(B, C, H, W) BEV of the batch's windows: cached frames looked up, each missing frame encoded once.

        Windows of one frame share its map, so the encoder sees every missing frame once (a batch
        grouped by frame holds a few frames for many targets); hits and misses count windows.
        """
        keys = [(s, int(t)) for s, t in zip(batch.scenes, batch.time_indices, strict=True)]
        if len(keys) != batch.batch_size:
            raise ValueError("FrozenBEVCache: the batch has no scene / time metadata for every sample")
        maps: dict[FrameKey, torch.Tensor] = {}
        missing: list[FrameKey] = []
        for key in dict.fromkeys(keys):  # distinct frames in batch order; a hit is now the most recent
            cached = self._maps.get(key)
            if cached is None:
                missing.append(key)
            else:
                maps[key] = cached
        self.misses += sum(key not in maps for key in keys)
        self.hits += sum(key in maps for key in keys)
        if missing and self.sealed:
            raise ValueError(
                f"FrozenBEVCache: frame {missing[0]} was not encoded before training, and the batches "
                "carry no sensor inputs to encode it now"
            )
        if missing:
            rows = torch.tensor([keys.index(key) for key in missing], dtype=torch.long)
            fresh = encoder(batch.select(rows))
            for key, frame in zip(missing, fresh, strict=True):
                maps[key] = frame
                self._maps.put(key, frame.detach().clone())  # a copy: not a view of the whole batch
        return torch.stack([maps[key] for key in keys])
