"""The frozen-sensor BEV cache and ``BEVTrajModule(freeze_sensor=True)``: lookups, exact values, LRU
eviction, and a sensor encoder that stays fixed (no gradients, not optimised, always in eval mode)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from bevtraj.conventions import FUTURE_STEPS, NUM_AGENT_FEATURES, PAST_STEPS
from bevtraj.data.schema import Batch
from bevtraj.prediction import Prediction
from bevtraj.train.bev_cache import FrozenBEVCache
from bevtraj.train.module import BEVTrajModule
from bevtraj.train.schedule import OptimConfig

C, HW = 3, 4


def frame_batch(frames: list[tuple[str, int]]) -> Batch:
    """One target per (scene, time) frame; only the metadata matters to the cache."""
    b = len(frames)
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
        scenes=[s for s, _ in frames],
        time_indices=[t for _, t in frames],
        sample_ids=[f"{s}/{t}/x" for s, t in frames],
    )


def frame_map(scene: str, time: int) -> torch.Tensor:
    """The (C, HW, HW) map the stand-in encoder returns for a frame (a pure function of the key)."""
    base = float(sum(ord(ch) for ch in scene)) + 1000.0 * time
    return base + torch.arange(C * HW * HW, dtype=torch.float32).view(C, HW, HW) / 7.0


class CountingEncoder(nn.Module):
    """Stand-in sensor encoder: counts calls and the samples it encoded; has a BatchNorm and a weight."""

    out_channels = C

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0
        self.encoded = 0
        self.norm = nn.BatchNorm2d(C)
        self.scale = nn.Parameter(torch.ones(()))

    def forward(self, batch: Batch) -> torch.Tensor:
        self.calls += 1
        self.encoded += batch.batch_size
        maps = torch.stack([frame_map(s, t) for s, t in zip(batch.scenes, batch.time_indices, strict=True)])
        return maps * self.scale


# ---------- FrozenBEVCache ----------


def test_repeated_frames_are_served_from_the_cache() -> None:
    cache, enc = FrozenBEVCache(8), CountingEncoder()
    frames = [("a", 1), ("b", 2), ("c", 3)]
    first = cache.bev(enc, frame_batch(frames))
    assert enc.calls == 1 and (cache.misses, cache.hits, len(cache)) == (3, 0, 3)
    want = torch.stack([frame_map(*f) for f in frames])
    assert torch.equal(first, want)
    again = cache.bev(enc, frame_batch(frames))
    assert enc.calls == 1 and (cache.misses, cache.hits) == (3, 3)
    assert torch.equal(again, want)
    # Another order and a subset: still lookups, values follow the batch order.
    shuffled = [("c", 3), ("a", 1), ("c", 3)]
    got = cache.bev(enc, frame_batch(shuffled))
    assert enc.calls == 1 and cache.hits == 6
    assert torch.equal(got, torch.stack([frame_map(*f) for f in shuffled]))
    assert not got.requires_grad


def test_new_frames_call_the_encoder_and_values_are_exact() -> None:
    cache, enc = FrozenBEVCache(8), CountingEncoder()
    cache.bev(enc, frame_batch([("a", 1)]))
    mixed = [("a", 1), ("a", 2)]  # same scene, other time: another frame
    got = cache.bev(enc, frame_batch(mixed))
    assert enc.calls == 2 and len(cache) == 2 and cache.misses == 2
    assert torch.equal(got, torch.stack([frame_map(*f) for f in mixed]))
    # Both frames are now cached and equal to what the encoder computes.
    hit = cache.bev(enc, frame_batch([("a", 2), ("a", 1)]))
    assert enc.calls == 2
    assert torch.equal(hit, enc(frame_batch([("a", 2), ("a", 1)])))


def test_least_recently_used_frame_is_evicted() -> None:
    cache, enc = FrozenBEVCache(2), CountingEncoder()
    cache.bev(enc, frame_batch([("a", 0)]))
    cache.bev(enc, frame_batch([("b", 0)]))
    cache.bev(enc, frame_batch([("a", 0)]))  # a is now the most recently used
    assert enc.calls == 2
    cache.bev(enc, frame_batch([("c", 0)]))  # evicts b, not a
    assert len(cache) == 2 and enc.calls == 3
    cache.bev(enc, frame_batch([("a", 0)]))
    assert enc.calls == 3  # a still cached
    cache.bev(enc, frame_batch([("b", 0)]))
    assert enc.calls == 4  # b was evicted (and now evicts c)
    got = cache.bev(enc, frame_batch([("a", 0), ("b", 0)]))
    assert enc.calls == 4 and torch.equal(got, torch.stack([frame_map("a", 0), frame_map("b", 0)]))
    cache.bev(enc, frame_batch([("c", 0)]))
    assert enc.calls == 5 and len(cache) == 2


def test_a_mixed_batch_encodes_only_its_new_frames_and_stores_copies() -> None:
    cache, enc = FrozenBEVCache(2), CountingEncoder()
    cache.bev(enc, frame_batch([("a", 0)]))
    cache.bev(enc, frame_batch([("b", 0)]))
    out = cache.bev(enc, frame_batch([("a", 0), ("c", 0)]))  # a hit and a miss in one batch
    assert (cache.hits, cache.misses) == (1, 3)
    assert enc.encoded == 3  # a, b, then c alone
    assert torch.equal(out, torch.stack([frame_map("a", 0), frame_map("c", 0)]))
    calls = enc.calls
    cache.bev(enc, frame_batch([("a", 0)]))  # a was used last: b, not a, was evicted
    assert enc.calls == calls
    out.add_(1e6)  # the caller's tensor is not the cache's storage
    assert torch.equal(cache.bev(enc, frame_batch([("c", 0)])), frame_map("c", 0)[None])


def test_windows_of_one_frame_encode_it_once() -> None:
    cache, enc = FrozenBEVCache(8), CountingEncoder()
    windows = [("a", 0), ("b", 5), ("a", 0), ("a", 0), ("b", 5), ("c", 1)]  # 3 frames, 6 targets
    got = cache.bev(enc, frame_batch(windows))
    assert (enc.calls, enc.encoded) == (1, 3) and (cache.misses, cache.hits, len(cache)) == (6, 0, 3)
    assert torch.equal(got, torch.stack([frame_map(*w) for w in windows]))
    mixed = [("c", 1), ("d", 2), ("d", 2), ("a", 0)]
    got = cache.bev(enc, frame_batch(mixed))
    assert (enc.calls, enc.encoded) == (2, 4) and (cache.misses, cache.hits) == (8, 2)
    assert torch.equal(got, torch.stack([frame_map(*w) for w in mixed]))


def test_capacity_one_keeps_the_last_frame() -> None:
    cache, enc = FrozenBEVCache(1), CountingEncoder()
    cache.bev(enc, frame_batch([("a", 0), ("b", 0)]))
    assert len(cache) == 1
    cache.bev(enc, frame_batch([("b", 0)]))
    assert enc.calls == 1
    cache.bev(enc, frame_batch([("a", 0)]))
    assert enc.calls == 2


@pytest.mark.parametrize("capacity", [0, -3])
def test_capacity_below_one_raises(capacity: int) -> None:
    with pytest.raises(ValueError, match="capacity"):
        FrozenBEVCache(capacity)


def test_batch_without_frame_metadata_raises() -> None:
    batch = frame_batch([("a", 0), ("b", 1)])
    batch.scenes, batch.time_indices = [], []
    with pytest.raises(ValueError, match="scene"):
        FrozenBEVCache(4).bev(CountingEncoder(), batch)


# ---------- BEVTrajModule(freeze_sensor=True) ----------


class SensorModel(nn.Module):
    """A model with a sensor encoder: the BEV mean feeds a linear head (so the BEV gets a gradient)."""

    def __init__(self) -> None:
        super().__init__()
        self.sensor_encoder = CountingEncoder()
        self.head = nn.Linear(C, 2)
        self.seen_bev: list[torch.Tensor] = []

    def forward(self, batch: Batch, bev: torch.Tensor | None = None) -> Prediction:
        if bev is None:
            bev = self.sensor_encoder.norm(self.sensor_encoder(batch))
        self.seen_bev.append(bev)
        xy = self.head(bev.mean(dim=(2, 3)))  # (B, 2)
        b = xy.shape[0]
        mu = xy[:, None, None, :].expand(b, 1, FUTURE_STEPS, 2)
        trajs = torch.cat((mu, torch.ones_like(mu), torch.zeros_like(mu[..., :1])), -1)
        return Prediction(trajs, torch.ones(b, 1), None)

    def loss(self, pred: Prediction, batch: Batch) -> dict[str, torch.Tensor]:
        total = pred.trajs[..., :2].pow(2).mean()
        return {"total": total}


def test_freeze_sensor_fixes_the_encoder() -> None:
    model = SensorModel()
    module = BEVTrajModule(model, OptimConfig(), freeze_sensor=True, sensor_cache_frames=4)
    enc = model.sensor_encoder
    assert all(not p.requires_grad for p in enc.parameters())
    assert all(p.requires_grad for p in model.head.parameters())
    module.train()
    assert module.training and model.head.training and model.training
    assert not enc.training and not enc.norm.training
    module.train(True)
    assert not enc.training
    module.eval()
    assert not enc.training
    opt = module.configure_optimizers()
    optimised = {id(p) for group in opt.param_groups for p in group["params"]}
    assert optimised == {id(p) for p in model.head.parameters()}
    assert not optimised & {id(p) for p in enc.parameters()}
    assert module.bev_cache is not None and module.bev_cache.capacity == 4


def test_frozen_module_serves_the_bev_from_the_cache() -> None:
    model = SensorModel()
    module = BEVTrajModule(model, OptimConfig(), freeze_sensor=True).train()
    enc = model.sensor_encoder
    batch = frame_batch([("s", 0), ("s", 1)])
    loss = model.loss(module(batch), batch)["total"]
    loss.backward()
    assert enc.calls == 1 and enc.scale.grad is None and model.head.weight.grad is not None
    module(batch)
    assert enc.calls == 1
    assert module.bev_cache is not None and module.bev_cache.hits == 2
    want = torch.stack([frame_map("s", 0), frame_map("s", 1)])
    assert torch.equal(model.seen_bev[0], want) and torch.equal(model.seen_bev[1], want)


def test_unfrozen_module_trains_the_encoder() -> None:
    model = SensorModel()
    module = BEVTrajModule(model, OptimConfig())
    assert module.bev_cache is None
    module.train()
    assert model.sensor_encoder.training
    opt = module.configure_optimizers()
    optimised = {id(p) for group in opt.param_groups for p in group["params"]}
    assert optimised == {id(p) for p in model.parameters()}
    batch = frame_batch([("s", 0)])
    module(batch)
    module(batch)
    assert model.sensor_encoder.calls == 2


def test_freeze_sensor_without_sensor_encoder_raises() -> None:
    class NoSensor(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.head = nn.Linear(2, 2)

        def loss(self, pred: Prediction, batch: Batch) -> dict[str, torch.Tensor]:
            return {"total": torch.zeros(())}

    with pytest.raises(ValueError, match="sensor_encoder"):
        BEVTrajModule(NoSensor(), OptimConfig(), freeze_sensor=True)
    none = NoSensor()
    none.sensor_encoder = None  # type: ignore[assignment]
    with pytest.raises(ValueError, match="sensor_encoder"):
        BEVTrajModule(none, OptimConfig(), freeze_sensor=True)
    BEVTrajModule(NoSensor(), OptimConfig())  # fine without freezing
