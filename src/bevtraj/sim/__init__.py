"""The embedded multi-sensor driving world: procedural roads, scenery and traffic, a ray-cast
LiDAR and six surround cameras, BEV labels, and a tracker-error model.

The data source ``sim`` (:mod:`bevtraj.data.sources.sim`) turns a world into ``Scene`` records.
"""

from bevtraj.sim.config import SensorConfig, WorldConfig
from bevtraj.sim.world import World, build_world

__all__ = ["SensorConfig", "World", "WorldConfig", "build_world"]
