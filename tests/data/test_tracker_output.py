"""A tracker's CSV output read as perceived agent histories: values, 2 Hz gaps, one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bevtraj.conventions import AgentType
from bevtraj.data.schema import DataError, Scene
from bevtraj.data.tracker_output import TrackerOutput

HEADER = "scene,step,track_id,type,x,y,heading,length,width\n"


def ego_scene(name: str = "s", steps: int = 30) -> Scene:
    """One true vehicle and the ego (row 1) driving +x at 10 m/s."""
    t = np.arange(steps) * 0.1
    pos = np.stack((np.stack((5 + 10 * t, 0 * t), -1), np.stack((10 * t, 0 * t), -1)))
    return Scene(
        name=name,
        source="memory",
        timestamps=t,
        agent_ids=("truth", "ego"),
        agent_types=np.zeros(2, dtype=np.int64),
        sizes=np.array([[4.0, 1.8, 1.5], [4.5, 1.9, 1.6]]),
        positions=pos,
        headings=np.zeros((2, steps)),
        valid=np.ones((2, steps), bool),
        ego_index=1,
        keyframe=np.ones(steps, bool),
        tags=frozenset({"night"}),
    )


def test_tracks_replace_the_agents_with_2hz_gaps_interpolated(tmp_path: Path) -> None:
    path = tmp_path / "tracks.csv"
    rows = [f"s,{k},car,vehicle,{k * 2.0},1.0,{3.0 if k < 10 else -3.0},4.2,1.7" for k in (0, 5, 10, 20)]
    rows += ["s,3,ped,Pedestrian,7.0,-2.0,0.5,0.6,0.6", "other,0,x,1,0,0,0,1,1"]
    path.write_text(HEADER + "\n".join(rows) + "\n")
    out = TrackerOutput(path)
    assert out.scenes == {"s", "other"}
    truth = ego_scene()
    scene = out.perceive(truth)
    assert scene.agent_ids == ("car", "ped", "ego") and scene.ego_index == 2 and scene.tags == {"night"}
    np.testing.assert_array_equal(scene.positions[2], truth.positions[1])
    assert list(scene.agent_types[:2]) == [int(AgentType.VEHICLE), int(AgentType.PEDESTRIAN)]
    car = 0
    # Steps 0..10 are filled every 0.1 s; the 10-step gap 10 -> 20 is too long: 11..19 stay empty.
    assert np.array_equal(np.flatnonzero(scene.valid[car]), [*range(11), 20])
    np.testing.assert_allclose(scene.positions[car, 0:11, 0], 2.0 * np.arange(11))
    # Heading 3.0 -> -3.0 (= 3.283 unwrapped): the short way round through pi, wrapped back.
    mid = 3.0 + (2 * np.pi - 6.0) * 0.4  # step 7 lies 2/5 of the way from step 5 to step 10
    np.testing.assert_allclose(scene.headings[car, 7], np.angle(np.exp(1j * mid)))
    np.testing.assert_allclose(scene.sizes[car], [4.2, 1.7, 1.6])
    assert scene.valid[1].sum() == 1 and scene.valid[1, 3]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("scene,step,x\n", "missing column"),
        (HEADER + "s,0,a,truck,0,0,0,1,1\n", "line 2: unknown type 'truck'"),
        (HEADER + "s,0,a,vehicle,0,nan,0,1,1\n", "line 2: need step >= 0, finite"),
        (HEADER + "s,1.5,a,vehicle,0,0,0,1,1\n", "line 2: step must be an integer"),
    ],
)
def test_bad_files_are_one_line_errors(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(DataError, match=match):
        TrackerOutput(path)


def test_scene_coverage_and_bad_steps(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not found"):
        TrackerOutput(tmp_path / "none.csv")
    path = tmp_path / "t.csv"
    path.write_text(HEADER + "s,40,a,vehicle,0,0,0,1,1\ns,2,b,vehicle,0,0,0,1,1\ns,2,b,vehicle,1,0,0,1,1\n")
    out = TrackerOutput(path)
    with pytest.raises(DataError, match=r"no tracks for 2 scene\(s\): a, b"):
        out.check_scenes(["s", "a", "b"])
    with pytest.raises(DataError, match="step 40 is outside s"):
        out.perceive(ego_scene())
    with pytest.raises(DataError, match="no tracks for scene 'z'"):
        out.perceive(ego_scene("z"))
    path.write_text(HEADER + "s,2,b,vehicle,0,0,0,1,1\ns,2,b,vehicle,1,0,0,1,1\n")
    with pytest.raises(DataError, match="two rows at one step"):
        TrackerOutput(path).perceive(ego_scene())
