"""LRUCache: eviction order, a get refreshes recency, capacity 1, capacity below 1."""

from __future__ import annotations

import pytest

from bevtraj.lru import LRUCache


def test_the_least_recently_put_entry_is_evicted_first() -> None:
    cache: LRUCache[str, int] = LRUCache(2)
    cache.put("a", 1)
    cache.put("b", 2)
    cache.put("c", 3)
    assert len(cache) == 2
    assert cache.get("a") is None
    assert (cache.get("b"), cache.get("c")) == (2, 3)


def test_a_get_makes_its_key_the_most_recently_used() -> None:
    cache: LRUCache[str, int] = LRUCache(2)
    cache.put("a", 1)
    cache.put("b", 2)
    assert cache.get("a") == 1  # a is now used after b
    cache.put("c", 3)  # evicts b, not a
    assert cache.get("b") is None
    assert (cache.get("a"), cache.get("c")) == (1, 3)


def test_a_miss_changes_nothing() -> None:
    cache: LRUCache[str, int] = LRUCache(2)
    cache.put("a", 1)
    assert cache.get("z") is None
    assert len(cache) == 1 and cache.get("a") == 1


def test_putting_a_kept_key_replaces_its_value_and_refreshes_it() -> None:
    cache: LRUCache[str, int] = LRUCache(2)
    cache.put("a", 1)
    cache.put("b", 2)
    cache.put("a", 10)  # a is now used after b
    cache.put("c", 3)  # evicts b
    assert len(cache) == 2
    assert (cache.get("a"), cache.get("b"), cache.get("c")) == (10, None, 3)


def test_capacity_one_keeps_the_last_entry() -> None:
    cache: LRUCache[tuple[str, int], str] = LRUCache(1)
    cache.put(("a", 0), "first")
    cache.put(("b", 0), "second")
    assert len(cache) == 1
    assert cache.get(("a", 0)) is None and cache.get(("b", 0)) == "second"


def test_a_lowered_capacity_holds_from_the_next_put() -> None:
    cache: LRUCache[int, int] = LRUCache(3)
    for k in range(3):
        cache.put(k, k)
    cache.capacity = 1
    cache.put(3, 3)
    assert len(cache) == 1 and cache.get(3) == 3


@pytest.mark.parametrize("capacity", [0, -2])
def test_capacity_below_one_raises_with_the_callers_name(capacity: int) -> None:
    with pytest.raises(ValueError, match=f"capacity must be >= 1, got {capacity}"):
        LRUCache(capacity)
    with pytest.raises(ValueError, match=f"^cache_size must be >= 1, got {capacity}$"):
        LRUCache(capacity, name="cache_size")
