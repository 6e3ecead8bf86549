"""The Lightning data module over any :class:`~bevtraj.data.sources.base.Source`.

Training data order is a pure function of (seed, epoch, rank): :class:`ResumableSampler` is a
``DistributedSampler`` (shuffled, the authors' loader was not) that Lightning sees as already
distributed, built with the trainer's rank and world size, and :class:`ResumableDataLoader` tells
Lightning's loops how far into the epoch it was, so a run resumed from a mid-epoch checkpoint
skips exactly the batches it had consumed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING, Any

import lightning.pytorch as pl
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Subset

from bevtraj.data.collate import collate_samples
from bevtraj.data.dataset import FrameKey, WindowDataset
from bevtraj.data.inputs import encoder_inputs
from bevtraj.data.schema import Sample
from bevtraj.data.sources.base import Source, make_source

if TYPE_CHECKING:
    from bevtraj.train.config import ExperimentConfig


class ResumableSampler(DistributedSampler[int]):
    """Deterministic per-epoch shuffle, sharded over ranks, that can start part-way into an epoch.

    The order of epoch ``e`` is ``randperm(n)`` from a generator seeded with ``seed + e`` (as
    ``DistributedSampler``); rank ``r`` of ``R`` takes every R-th index from position r (padded so that
    all ranks get the same count).

    Args:
        dataset: The dataset (only its length is used).
        num_replicas: World size.
        rank: This process's global rank.
        shuffle: Shuffle every epoch.
        seed: Base seed of the shuffle (the same on every rank).
        drop_last: Drop the tail instead of padding it.
    """

    def __init__(
        self,
        dataset: Dataset[Any],
        num_replicas: int = 1,
        rank: int = 0,
        shuffle: bool = True,
        seed: int = 0,
        drop_last: bool = False,
    ) -> None:
        super().__init__(
            dataset, num_replicas=num_replicas, rank=rank, shuffle=shuffle, seed=seed, drop_last=drop_last
        )
        self._skip = 0

    def skip_next(self, count: int) -> None:
        """Make the next iteration start at this rank's ``count``-th index of the epoch."""
        if count < 0:
            raise ValueError(f"skip count must be >= 0, got {count}")
        self._skip = count

    def __iter__(self) -> Iterator[int]:
        return self._resumed(list(super().__iter__()))

    def _resumed(self, indices: list[int]) -> Iterator[int]:
        """This rank's ``indices`` of the epoch from the position :meth:`skip_next` set (then reset)."""
        skip, self._skip = self._skip, 0
        return iter(indices[skip:])


