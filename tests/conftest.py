"""Shared fixtures: the real-data folder (skip when absent) and a single-threaded, seeded torch."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from bevtraj.data.schema import Scene

REAL_DATA = Path(
    os.environ.get("BEVTRAJ_REAL_DATA", Path(__file__).resolve().parents[2] / "shared" / "data" / "real")
)


@pytest.fixture(autouse=True)
def _deterministic() -> None:
    torch.manual_seed(0)
    np.random.seed(0)  # noqa: NPY002 - legacy global seed for code that uses np.random directly


def pytest_configure(config: pytest.Config) -> None:
    # Two cores are shared by everything on the project machines: keep tests single-threaded.
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def real_data() -> Path:
    """``../shared/data/real`` (or $BEVTRAJ_REAL_DATA); skips the test when it is absent."""
    if not (REAL_DATA / "README.md").is_file():
        pytest.skip(f"real data not found at {REAL_DATA} (set BEVTRAJ_REAL_DATA to its folder)")
    return REAL_DATA


def _real_folder(real_data: Path, name: str, what: str) -> Path:
    root = real_data / name
    if not root.is_dir():
        pytest.skip(f"{what} not found under {root}")
    return root


@pytest.fixture(scope="session")
def scenarionet_root(real_data: Path) -> Path:
    return _real_folder(real_data, "scenarionet_nuscenes_mini", "ScenarioNet nuScenes-mini pickles")


@pytest.fixture(scope="session")
def av2_root(real_data: Path) -> Path:
    return _real_folder(real_data, "av2_api_fixtures", "AV2 fixture logs")


@pytest.fixture(scope="session")
def nuscenes_demo_root(real_data: Path) -> Path:
    return _real_folder(real_data, "mmdet3d_nuscenes_demo", "nuScenes demo keyframe")


@pytest.fixture(scope="session")
def make_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """``make_checkpoint(*overrides)``: an untrained ``tiny`` checkpoint in the ``bevtraj train`` format.

    The model of ``load_config("tiny", overrides)`` with seed-0 weights, saved as Lightning saves it
    (``model.``-prefixed state dict plus the resolved config), once per set of overrides.
    """
    from bevtraj.train.checkpoint import write_model_checkpoint
    from bevtraj.train.config import load_config

    folder = tmp_path_factory.mktemp("checkpoints")
    made: dict[tuple[str, ...], Path] = {}

    def make(*overrides: str) -> Path:
        if overrides not in made:
            made[overrides] = write_model_checkpoint(
                load_config("tiny", list(overrides)), folder / f"tiny_{len(made)}.ckpt"
            )
        return made[overrides]

    return make


@pytest.fixture(scope="session")
def toy_scene() -> Scene:
    """A hand-built 8 s scene: the ego and three vehicles on a bending road, a pedestrian, and a
    late vehicle that appears at step 50; LiDAR and a BEV label raster at step 40."""
    from bevtraj.conventions import BEVClass
    from bevtraj.data.schema import Scene, SensorFrame

    steps = 80
    t = np.arange(steps) * 0.1
    ids = ("ego", "car1", "car2", "car3", "walker", "late")
    types = np.array([0, 0, 0, 0, 1, 0])
    speed = np.array([8.0, 10.0, 6.0, 12.0, 1.4, 9.0])
    yaw_rate = np.array([0.0, 0.05, -0.08, 0.0, 0.0, 0.02])
    start = np.array([[0.0, 0.0], [12.0, 3.5], [-15.0, -3.5], [30.0, 0.0], [5.0, 8.0], [-30.0, 3.5]])
    heading0 = np.array([0.0, 0.0, 0.0, np.pi, -np.pi / 2, 0.0])
    headings = heading0[:, None] + yaw_rate[:, None] * t[None]
    step = speed[:, None, None] * 0.1 * np.stack((np.cos(headings), np.sin(headings)), -1)
    positions = start[:, None] + np.cumsum(step, axis=1) - step[:, :1]
    valid = np.ones((len(ids), steps), dtype=bool)
    valid[5, :50] = False
    rng = np.random.default_rng(0)
    lidar = np.zeros((3000, 5), np.float32)
    lidar[:, :2] = rng.uniform(-45.0, 45.0, (3000, 2))
    lidar[:, 2] = rng.uniform(-0.5, 2.0, 3000)
    lidar[:, 3] = rng.uniform(0.0, 1.0, 3000)
    labels = np.zeros((len(BEVClass), 64, 64), np.uint8)
    labels[BEVClass.DRIVABLE, :, 26:38] = 1
    labels[BEVClass.LANE_DIVIDER, :, 31:33] = 1
    labels[BEVClass.WALKWAY, :, 20:24] = 1
    return Scene(
        name="toy",
        source="sim",
        timestamps=t,
        agent_ids=ids,
        agent_types=types,
        sizes=np.tile([4.5, 1.9, 1.6], (len(ids), 1)),
        positions=positions,
        headings=headings,
        valid=valid,
        ego_index=0,
        keyframe=np.ones(steps, dtype=bool),
        sensors={40: SensorFrame(lidar=lidar)},
        bev_labels={40: labels},
    )
