"""``bevtraj evaluate`` from the command line: help, one-line errors, a real run with --json."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from bevtraj.cli import main


def test_evaluate_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["evaluate", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for flag in ("--source", "--root", "--split", "--model", "--protocol", "--json", "--batch-size"):
        assert flag in out
    assert "cv" in out and "ctrv" in out and "scenarionet" in out


@pytest.mark.parametrize(
    ("root", "split", "expected"),
    [
        ("missing", "mini_val", "/definitely/not/here does not exist"),
        ("none", "mini_val", "needs --root"),
        ("valid", "bogus", "no split 'bogus'"),
    ],
)
def test_evaluate_errors_are_one_line(
    root: str, split: str, expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "sd_x.pkl").write_bytes(b"not read before the split is checked")
    roots = {"missing": ["--root", "/definitely/not/here"], "none": [], "valid": ["--root", str(tmp_path)]}
    code = main(["evaluate", "--source", "scenarionet", "--model", "cv", "--split", split, *roots[root]])
    err = capsys.readouterr().err
    assert code == 2
    assert expected in err and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("bevtraj evaluate: error:")


def test_unknown_model_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        ["evaluate", "--source", "scenarionet", "--root", str(tmp_path), "--split", "all", "--model", "x"]
    )
    err = capsys.readouterr().err
    assert code == 2 and "unknown --model 'x'" in err and err.count("\n") == 1


def test_missing_folder_in_a_real_process() -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bevtraj",
            "evaluate",
            "--source",
            "scenarionet",
            "--root",
            "/no/such/dir",
            "--split",
            "mini_val",
            "--model",
            "cv",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert "/no/such/dir does not exist" in proc.stderr


def test_evaluate_real_mini_val_writes_json(
    scenarionet_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "res" / "cv.json"
    code = main(
        [
            "evaluate",
            "--source",
            "scenarionet",
            "--root",
            str(scenarionet_root),
            "--split",
            "mini_val",
            "--model",
            "ctrv",
            "--protocol",
            "nuscenes",
            "--json",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["model"] == "ctrv" and data["split"] == "mini_val" and list(data["protocols"]) == ["nuscenes"]
    assert data["num_scored"] == data["num_windows"] > 1000
    value = data["protocols"]["nuscenes"]["minFDE_1"]
    assert f"{value:.4f}" in printed and "minFDE_1" in printed


def test_source_options_parse_literals_and_refuse_malformed() -> None:
    from bevtraj.data.schema import DataError
    from bevtraj.data.sources.base import parse_source_options

    got = parse_source_options(["min_moving_distance=6", "include_ego=true", "name=abc", "n.train=8"])
    assert got == {"min_moving_distance": 6, "include_ego": True, "name": "abc", "n": {"train": 8}}
    with pytest.raises(DataError, match="KEY=VALUE"):
        parse_source_options(["no_equals_sign"])


def test_moving_filter_reaches_the_source(scenarionet_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = str(scenarionet_root)
    args = ["evaluate", "--source", "scenarionet", "--root", root, "--split", "mini_val", "--model", "cv"]
    assert main([*args, "--protocol", "paper", "--no-progress"]) == 0
    everything = capsys.readouterr().out
    moving_only = ["--source-option", "min_moving_distance=6"]
    assert main([*args, "--protocol", "paper", "--no-progress", *moving_only]) == 0
    moving = capsys.readouterr().out
    count = lambda text: int(text.split("|")[2].split()[0])  # noqa: E731 - "N scored of M windows"
    assert 0 < count(moving) < count(everything)


def test_evaluate_scene_and_occupancy_on_the_embedded_world(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "scene.json"
    world = ["--source-option", "num_scenes.val=1", "--source-option", "config=tiny"]
    args = ["evaluate", "--source", "sim", "--root", str(tmp_path / "w"), "--split", "val", "--model", "cv"]
    protocols = ["--protocol", "paper", "--protocol", "scene", "--protocol", "occupancy", "--ego"]
    noise = ["--tracking-option", "miss_prob=0.3"]
    assert main([*args, *world, "--source-option", "workers=1", *protocols, *noise, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    data = json.loads(out.read_text())
    scene, occ = data["protocols"]["scene"], data["protocols"]["occupancy"]
    assert set(data["protocols"]) == {"paper", "scene", "occupancy"} and data["num_frames"] >= 1
    for worlds in ("matched", "independent"):
        assert set(scene[worlds]) >= {"avgMinADE6", "avgMinFDE6", "ActorMR", "ActorCR", "NodeCR"}
        assert f"scene/{worlds}" in printed
    assert {"gt_hist", "perceived"} <= set(occ) and 0 <= occ["gt_hist"]["IoU"] <= 1
    assert "sim tracking-error model" in occ["perception"] and "miss_prob=0.3" in occ["perception"]
    assert {"ego", "others"} <= set(data["slices"]) and "occupancy/perceived" in printed


def test_scene_protocols_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "sd_x.pkl").write_bytes(b"never read: refused before any scene is loaded")
    args = ["evaluate", "--source", "scenarionet", "--root", str(tmp_path), "--split", "all", "--model", "cv"]
    assert main([*args, "--protocol", "occupancy"]) == 2
    err = capsys.readouterr().err
    assert "cannot serve --protocol occupancy: it has no BEV extent" in err and err.count("\n") == 1
    assert main([*args, "--protocol", "scene", "--tracking-option", "miss_prob=2"]) == 2
    assert "bad --tracking-option" in capsys.readouterr().err


def test_evaluate_model_mlp(
    make_checkpoint: Callable[..., Path], scenarionet_root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--model mlp`` scores an MLP checkpoint and refuses a missing or a BEVTraj checkpoint."""
    base = ["evaluate", "--source", "scenarionet", "--root", str(scenarionet_root), "--split", "mini_val"]
    assert main([*base, "--model", "mlp"]) == 2
    assert "--model mlp needs --checkpoint" in capsys.readouterr().err
    bevtraj_ckpt = make_checkpoint()
    assert main([*base, "--model", "mlp", "--checkpoint", str(bevtraj_ckpt)]) == 2
    assert "holds a 'bevtraj' model" in capsys.readouterr().err
    mlp_ckpt = make_checkpoint("architecture=mlp")
    args = [*base, "--model", "mlp", "--checkpoint", str(mlp_ckpt), "--protocol", "paper", "--no-progress"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert out.startswith("model mlp | scenarionet mini_val | ") and "minFDE10" in out
