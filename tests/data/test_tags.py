"""Scenario tags from descriptions and metadata, and the ego as an extra target (Table XIII)."""

from __future__ import annotations

import numpy as np
import pytest

from bevtraj.conventions import FUTURE_STEPS
from bevtraj.data.schema import Scene, Window
from bevtraj.data.tags import description_tags, metadata_tags
from bevtraj.data.targets import ego_windows


def three_agent_scene(ego_valid: np.ndarray) -> Scene:
    """Two vehicles and the ego (row 2) over 100 steps."""
    t = 100
    valid = np.ones((3, t), bool)
    valid[2] = ego_valid
    return Scene(
        name="s",
        source="memory",
        timestamps=np.arange(t) * 0.1,
        agent_ids=("a", "b", "ego"),
        agent_types=np.zeros(3, dtype=np.int64),
        sizes=np.ones((3, 3)),
        positions=np.zeros((3, t, 2)),
        headings=np.zeros((3, t)),
        valid=valid,
        ego_index=2,
        keyframe=np.ones(t, bool),
    )


@pytest.mark.parametrize(
    ("text", "tags"),
    [
        ("Night, rain, parked cars, peds crossing", {"night", "rain"}),
        ("Raining, construction zone, heavy traffic", {"rain", "construction", "heavy_traffic"}),
        ("Nighttime drive, busy intersection", {"night", "heavy_traffic"}),
        ("Congested road, many vehicles", {"heavy_traffic"}),
        ("After rain, wet road", {"rain"}),
        ("Train station, brainstorm, knight, overnight parking", set()),  # whole words only
        ("Scheduled deconstruction, business park, traffic light", set()),
        ("", set()),
    ],
)
def test_description_tags(text: str, tags: set[str]) -> None:
    assert description_tags(text) == tags


def test_metadata_tags() -> None:
    assert metadata_tags({"tags": ["RAIN", " night ", "fog"]}) == {"rain", "night"}
    assert metadata_tags({"scenario_tags": "construction", "description": "busy street"}) == {
        "construction",
        "heavy_traffic",
    }
    assert metadata_tags({"tags": 3, "description": None}) == frozenset()


def test_ego_windows_at_every_frame_with_a_full_future() -> None:
    gap = np.ones(100, bool)
    gap[70] = False  # the futures of t = 10 .. 69 include step 70
    scene = three_agent_scene(gap)
    windows = [Window("s", t, 0) for t in (0, 5, 10, 30)] + [Window("s", 5, 2), Window("s", 30, 1)]
    got = ego_windows(scene, windows)
    # t = 5 already has the ego; t = 10 .. 30 see the gap at step 70 in their future (t + 60 >= 70).
    assert got == [Window("s", 0, 2)]
    assert all(w.time_index + FUTURE_STEPS < scene.num_steps for w in got)
    full = ego_windows(three_agent_scene(np.ones(100, bool)), windows)
    assert [w.time_index for w in full] == [0, 10, 30] and {w.target_index for w in full} == {2}
    late = [Window("s", 39, 0), Window("s", 40, 0)]  # t = 40 has no full future in 100 steps
    assert [w.time_index for w in ego_windows(three_agent_scene(np.ones(100, bool)), late)] == [39]
