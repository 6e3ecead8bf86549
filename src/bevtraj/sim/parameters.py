"""Tunables of the embedded world's traffic, in one place: driver model, routes, junctions,
roundabouts, lane changes, agent sizes and speeds, placement and spawning, labels, pedestrians.

These are constants of the generator (``config.GENERATOR_VERSION`` is bumped when one changes);
the per-scene user settings (counts, rates, probabilities) are fields of ``config.WorldConfig``.
"""

from __future__ import annotations

import numpy as np

# Driver model (IDM car following with curvature speed limits).
A_LAT = 2.2
"""Comfortable lateral acceleration (m/s^2): the curvature speed limit."""
B_COMF = 2.0
"""Comfortable braking (m/s^2)."""
A_MIN = -8.0
"""Hardest braking (m/s^2)."""
JERK = 12.0
"""Jerk bound (m/s^3); twice that while braking harder than 3 m/s^2."""
S0 = 2.5
"""IDM stand-still gap (m)."""
HEADWAY = 1.3
"""IDM time headway (s)."""
LOOK = np.arange(-24.0, 66.0, 2.0)
"""Path samples around a vehicle (m along its route) searched for leaders and lane-change gaps."""

# Routes and lane changes.
ROUTE_STEP = 0.5
"""Sampling step of every route (m)."""
CHANGE_ROOM_M = 45.0
"""Lane left before a junction for a comfortable lane change onto a turn lane."""
MIN_CHANGE_ROOM_M = 36.0
"""The least a lane change needs: 5 m run-up, 5 m to start, 25 m to end, slack."""
ROUTE_TRIES = 4
"""Random walks tried from one placement before the spot is given up."""
MIN_ROUTE_M = 10.0
"""Shortest route a placed vehicle may get."""

# Roundabouts.
EXIT_ROOM_M = 16.0
"""A ring exit closer than this to a crosswalk makes vehicles wait on the ring."""
RING_HEADWAY = 2.0
"""Seconds a ring vehicle must stay behind an entering one once it has merged."""

# Vehicles and cyclists.
VEHICLE_CLASSES = {  # (probability, length, width, height ranges (m), desired speed range (m/s))
    "car": (0.62, (4.0, 5.0), (1.75, 1.95), (1.4, 1.65), (9.0, 13.5)),
    "van": (0.26, (4.7, 5.6), (1.9, 2.1), (1.8, 2.3), (8.5, 12.5)),
    "truck": (0.12, (8.0, 11.0), (2.4, 2.55), (3.0, 3.6), (7.5, 11.0)),
}
"""Vehicle classes of the traffic."""
A_MAX_TRUCK = 1.2
"""IDM maximum acceleration of a truck (m/s^2)."""
A_MAX_VEHICLE = 2.0
"""IDM maximum acceleration of a car or van, the ego included (m/s^2)."""
START_SPEED_FRACTION = (0.7, 1.0)
"""A placed vehicle starts at this fraction (drawn) of its desired or advisory speed."""
CYCLIST_SIZE_M = (1.8, 0.7, 1.7)
"""Length, width, height of a cyclist."""
CYCLIST_SPEED = (4, 6.5)
"""Desired speed range of a cyclist (m/s)."""
CYCLIST_A_MAX = 1.2
"""IDM maximum acceleration of a cyclist (m/s^2)."""
PARKED_HEIGHT_M = (1.45, 1.7)
"""Height range of a parked car (its footprint comes from the scenery)."""
HEAVY_VEHICLE_FACTOR = 1.7
"""Heavy traffic multiplies the vehicle count by this (within the network's capacity)."""
HEAVY_SPAWN_FACTOR = 1.6
"""Heavy traffic multiplies the spawn rate by this."""
PLACEMENT_TRIES_PER_AGENT = 40
"""Random spots tried per vehicle or cyclist to place before the count is left short."""
CLEARANCE_M = 9.0
"""Free space a placed or spawned vehicle needs to every live vehicle, beyond both half lengths."""
SPAWN_LENGTH_M = 12.0
"""Length reserved for a vehicle spawned at the world edge."""

# The ego.
EGO_MIN_SPEED = 5.0
"""The slowest desired speed an ego may get (m/s) to stay on a short route for the whole scene."""
EGO_ROUTE_SLACK = 1.05
EGO_ROUTE_EXTRA_M = 15.0
"""An ego with desired speed v needs a route of ``v * duration * EGO_ROUTE_SLACK + EGO_ROUTE_EXTRA_M``."""
EGO_SIZE_M = ((4.4, 4.9), (1.8, 1.95), (1.5, 1.7))
"""Length, width and height ranges of the ego car."""
EGO_SPEED = (8, 12)
"""Desired speed range of the ego (m/s), lowered when its route is short."""
EGO_PLACEMENT_TRIES = 60
"""Random spots tried for the ego before every spot in the ego square is tried."""
EGO_FALLBACK_TRIES = 80
"""Spots of the ego square tried (in random order) when the random draws failed."""
P_EGO_TOWARDS_JUNCTION = 0.8
"""Share of ego draws that refuse a lane not heading for a junction (when the layout has one)."""
EGO_JUNCTION_DISTANCE_M = (30, 90)
"""Distance range before the junction where an ego heading for one starts."""
MIN_VEHICLE_SPACING_M = 12.0
"""Bumper-to-bumper space a spawned vehicle needs (longest vehicle + stand-still gap)."""

# Labels (which agents are annotated: visibility from the ego's LiDAR, see ``visibility``).
VIS_AZIMUTH_BIN_DEG = 0.25
"""Azimuth bin of the polar occlusion buffer (degrees): a box narrower than this may fall between bins."""
VIS_MAX_OCCLUDER_BOTTOM_M = 0.5
"""Boxes whose bottom is higher than this (tree canopies) occlude nothing."""
VIS_MIN_RETURNS = 8
"""An agent is visible at a step with at least this many LiDAR returns (beam x azimuth bin) on its
box: the ideal caster has no dropout, weak returns or beam divergence, and annotators need a few
points to place a box. With ``VIS_GAP_STEPS`` tuned on 12 demo scenes (world ``sim-4``) to
nuScenes-mini's full 2 s pasts, full 6 s futures, track completeness and whole-log tracks (within
3 pp each); retune when the world's agents change."""
VIS_GAP_STEPS = 6
"""Annotators keep a track through an occlusion of at most this many 10 Hz steps."""

# Pedestrians.
PED_SIZE_M = ((0.5, 0.7), (0.5, 0.7), (1.55, 1.9))
"""Length, width and height ranges of a pedestrian."""
PED_SPEED = (0.9, 1.6)
"""Walking speed range (m/s)."""
PED_PATH_STEP_M = 0.25
"""Sampling step of pedestrian paths."""
P_PED_CROSSES = 0.5
"""Share of pedestrian walks on an arm with a junction that cross at its crosswalk."""
PED_CROSSING_WALK_M = (6, 25)
"""Sidewalk stretch walked before a crossing."""
PED_SIDEWALK_WALK_M = (20, 45)
"""Length range of a walk along the sidewalk without crossing."""
PED_YIELD_DECEL = 3.0
"""A pedestrian steps onto a crosswalk only if every vehicle bound for it can stop at this (m/s^2)."""
