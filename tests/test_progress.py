"""One progress bar with an ETA for every long command, and ``bevtraj --quiet`` silencing them all."""

from __future__ import annotations

import io
import re
from collections.abc import Callable
from pathlib import Path

import pytest

from bevtraj.cli import main
from bevtraj.progress import is_quiet, progress, set_quiet

ETA = re.compile(r"\[\d\d:\d\d<\d\d:\d\d")  # [elapsed<remaining


def test_bar_shows_count_and_eta() -> None:
    buf = io.StringIO()
    assert list(progress(range(5), desc="work", unit="step", file=buf, mininterval=0)) == [0, 1, 2, 3, 4]
    text = buf.getvalue()
    assert "work:" in text and "5/5" in text and ETA.search(text)


def test_quiet_and_disabled_bars_write_nothing() -> None:
    buf = io.StringIO()
    list(progress(range(3), desc="off", file=buf, enabled=False))
    try:
        set_quiet(True)
        assert is_quiet()
        list(progress(range(3), desc="quiet", file=buf))
    finally:
        set_quiet(False)
    assert buf.getvalue() == ""


def test_cli_quiet_silences_predict(
    make_checkpoint: Callable[..., Path],
    scenarionet_root: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    args = [
        "predict",
        "--checkpoint",
        str(make_checkpoint("model.use_bev=false")),
        "--source",
        "scenarionet",
        "--root",
        str(scenarionet_root),
        "--split",
        "mini_val",
        "--max-samples",
        "6",
        "--batch-size",
        "2",
        "--out",
        str(tmp_path / "p.npz"),
    ]
    assert main(args) == 0
    loud = capsys.readouterr()
    assert "predicting:" in loud.err and ETA.search(loud.err)
    assert main(["--quiet", *args]) == 0
    quiet = capsys.readouterr()
    assert quiet.err == "" and "wrote 6 predictions" in quiet.out
    assert not is_quiet()  # the flag does not outlive the command
