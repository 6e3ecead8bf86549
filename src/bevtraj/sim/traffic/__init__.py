"""Traffic at 10 Hz on the lane graph: vehicles and cyclists with IDM car following, curvature
speed limits, junction reservations (stop / yield), roundabout entry by gap acceptance against the
ring traffic, lane changes with gap acceptance, construction closures; pedestrians on sidewalks and
crosswalks (vehicles yield to them); parked cars.

A Python loop runs over time steps and agents; every per-step geometric query (route samples
around each vehicle, who is in whose path, vehicle poses) is one vectorised numpy expression over
all agents (routes live in one ``RouteBank`` array).

Modules: ``routes`` (walks through the lane graph), ``junctions`` (conflicts, reservations,
roundabout gaps), ``vehicles`` (vehicle state and one step of driving), ``pedestrians``,
``recorder`` (the tracks) and ``simulate`` (placing agents and running the scene); the tunables
are in :mod:`bevtraj.sim.parameters`.
"""

from bevtraj.sim.traffic.recorder import Tracks
from bevtraj.sim.traffic.simulate import simulate

__all__ = ["Tracks", "simulate"]
