"""Tiny hand-written inputs for the bad-input catalogue, built once per session (a few seconds).

Every folder and file lives under one session folder; :func:`inputs` returns a name -> path map
that the catalogue's command lines are formatted with (``{sn}``, ``{traj_ckpt}`` ...). The real
recordings are only used through the shared fixtures of tests/conftest.py (the cases that need them
skip without them).
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pytest
import torch

from bevtraj.train.checkpoint import CONFIG_KEY
from bevtraj.train.config import ExperimentConfig, load_config, to_dict
from bevtraj.train.module import build_model

LENGTH = 100  # scenario steps: windows at keyframes 0 .. 35 (a full 6 s future)
MINI_VAL = ("scene-0103", "scene-0916")


def scenario(name: str, length: int = LENGTH, **tracks: dict[str, Any]) -> dict[str, Any]:
    """A 10 Hz nuScenes-style ScenarioNet scenario: the ego and a moving car (plus ``tracks``)."""
    t = np.arange(length) * 0.1
    base = {
        "ego": track(np.stack((5 * t, 0 * t, 0 * t), -1)),
        "car": track(np.stack((10 + 3 * t, 2 + 0 * t, 0 * t), -1)),
        "walker": track(np.stack((-5 + 1.2 * t, 6 + 0 * t, 0 * t), -1), "PEDESTRIAN"),
    }
    base.update(tracks)
    meta = {"dataset": "nuscenes", "sample_rate": 0.1, "ts": t, "sdc_id": "ego", "id": name}
    return {"id": name, "length": length, "metadata": meta, "tracks": base}


def track(position: np.ndarray, kind: str = "VEHICLE") -> dict[str, Any]:
    n = len(position)
    sizes = {k: np.full((n, 1), v) for k, v in (("length", 4.5), ("width", 1.9), ("height", 1.6))}
    state = {"position": position, "heading": np.zeros(n), "valid": np.ones(n), **sizes}
    return {"type": kind, "state": state, "metadata": {}}


def scenario_file(folder: Path, scene: str, data: Any = None) -> Path:
    """Write ``data`` (default: a good scenario of ``scene``) as ScenarioNet names its files."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"sd_nuscenes_v1.0-mini_{scene}.pkl"
    path.write_bytes(pickle.dumps(scenario(scene) if data is None else data))
    return path


class _Evil:
    """Unpickling this would run a shell command; the restricted unpickler must refuse it."""

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        return (os.system, ("echo pwned",))


def _scenarionet_roots(base: Path) -> dict[str, Path]:
    roots: dict[str, Path] = {}
    roots["sn"] = base / "sn"
    for scene in MINI_VAL:
        scenario_file(roots["sn"], scene)
    roots["sn_trunc"] = base / "sn_trunc"
    for scene in MINI_VAL:
        scenario_file(roots["sn_trunc"], scene)
    cut = roots["sn_trunc"] / f"sd_nuscenes_v1.0-mini_{MINI_VAL[0]}.pkl"
    cut.write_bytes(cut.read_bytes()[:1000])
    t = np.arange(LENGTH) * 0.1
    slow = scenario("scene-0103")
    slow["metadata"]["sample_rate"] = 0.5
    no_ego = scenario("scene-0103")
    no_ego["metadata"]["sdc_id"] = "nobody"
    bad = {
        "sn_random": np.random.default_rng(0).bytes(4000),
        "sn_evil": pickle.dumps({"id": "scene-0103", "tracks": _Evil()}),
        "sn_list": pickle.dumps([1, 2, 3]),
        "sn_slow": pickle.dumps(slow),
        "sn_noego": pickle.dumps(no_ego),
        "sn_huge": pickle.dumps(
            scenario("scene-0103", car=track(np.stack((1e308 + 0 * t, 0 * t, 0 * t), -1)))
        ),
    }
    for name, raw in bad.items():
        roots[name] = base / name
        roots[name].mkdir()
        (roots[name] / "sd_nuscenes_v1.0-mini_scene-0103.pkl").write_bytes(raw)
    roots["sn_empty"] = base / "sn_empty"
    roots["sn_empty"].mkdir()
    # A summary whose mapping sends its only scene outside the root (to a real file there).
    roots["sn_mapping"] = base / "sn_mapping"
    outside = scenario_file(base / "outside", "scene-0103")
    roots["sn_mapping"].mkdir()
    (roots["sn_mapping"] / "dataset_summary.pkl").write_bytes(
        pickle.dumps({outside.name: {"id": "scene-0103"}})
    )
    (roots["sn_mapping"] / "dataset_mapping.pkl").write_bytes(pickle.dumps({outside.name: "../outside"}))
    return roots


def av2_log(folder: Path, steps: int = 90) -> Path:
    """A minimal Argoverse 2 log: two vehicles moving along the ego for ``steps`` sweeps, no sensors."""
    folder.mkdir(parents=True)
    ts = 315_966_000_000_000_000 + np.arange(steps, dtype=np.int64) * 100_000_000
    rows: dict[str, list[Any]] = {k: [] for k in ("timestamp_ns", "track_uuid", "category")}
    numbers: dict[str, list[float]] = {k: [] for k in ("length_m", "width_m", "height_m", "tx_m", "ty_m")}
    for uuid, dx in (("car-a", 8.0), ("car-b", -12.0)):
        for i, stamp in enumerate(ts):
            rows["timestamp_ns"].append(int(stamp))
            rows["track_uuid"].append(uuid)
            rows["category"].append("REGULAR_VEHICLE")
            for key, value in (("length_m", 4.5), ("width_m", 1.9), ("height_m", 1.6)):
                numbers[key].append(value)
            numbers["tx_m"].append(dx + 0.1 * i)  # 1 m/s faster than the ego (ego frame)
            numbers["ty_m"].append(3.0)
    n = len(rows["timestamp_ns"])
    table = {**rows, **numbers, "tz_m": [0.0] * n, "qw": [1.0] * n, "qx": [0.0] * n, "qy": [0.0] * n}
    table["qz"] = [0.0] * n
    feather.write_feather(pa.table(table), folder / "annotations.feather")
    poses = {"timestamp_ns": ts, "tx_m": 10.0 * np.arange(steps) * 0.1, "ty_m": np.zeros(steps)}
    poses.update(tz_m=np.zeros(steps), qw=np.ones(steps), qx=np.zeros(steps), qy=np.zeros(steps))
    poses["qz"] = np.zeros(steps)
    feather.write_feather(pa.table(poses), folder / "city_SE3_egovehicle.feather")
    return folder


