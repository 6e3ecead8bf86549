"""``bevtraj sim preview``'s picture (:func:`bevtraj.viz.sim_preview.draw_preview`)."""

from __future__ import annotations

from pathlib import Path

from bevtraj.sim.config import WorldConfig
from bevtraj.sim.world import build_world
from bevtraj.viz.sim_preview import draw_preview


def test_the_preview_is_written_into_a_new_folder(tiny_config: WorldConfig, tmp_path: Path) -> None:
    world = build_world(0, tiny_config)
    out = tmp_path / "new" / "preview.png"
    draw_preview(world, tiny_config.sensor_steps()[0], out)
    assert out.read_bytes()[:4] == b"\x89PNG"