class FrameGroupedSampler(ResumableSampler):
    """Like :class:`ResumableSampler`, but the windows of one sensor frame come one after another.

    The order of epoch ``e`` shuffles the frames (``randperm`` seeded with ``seed + e``) and lists
    each frame's windows in dataset order, so a batch holds a few frames with all their targets and
    the model encodes each frame's BEV once (``Batch.frame_index``). Ranks take contiguous blocks of
    that order (padded by repetition to equal length), which keeps the frames together.

    Args:
        dataset: The dataset (only its length is used).
        groups: Frame id of every dataset index.
        num_replicas, rank, shuffle, seed, drop_last: As :class:`ResumableSampler`.
    """

    def __init__(
        self,
        dataset: Dataset[Any],
        groups: list[int],
        num_replicas: int = 1,
        rank: int = 0,
        shuffle: bool = True,
        seed: int = 0,
        drop_last: bool = False,
    ) -> None:
        super().__init__(dataset, num_replicas, rank, shuffle, seed, drop_last)
        if len(groups) != len(dataset):  # type: ignore[arg-type]
            n = len(dataset)  # type: ignore[arg-type]
            raise ValueError(f"FrameGroupedSampler: {len(groups)} group ids for {n} windows")
        members: dict[int, list[int]] = {}
        for index, group in enumerate(groups):
            members.setdefault(group, []).append(index)
        self._members = list(members.values())

    def __iter__(self) -> Iterator[int]:
        order_of_groups = list(range(len(self._members)))
        if self.shuffle:
            g = torch.Generator().manual_seed(self.seed + self.epoch)
            order_of_groups = torch.randperm(len(self._members), generator=g).tolist()
        order = [i for k in order_of_groups for i in self._members[k]]
        per_rank = self.num_samples
        total = per_rank * self.num_replicas
        order = (order * (total // max(len(order), 1) + 1))[:total]  # pad (or cut) to equal shares
        return self._resumed(order[self.rank * per_rank : (self.rank + 1) * per_rank])


def frame_keys(dataset: Dataset[Any]) -> list[FrameKey] | None:
    """The (scene, time) frame of every index of a ``WindowDataset`` (or a ``Subset`` of one), else None."""
    indices: list[int] | None = None
    base = dataset
    if isinstance(dataset, Subset):
        indices, base = list(dataset.indices), dataset.dataset
    windows = getattr(base, "windows", None)
    if windows is None:
        return None
    keys = [(w.scene, int(w.time_index)) for w in windows]
    return keys if indices is None else [keys[i] for i in indices]


def frame_groups(dataset: Dataset[Any]) -> list[int] | None:
    """The sensor-frame id of every index of a ``WindowDataset`` (or a ``Subset`` of one), else None."""
    subset = dataset if isinstance(dataset, Subset) else None
    keys = frame_keys(dataset if subset is None else subset.dataset)  # ids over the whole dataset
    indices = None if subset is None else list(subset.indices)
    if keys is None:
        return None
    ids: dict[FrameKey, int] = {}
    frame = [ids.setdefault(key, len(ids)) for key in keys]
    return frame if indices is None else [frame[i] for i in indices]


def first_window_of_each_frame(dataset: Dataset[Any]) -> dict[FrameKey, int] | None:
    """The first index of every sensor frame, in index order (see :func:`frame_keys`), else None."""
    keys = frame_keys(dataset)
    if keys is None:
        return None
    first: dict[FrameKey, int] = {}
    for index, key in enumerate(keys):
        first.setdefault(key, index)
    return first


class ResumableDataLoader(DataLoader[Any]):
    """A DataLoader whose ``state_dict`` records where the training loop is in the data order.

    ``position(epoch)`` returns the (epoch, batches consumed) pair to resume at: the data module reads
    it from the trainer's progress counters (which already account for the batch Lightning
    prefetches) and moves to the start of the next epoch when this one was used up.
    """

    def __init__(
        self, *args: Any, position: Callable[[int], tuple[int, int]] | None = None, **kwargs: Any
    ) -> None:
        super().__init__(*args, **kwargs)
        self._position = position

    def state_dict(self) -> dict[str, int]:
        sampler = self.sampler
        epoch = int(sampler.epoch) if isinstance(sampler, ResumableSampler) else 0
        epoch, batches = self._position(epoch) if self._position else (epoch, 0)
        return {"epoch": int(epoch), "batches": int(batches)}

    def load_state_dict(self, state: Mapping[str, int]) -> None:
        sampler = self.sampler
        if not isinstance(sampler, ResumableSampler):
            raise TypeError("ResumableDataLoader needs a ResumableSampler to resume mid-epoch")
        sampler.set_epoch(int(state["epoch"]))
        sampler.skip_next(int(state["batches"]) * (self.batch_size or 1))


def subsample(dataset: Dataset[Any], limit: int | None) -> Dataset[Any]:
    """At most ``limit`` windows, evenly spread over the dataset (deterministic); all when None."""
    n = len(dataset)  # type: ignore[arg-type]
    if limit is None or limit >= n:
        return dataset
    if limit < 1:
        raise ValueError(f"sample limit must be >= 1, got {limit}")
    picked = np.unique(np.linspace(0, n - 1, limit).round().astype(int))
    return Subset(dataset, picked.tolist())


class BEVTrajDataModule(pl.LightningDataModule):
    """Train / val loaders of Samples collated into Batches.

    Datasets come from ``datasets`` (a ``{"train": ds, "val": ds}`` mapping, any map-style dataset
    of :class:`Sample`) or are built lazily by ``dataset_factory(split_name)``.

    Args:
        dataset_factory: ``"train" | "val" -> Dataset[Sample]`` (called once per split, on every rank).
        batch_size: Per-process batch size.
        val_batch_size: Validation batch size (defaults to ``batch_size``).
        num_workers: DataLoader worker processes.
        seed: Shuffle seed (combined with the epoch).
        shuffle: Shuffle the training set every epoch.
        datasets: Ready datasets instead of a factory.
        max_train_samples: Optional cap on training windows (evenly spread).
        max_val_samples: Optional cap on validation windows.
        group_by_frame: Training batches keep the windows of a sensor frame together
            (:class:`FrameGroupedSampler`), so each frame's BEV is computed once per batch.
    """

    def __init__(
        self,
        dataset_factory: Callable[[str], Dataset[Sample]] | None = None,
        *,
        batch_size: int = 8,
        val_batch_size: int | None = None,
        num_workers: int = 0,
        seed: int = 0,
        shuffle: bool = True,
        datasets: Mapping[str, Dataset[Sample]] | None = None,
        max_train_samples: int | None = None,
        max_val_samples: int | None = None,
        group_by_frame: bool = False,
    ) -> None:
        super().__init__()
        if dataset_factory is None and datasets is None:
            raise ValueError("BEVTrajDataModule needs a dataset_factory or datasets")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self._factory = dataset_factory
        self._datasets: dict[str, Dataset[Sample]] = dict(datasets or {})
        self.batch_size = batch_size
        self.val_batch_size = val_batch_size or batch_size
        self.num_workers = num_workers
        self.seed = seed
        self.shuffle = shuffle
        self._limits = {"train": max_train_samples, "val": max_val_samples}
        self.group_by_frame = group_by_frame

    def dataset(self, split: str) -> Dataset[Sample]:
        """The (possibly capped) dataset of ``"train"`` or ``"val"``."""
        if split not in self._datasets:
            if self._factory is None:
                raise ValueError(f"no {split!r} dataset was given to the data module")
            self._datasets[split] = self._factory(split)
        ds = subsample(self._datasets[split], self._limits.get(split))
        if len(ds) == 0:  # type: ignore[arg-type]
            raise ValueError(f"the {split!r} split has no prediction windows")
        return ds

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit"):
            self.dataset("train")
        if stage in (None, "fit", "validate"):
            self.dataset("val")

    def _world(self) -> tuple[int, int]:
        trainer = self.trainer
        if trainer is None:
            return 1, 0
        return int(trainer.world_size), int(trainer.global_rank)

    def _position(self, epoch: int) -> tuple[int, int]:
        trainer = self.trainer
        if trainer is None:
            return epoch, 0
        # "processed": batches whose training step ran (a checkpoint written in on_train_batch_end
        # counts its own batch; Lightning's prefetched batch is not counted).
        current: Any = trainer.fit_loop.epoch_loop.batch_progress.current
        done = int(current.processed)
        if done >= trainer.num_training_batches:
            return epoch + 1, 0
        return epoch, done

    def _generator(self, offset: int) -> torch.Generator:
        # The loader's own generator: creating an iterator (worker seeds) never draws from the
        # global torch RNG, which is the model's dropout stream and must survive a resume.
        return torch.Generator().manual_seed(self.seed * 1000 + offset)

    def train_dataloader(self) -> DataLoader[Any]:
        ds = self.dataset("train")
        world, rank = self._world()
        groups = frame_groups(ds) if self.group_by_frame else None
        if self.group_by_frame and groups is None:
            raise ValueError("data.group_by_frame needs a WindowDataset (its windows name their frames)")
        sampler: ResumableSampler
        if groups is not None:
            sampler = FrameGroupedSampler(ds, groups, world, rank, self.shuffle, self.seed)
        else:
            sampler = ResumableSampler(ds, world, rank, self.shuffle, self.seed)
        if self.trainer is not None:
            sampler.set_epoch(int(self.trainer.current_epoch))
        return ResumableDataLoader(
            ds,
            batch_size=self.batch_size,
            sampler=sampler,
            num_workers=self.num_workers,
            collate_fn=collate_samples,
            generator=self._generator(1),
            persistent_workers=False,
            position=self._position,
        )

    def val_dataloader(self) -> DataLoader[Any]:
        ds = self.dataset("val")
        world, rank = self._world()
        sampler = ResumableSampler(ds, num_replicas=world, rank=rank, shuffle=False, seed=self.seed)
        return DataLoader(
            ds,
            batch_size=self.val_batch_size,
            sampler=sampler,
            num_workers=self.num_workers,
            collate_fn=collate_samples,
            generator=self._generator(2),
        )


def model_inputs(cfg: ExperimentConfig) -> frozenset[str]:
    """What the model of ``cfg`` reads at "now" (:mod:`bevtraj.data.inputs`): none without a BEV."""
    if not cfg.uses_sensors:
        return frozenset()
    return encoder_inputs(cfg.sensor.mode)


def window_dataset(
    cfg: ExperimentConfig,
    source: Source,
    split: str,
    sensors: bool | None = None,
) -> WindowDataset:
    """The :class:`WindowDataset` of ``split`` as ``cfg.data`` configures it.

    Args:
        cfg: The experiment configuration.
        source: The open source of ``cfg.data``.
        split: Split name.
        sensors: Attach sensor inputs; None: when the model uses the BEV (the trajectory-only
            variant skips them). The windows are the same either way: those without the inputs
            the model reads are selected out (:func:`model_inputs`).
    """
    data = cfg.data
    return WindowDataset(
        source,
        split,
        max_agents=data.max_agents,
        sensors=cfg.uses_sensors if sensors is None else sensors,
        cache_size=data.cache_size,
        progress=cfg.train.progress_bar,
        require=model_inputs(cfg),
        memoize=data.memoize_samples,
        vector_map=cfg.vector_map,
    )


def build_datamodule(cfg: ExperimentConfig, sensors: bool | None = None) -> BEVTrajDataModule:
    """The data module of ``cfg.data``: a :class:`WindowDataset` per split of the configured source.

    Sensor inputs are loaded only when the model uses the BEV (``sensors=False`` drops them even
    then: a frozen encoder's BEV encoded before training, :mod:`bevtraj.train.bev_prefill`);
    windows without the inputs the model reads are selected out (:func:`model_inputs`);
    vector-map crops are cut only for a model that reads them (``cfg.vector_map``: the ``hdmap``
    architecture).
    """
    data = cfg.data
    source = make_source(data.source, root=data.root, **dict(data.options))
    splits = {"train": data.train_split, "val": data.val_split}
    for split in splits.values():
        source.check_split(split)

    def factory(which: str) -> Dataset[Sample]:
        return window_dataset(cfg, source, splits[which], sensors)

    return BEVTrajDataModule(
        factory,
        batch_size=data.batch_size,
        val_batch_size=data.val_batch_size,
        num_workers=data.num_workers,
        seed=cfg.train.seed,
        max_train_samples=data.max_train_samples,
        max_val_samples=data.max_val_samples,
        group_by_frame=data.group_by_frame,
    )
