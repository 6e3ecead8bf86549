"""docs/api.md runs as it is: its Python blocks are executed against a small checkpoint."""

from __future__ import annotations

import re
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[2] / "docs" / "api.md"


def python_blocks(text: str) -> list[str]:
    """The fenced ```python blocks of a Markdown page, in order."""
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_api_page_example_runs(
    make_checkpoint: Callable[..., Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    blocks = python_blocks(DOC.read_text())
    assert len(blocks) >= 2 and "predict_scene" in blocks[-1]
    ckpt = tmp_path / "runs" / "tiny" / "checkpoints" / "best.ckpt"
    ckpt.parent.mkdir(parents=True)
    shutil.copy(make_checkpoint(), ckpt)  # the default tiny model: LiDAR + cameras
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    for block in blocks:
        exec(compile(block, str(DOC), "exec"), namespace)
    out = capsys.readouterr().out
    assert re.search(r"p = \d\.\d\d, in 6 s at world \(-?\d+\.\d, -?\d+\.\d\) m", out)
