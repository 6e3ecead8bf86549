"""What is skipped with a warning instead of refused, how a run is protected and resumed, and what
a bug looks like: the behaviours beside the catalogue's one-line errors."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from bevtraj.cli import main
from bevtraj.commands import evaluate as evaluate_command
from bevtraj.conventions import AgentType
from bevtraj.data.dataset import WindowDataset
from bevtraj.data.schema import CameraFrame, DataError, Scene, SensorFrame, Window
from bevtraj.data.sources.base import Source
from bevtraj.data.targets import select_windows
from bevtraj.train.config import ConfigError, load_config
from bevtraj.train.trainer import check_run_folder

AV2_LIDAR_LOG = "adcf7d18-0510-35b0-a2fa-b4cea13a6d76"  # its only LiDAR sweep is at step 0


def link_tree(source: Path, target: Path) -> Path:
    """A copy of ``source`` made of real folders and symlinked files (the real data stays read-only)."""
    for path in source.rglob("*"):
        if path.is_file():
            link = target / path.relative_to(source)
            link.parent.mkdir(parents=True, exist_ok=True)
            os.symlink(path, link)
    return target


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_a_bug_keeps_its_traceback_and_asks_for_a_report(
    inputs: dict[str, Path], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def broken(args: object) -> object:
        raise RuntimeError("an internal invariant broke")

    monkeypatch.setitem(evaluate_command.PREDICTORS, "broken", broken)
    argv = ["evaluate", "--source", "scenarionet", "--root", str(inputs["sn"]), "--split", "mini_val"]
    code, _, err = run([*argv, "--model", "broken"], capsys)
    assert code == 1
    assert "Traceback (most recent call last)" in err and "RuntimeError: an internal invariant broke" in err
    assert err.strip().splitlines()[-1].startswith("bevtraj evaluate: internal error: this is a bug")


def test_truncated_real_scene_is_reported_under_mini_val(
    scenarionet_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The case: scene-0103 cut to 1 MB inside mini_val scored 1,015 windows without a word.
    root = link_tree(scenarionet_root, tmp_path / "sn")
    cut = next(root.rglob("*scene-0103.pkl"))
    raw = cut.read_bytes()
    cut.unlink()
    cut.write_bytes(raw[:1_000_000])
    argv = [
        "evaluate",
        "--source",
        "scenarionet",
        "--root",
        str(root),
        "--split",
        "mini_val",
        "--model",
        "cv",
    ]
    code, out, err = run(
        [*argv, "--protocol", "paper", "--no-progress", "--json", str(tmp_path / "r.json")], capsys
    )
    assert code == 0, err
    warning = next(line for line in err.splitlines() if "skipped" in line)
    assert "skipped 1 of 2 scenes" in warning and str(cut) in warning and "truncated" in warning
    assert "1 unreadable scene(s) skipped" in out
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["num_skipped_scenes"] == 1 and 0 < result["num_windows"] < 1473


def test_agent_types_by_name(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    counts = {}
    for types in ("VEHICLE", "PEDESTRIAN", "[vehicle,PEDESTRIAN]"):
        out = tmp_path / f"{types}.json"
        argv = ["evaluate", "--source", "scenarionet", "--root", str(inputs["sn"]), "--split", "mini_val"]
        argv += ["--model", "cv", "--no-progress", "--protocol", "paper", "--json", str(out)]
        code, _, err = run([*argv, "--source-option", f"types={types}"], capsys)
        assert code == 0, err
        counts[types] = json.loads(out.read_text())["num_windows"]
    # One car and one pedestrian per scenario, at the same 8 keyframes of each of the 2 scenes.
    assert counts["VEHICLE"] == counts["PEDESTRIAN"] == 16
    assert counts["[vehicle,PEDESTRIAN]"] == 32


def test_an_earlier_run_is_refused_resumed_or_overwritten(tmp_path: Path) -> None:
    def config(*extra: str):  # type: ignore[no-untyped-def]
        return load_config("tiny", [f"train.out_dir={tmp_path}", "train.name=x", *extra])

    check_run_folder(config())  # an empty folder: a fresh run may start
    folder = tmp_path / "x" / "checkpoints"
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text("kept\n")
    check_run_folder(config())  # no checkpoint yet: nothing to lose
    for name in ("last.ckpt", "best.ckpt"):
        (folder / name).write_bytes(b"weights of the earlier run")
    with pytest.raises(
        ConfigError, match=r"best\.ckpt, last\.ckpt.*train\.resume=last.*train\.overwrite=true"
    ):
        check_run_folder(config())
    check_run_folder(config("train.resume=last"))
    assert (folder / "last.ckpt").is_file()  # resuming keeps them
    check_run_folder(config("train.overwrite=true"))
    assert sorted(p.name for p in folder.iterdir()) == ["config.yaml"]


class SensorSource(Source):
    """One straight 90-step scene with a sensor frame (LiDAR + one camera) at steps 0 and 20."""

    name = "memory"
    splits = ("all",)

    def __init__(self, cameras: bool = True) -> None:
        self.cameras = cameras

    def scene_names(self, split: str) -> list[str]:
        return ["s"]

    def load_scene(self, name: str) -> Scene:
        t = np.arange(90) * 0.1
        camera = CameraFrame("CAM_FRONT", np.zeros((4, 6, 3), np.uint8), np.eye(3), np.eye(4))
        frame = SensorFrame(np.ones((7, 5), np.float32), (camera,) if self.cameras else ())
        return Scene(
            name=name,
            source=self.name,
            timestamps=t,
            agent_ids=("ego", "car"),
            agent_types=np.zeros(2, np.int64),
            sizes=np.ones((2, 3)),
            positions=np.stack([np.stack((3.0 * t, 0 * t), -1), np.stack((5 + 3.0 * t, 0 * t), -1)]),
            headings=np.zeros((2, 90)),
            valid=np.ones((2, 90), bool),
            ego_index=0,
            keyframe=np.ones(90, bool),
            sensors={0: frame, 20: frame},
        )

    def windows(self, scene: Scene, split: str) -> list[Window]:
        return select_windows(scene, types=(AgentType.VEHICLE,), stride=10)  # now = 0, 10, 20


def test_windows_without_the_model_inputs_are_selected_out_with_one_warning() -> None:
    with pytest.warns(
        UserWarning, match=r"selected out 1 of 3 windows.*reads lidar at 'now' \(1 without lidar\)"
    ):
        lidar = WindowDataset(SensorSource(), "all", require={"lidar"})
    assert [w.time_index for w in lidar.windows] == [0, 20] and lidar.unserved == 1
    sample = lidar[0]
    assert sample.lidar is not None and sample.images is None  # a LiDAR model gets no images
    with pytest.warns(
        UserWarning, match=r"selected out 1 of 3 windows.*\(1 without lidar, 1 without cameras\)"
    ):
        fused = WindowDataset(SensorSource(), "all", require={"lidar", "cameras"})
    assert fused[1].images is not None and fused[1].lidar is not None
    with pytest.raises(DataError, match=r"none of its 3 windows.*lidar \+ cameras.*3 without cameras"):
        WindowDataset(SensorSource(cameras=False), "all", require={"lidar", "cameras"})
    assert len(WindowDataset(SensorSource(cameras=False), "all")) == 3  # nothing required: all kept


def test_lidar_only_model_runs_end_to_end_on_the_av2_fixture_sweeps(
    av2_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = next(p for p in av2_root.rglob(AV2_LIDAR_LOG) if p.is_dir())
    root = link_tree(log, tmp_path / "av2" / "val" / AV2_LIDAR_LOG).parents[1]
    overrides = [
        "sensor.mode=lidar",
        "data.source=av2",
        f"data.root={root}",
        "data.train_split=val",
        "data.val_split=val",
        "data.options.rules.first_now=0",  # the log's only sweep is its first step
        "data.batch_size=1",
        "train.max_steps=2",
        "train.num_sanity_val_steps=0",
        "train.accelerator=cpu",
        "train.devices=1",
        "train.progress_bar=false",
        f"train.out_dir={tmp_path / 'runs'}",
        "train.name=lidar",
    ]
    code, out, err = run(["train", "tiny", *overrides], capsys)
    assert code == 0, err
    assert f"run folder   {tmp_path / 'runs' / 'lidar'}" in out
    assert "selected out" in err and "without lidar" in err
    ckpt = tmp_path / "runs" / "lidar" / "checkpoints" / "last.ckpt"
    assert ckpt.is_file()
    result = tmp_path / "eval.json"
    argv = [
        "evaluate",
        "--checkpoint",
        str(ckpt),
        "--no-progress",
        "--protocol",
        "av2",
        "--json",
        str(result),
    ]
    code, _, err = run(argv, capsys)
    assert code == 0, err
    scores = json.loads(result.read_text())
    assert scores["model"] == "checkpoint" and scores["source"] == "av2"
    assert 1 <= scores["num_scored"] <= 5  # the targets at the one swept step
    assert np.isfinite(list(scores["protocols"]["av2"].values())).all()
    assert main(["train", "tiny", *overrides]) == 2  # the run folder is not replaced by accident
    assert "already holds" in capsys.readouterr().err
