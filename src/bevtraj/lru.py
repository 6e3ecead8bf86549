"""The one least-recently-used cache of the package: a bounded mapping, oldest entry out first.

The scenes of a :class:`~bevtraj.data.dataset.WindowDataset`, the decoded sensor frames of the sim
cache and the BEV maps of a frozen sensor encoder (:class:`~bevtraj.train.bev_cache.FrozenBEVCache`)
are all kept in one of these. It imports nothing of the package, so every layer can use it.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Generic, TypeVar

K = TypeVar("K")
V = TypeVar("V")


class LRUCache(Generic[K, V]):
    """At most ``capacity`` entries; a hit or a put makes its key the most recently used.

    Args:
        capacity: Entries kept (>= 1); a put beyond it drops the least recently used ones.
        name: What the capacity is called in the error for a capacity below 1.

    Raises:
        ValueError: ``capacity`` is below 1.
    """

    def __init__(self, capacity: int, *, name: str = "capacity") -> None:
        if capacity < 1:
            raise ValueError(f"{name} must be >= 1, got {capacity}")
        self.capacity = capacity
        self._data: OrderedDict[K, V] = OrderedDict()

    def get(self, key: K) -> V | None:
        """The value of ``key`` (now the most recently used), or None when it is not kept."""
        if key not in self._data:
            return None
        self._data.move_to_end(key)
        return self._data[key]

    def put(self, key: K, value: V) -> None:
        """Keep ``value`` under ``key`` as the most recently used; evict beyond the capacity."""
        self._data[key] = value
        self._data.move_to_end(key)
        while len(self._data) > self.capacity:
            self._data.popitem(last=False)

    def __len__(self) -> int:
        return len(self._data)

    def __contains__(self, key: object) -> bool:
        """Whether ``key`` is kept (does not change the order)."""
        return key in self._data
