"""``bevtraj viz window|scene|channels`` on the embedded world, and their one-line errors."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from bevtraj.cli import main

SIM = (
    "data.options.config=tiny",
    "data.options.num_scenes.val=1",
    "data.options.workers=1",
    "data.options.shard_size=1",
)


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> str:
    """One cache folder for the module: the one-scene world is generated once."""
    return str(tmp_path_factory.mktemp("world"))


def test_viz_commands_write_pngs(
    make_checkpoint: Callable[..., Path], world: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ckpt = str(make_checkpoint("sensor.mode=lidar", *SIM))
    common = ["--checkpoint", ckpt, "--root", world]
    assert main(["--quiet", "viz", "window", *common, "--out", str(tmp_path / "w.png")]) == 0
    assert main(["--quiet", "viz", "scene", *common, "--out", str(tmp_path / "s.png"), "--worlds", "3"]) == 0
    assert (
        main(
            ["--quiet", "viz", "channels", *common, "--out", str(tmp_path / "c.png"), "--channels", "0,5,31"]
        )
        == 0
    )
    out = capsys.readouterr()
    assert "sim-val-00000 at step 20" in out.out and "3 worlds" in out.out and "channels 0..31" in out.out
    assert out.err == ""  # --quiet: no progress bar (the world generation has one)
    for name in ("w", "s", "c"):
        assert (tmp_path / f"{name}.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["window", "--index", "9999"], "--index 9999 is outside sim/val's"),
        (["scene", "--scene", "sim-val-00042"], "no scene 'sim-val-00042'"),
        (["scene", "--time", "5"], "time index 5 has no full history"),
        (["scene", "--worlds", "7"], "--worlds 7: the model has K = 6 modes"),
        (["channels", "--channels", "0,99"], "--channels: plot_channels: channels [99] outside 0..31"),
    ],
)
def test_viz_errors_are_one_line(
    make_checkpoint: Callable[..., Path],
    world: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    args: list[str],
    message: str,
) -> None:
    ckpt = str(make_checkpoint("sensor.mode=lidar", *SIM))
    code = main(
        [
            "-q",
            "viz",
            *args,
            "--checkpoint",
            ckpt,
            "--root",
            world,
            "--out",
            str(tmp_path / "x.png"),
        ]
    )
    err = capsys.readouterr().err
    assert (
        code == 2
        and message in err
        and err.count("\n") == 1
        and err.startswith(f"bevtraj viz {args[0]}: error:")
    )


def test_channels_of_a_model_without_bev(
    make_checkpoint: Callable[..., Path], world: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ckpt = str(make_checkpoint("model.use_bev=false", *SIM))
    code = main(
        [
            "-q",
            "viz",
            "channels",
            "--checkpoint",
            ckpt,
            "--root",
            world,
            "--out",
            str(tmp_path / "c.png"),
        ]
    )
    assert code == 2 and "reads no BEV" in capsys.readouterr().err
