from __future__ import annotations

import torch

from bevtraj.train.datamodule import BEVTrajDataModule, ResumableDataLoader, ResumableSampler, subsample

from .standin import ToyDataset


def test_sampler_deterministic_per_epoch_and_sharded() -> None:
    ds = ToyDataset(10)
    a = ResumableSampler(ds, seed=3)
    a.set_epoch(2)
    b = ResumableSampler(ds, seed=3)
    b.set_epoch(2)
    assert list(a) == list(b) == torch.randperm(10, generator=torch.Generator().manual_seed(5)).tolist()
    b.set_epoch(3)
    assert list(a) != list(b)
    r0, r1 = ResumableSampler(ds, 2, 0, seed=3), ResumableSampler(ds, 2, 1, seed=3)
    assert sorted(list(r0) + list(r1)) == list(range(10)) and len(list(r0)) == 5


def test_skip_resumes_mid_epoch() -> None:
    ds = ToyDataset(10)
    s = ResumableSampler(ds, seed=1)
    full = list(s)
    s.skip_next(4)
    assert list(s) == full[4:]
    assert list(s) == full  # the skip applies once


def test_loader_state_round_trip() -> None:
    dm = BEVTrajDataModule(datasets={"train": ToyDataset(10), "val": ToyDataset(2)}, batch_size=3, seed=2)
    loader = dm.train_dataloader()
    assert isinstance(loader, ResumableDataLoader)
    full = [b.sample_ids for b in loader]
    again = dm.train_dataloader()
    again.load_state_dict({"epoch": 0, "batches": 2})
    assert [b.sample_ids for b in again] == full[2:]


def test_subsample_even_spread() -> None:
    ds = ToyDataset(100)
    sub = subsample(ds, 5)
    assert len(sub) == 5 and list(sub.indices) == [0, 25, 50, 74, 99]  # type: ignore[attr-defined]
    assert subsample(ds, None) is ds


def test_frame_grouped_sampler_keeps_frames_together_and_shards_them() -> None:
    from bevtraj.train.datamodule import FrameGroupedSampler

    groups = [0, 0, 1, 2, 2, 2, 1, 3, 4, 4]  # frame of each window (1 is not contiguous)
    data = list(range(len(groups)))
    one = FrameGroupedSampler(data, groups, seed=7)  # type: ignore[arg-type]
    one.set_epoch(3)
    order = list(one)
    assert sorted(order) == data
    frames = [groups[i] for i in order]
    runs = [f for k, f in enumerate(frames) if k == 0 or frames[k - 1] != f]
    assert len(runs) == len(set(groups))  # every frame appears as one run
    one.set_epoch(3)
    assert list(one) == order  # a pure function of (seed, epoch)
    one.set_epoch(4)
    assert list(one) != order or len(set(groups)) == 1
    shards = []
    for rank in range(3):
        s = FrameGroupedSampler(data, groups, num_replicas=3, rank=rank, seed=7)  # type: ignore[arg-type]
        s.set_epoch(3)
        shards.append(list(s))
    assert {len(x) for x in shards} == {4}  # padded to equal shares
    assert [i for shard in shards for i in shard][: len(data)] == order  # contiguous blocks
    s0 = FrameGroupedSampler(data, groups, seed=7)  # type: ignore[arg-type]
    s0.set_epoch(3)
    s0.skip_next(4)
    assert list(s0) == order[4:]


def test_frame_groups_of_a_subset() -> None:
    from torch.utils.data import Subset

    from bevtraj.data.schema import Window
    from bevtraj.train.datamodule import first_window_of_each_frame, frame_groups

    class Windows:
        def __init__(self) -> None:
            self.windows = [Window("a", 1, 0), Window("a", 1, 2), Window("b", 1, 0), Window("a", 2, 0)]

        def __len__(self) -> int:
            return 4

    assert frame_groups(Windows()) == [0, 0, 1, 2]  # type: ignore[arg-type]
    assert frame_groups(Subset(Windows(), [3, 1])) == [2, 0]  # type: ignore[arg-type]
    assert frame_groups(list(range(3))) is None  # type: ignore[arg-type]
    assert first_window_of_each_frame(Windows()) == {("a", 1): 0, ("b", 1): 2, ("a", 2): 3}  # type: ignore[arg-type]
    assert first_window_of_each_frame(Subset(Windows(), [3, 1, 0])) == {("a", 2): 0, ("a", 1): 1}  # type: ignore[arg-type]
    assert first_window_of_each_frame(list(range(3))) is None  # type: ignore[arg-type]