def tiny_config(sn: Path, *overrides: str) -> ExperimentConfig:
    data = ["data.source=scenarionet", f"data.root={sn}", "data.val_split=mini_val"]
    return load_config("tiny", [*data, *overrides])


def save_checkpoint(
    path: Path, cfg: ExperimentConfig, model: torch.nn.Module | None = None, **extra: Any
) -> Path:
    """A checkpoint as ``bevtraj train`` writes one (weights + resolved config), without training."""
    model = model if model is not None else build_model(cfg)
    state = {f"model.{k}": v for k, v in model.state_dict().items()}
    torch.save({"state_dict": state, CONFIG_KEY: to_dict(cfg), "global_step": 0, **extra}, path)
    return path


def _checkpoints(base: Path, sn: Path) -> dict[str, Path]:
    folder = base / "ckpt"
    folder.mkdir()
    traj = tiny_config(sn, "model.use_bev=false")
    paths = {
        "traj_ckpt": save_checkpoint(folder / "traj.ckpt", traj),
        "fused_ckpt": save_checkpoint(folder / "fused.ckpt", tiny_config(sn, "sensor.mode=fused")),
        # Weights of a 4-mode model under the config of a 6-mode one.
        "modes_ckpt": save_checkpoint(
            folder / "modes.ckpt",
            traj,
            build_model(tiny_config(sn, "model.use_bev=false", "model.num_modes=4")),
        ),
    }
    raw = paths["traj_ckpt"].read_bytes()
    blobs = {
        "truncated_ckpt": raw[: len(raw) // 2],
        "random_ckpt": np.random.default_rng(1).bytes(5000),
        "empty_ckpt": b"",
    }
    for name, blob in blobs.items():
        paths[name] = folder / f"{name}.ckpt"
        paths[name].write_bytes(blob)
    objects = {"list_ckpt": [1, 2, 3], "nostate_ckpt": {"epoch": 1}, "noconfig_ckpt": {"state_dict": {}}}
    for name, obj in objects.items():
        paths[name] = folder / f"{name}.ckpt"
        torch.save(obj, paths[name])
    paths["evil_ckpt"] = folder / "evil.ckpt"
    torch.save({"state_dict": {}, CONFIG_KEY: _Evil()}, paths["evil_ckpt"])
    bad_config = to_dict(traj)
    bad_config["model"]["bogus_key"] = 1
    paths["badconfig_ckpt"] = folder / "badconfig.ckpt"
    torch.save({"state_dict": {}, CONFIG_KEY: bad_config}, paths["badconfig_ckpt"])
    return paths


@pytest.fixture(scope="session")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Name -> path of every hand-written bad (and good) input of the catalogue."""
    base = tmp_path_factory.mktemp("inputs")
    paths = _scenarionet_roots(base)
    paths["file"] = base / "file.txt"
    paths["file"].write_text("a plain file\n")
    paths["bad_yaml"] = base / "bad.yaml"
    paths["bad_yaml"].write_text("train: [unclosed\n")
    paths["av2"] = base / "av2"
    av2_log(paths["av2"] / "val" / "log-0")
    paths["av2_empty"] = base / "av2_empty"
    paths["av2_empty"].mkdir()
    paths["pretrained"] = base / "pretrained.ckpt"
    paths["pretrained"].write_text("an earlier pre-training\n")
    paths["earlier_runs"] = base / "runs"
    (paths["earlier_runs"] / "run" / "checkpoints").mkdir(parents=True)
    shutil.copy(paths["pretrained"], paths["earlier_runs"] / "run" / "checkpoints" / "last.ckpt")
    paths.update(_checkpoints(base, paths["sn"]))
    return paths


@pytest.fixture(scope="session")
def nuscenes_devkit() -> str:
    """Skips without nuscenes-devkit (the optional extra ``bevtraj[nuscenes]``)."""
    pytest.importorskip("nuscenes")
    return "nuscenes-devkit"


@pytest.fixture(scope="session")
def nuscenes_keyframe(real_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The real nuScenes keyframe as a v1.0-mini table set (tests/data/sources/nuscenes_tables.py)."""
    pytest.importorskip("nuscenes")
    sys.path.insert(0, str(Path(__file__).parents[1] / "data" / "sources"))
    import nuscenes_tables

    root = tmp_path_factory.mktemp("nuscenes")
    nuscenes_tables.build(real_data, root)
    return root


@pytest.fixture(scope="session")
def nuscenes_no_translation(nuscenes_keyframe: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """:func:`nuscenes_keyframe` with one annotation lacking its ``translation``."""
    root = tmp_path_factory.mktemp("nuscenes_bad")
    for path in nuscenes_keyframe.iterdir():
        if path.name == "v1.0-mini":
            shutil.copytree(path, root / path.name)
        else:
            os.symlink(path, root / path.name)
    table = root / "v1.0-mini" / "sample_annotation.json"
    records = json.loads(table.read_text())
    del records[0]["translation"]
    table.write_text(json.dumps(records))
    return root
