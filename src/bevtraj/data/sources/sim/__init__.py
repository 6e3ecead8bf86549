"""The embedded world of :mod:`bevtraj.sim` as the data source ``sim``: each world's ``Scene``
record and an on-disk cache of scenes."""

from bevtraj.data.sources.sim.scene import generate_scene, sensor_frame, world_scene
from bevtraj.data.sources.sim.source import SimSource, select_windows

__all__ = ["SimSource", "generate_scene", "select_windows", "sensor_frame", "world_scene"]
