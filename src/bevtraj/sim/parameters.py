"""Tunables of the embedded world's traffic, in one place: driver model, routes, junctions,
roundabouts, lane changes, agent sizes and speeds, placement and spawning, labels, pedestrians.

These are constants of the generator (``config.GENERATOR_VERSION`` is bumped when one changes);
the per-scene user settings (counts, rates, probabilities) are fields of ``config.WorldConfig``.
"""

from __future__ import annotations

import numpy as np

# Driver model (IDM car following with curvature speed limits).
A_LAT = 1.5
"""Comfortable lateral acceleration (m/s^2): the curvature speed limit. 1.5 since ``sim-7`` (was
2.2): nuScenes-mini's vehicles turn slower for their curvature (|yaw rate| / |curvature| at the
p99s: 3.9 m/s, 1.6 m/s^2 at that radius; the world's 4.8 m/s, 2.6 m/s^2). With ``sim-7``'s fewer
roundabouts, 2.2 gave nuScenes-mini's |yaw rate| p90 at a |curvature| p90 of 0.018 1/m against
its 0.029 (turns too fast for their radius); 1.5 gives 0.034 (24 demo scenes), 0.021 (72)."""
B_COMF = 2.0
"""Comfortable braking (m/s^2) the routes and junctions plan with (advisory speeds, start speeds,
when to ask for a junction); each driver's own IDM braking is drawn from ``DRIVER_B_COMF``."""
A_MIN = -8.0
"""Hardest braking (m/s^2)."""
JERK = 12.0
"""Jerk bound (m/s^3); twice that while braking harder than 3 m/s^2."""
S0 = 2.5
"""IDM stand-still gap (m)."""
HEADWAY = 1.3
"""IDM time headway (s)."""
DRIVER_A_MAX = {"car": (1.5, 3.5), "van": (1.3, 2.8), "truck": (0.8, 1.5)}
"""IDM maximum acceleration range (m/s^2) of a driver, per vehicle class (drawn uniformly: from a
laden truck to a brisk car; a mid-size car does 0-50 km/h in about 5-8 s)."""
DRIVER_B_COMF = (2.0, 4.5)
"""IDM comfortable braking range (m/s^2) of a driver (calm to brisk; emergency braking is ``A_MIN``).
``sim-5`` raised it from 1.5-3.5: the braking p99 over 1 s differences was 2.2 m/s^2 against
nuScenes-mini's 3.2 (``benchmarks/world_realism.py``, 48 demo scenes), now 2.5."""
SPEED_WANDER = 0.1
"""Standard deviation of a driver's slowly wandering desired-speed factor (humans do not hold a
constant speed); clipped to ``1 +- 2.5`` of it, and never above 1 for the ego (its route is sized
for its desired speed)."""
SPEED_WANDER_S = 4.0
"""Time constant (s) of the wandering desired speed (an Ornstein-Uhlenbeck process)."""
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
STRAIGHT_WEIGHT = 3.0
"""A junction connector that goes straight on is chosen this many times as often as a turn (most
traffic on a through road stays on it)."""

# Traffic signals (fixed-time, two phases: the arms of one road axis, then the crossing ones).
SIGNAL_GREEN_S = (10.0, 25.0)
"""Green time range of a phase (drawn per junction and phase)."""
SIGNAL_AMBER_S = 3.0
"""Amber time: a vehicle that can stop at ``SIGNAL_STOP_DECEL`` stops, the others go on."""
SIGNAL_ALL_RED_S = 2.0
"""All-red clearance between the phases."""
SIGNAL_STOP_DECEL = 3.5
"""Deceleration (m/s^2) a vehicle needs to stop at the line at most for amber to stop it (after a
0.4 s reaction at its speed and 1 m of slack); braking hard at amber is common."""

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
"""Vehicle classes of the traffic; the desired speeds are those of an ``urban`` road and are scaled
by the scene's ``SPEED_CLASS_FACTORS``."""
SPEED_CLASSES = ("residential", "urban", "arterial")
"""Road speed classes a scene is drawn from (shares: ``WorldConfig.speed_class_shares``)."""
SPEED_CLASS_FACTORS = (0.7, 1.0, 1.4)
"""Desired speed factor of each speed class (vehicles and the ego, not cyclists): an arterial car
wants 12.6-18.9 m/s (45-68 km/h), a residential one 6.3-9.5 m/s."""
A_MAX_VEHICLE = 2.0
"""IDM maximum acceleration of the ego (m/s^2); other vehicles draw theirs from ``DRIVER_A_MAX``."""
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
"""Desired speed range of the ego (m/s) on an urban road, scaled by the scene's speed class factor
and lowered when its route is short."""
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
VIS_MIN_RETURNS = 2
"""An agent is visible at a step with at least this many LiDAR returns (beam x azimuth bin) on its
box (nuScenes annotated boxes with LiDAR points; the ideal caster has no dropout or weak returns, so
two rather than one). With ``VIS_GAP_STEPS`` tuned on 12 demo scenes of the populated world
(``sim-4``: parked rows, crowds, road works) to nuScenes-mini's full 2 s pasts, full 6 s futures,
track completeness and whole-log tracks (the gap retuned for ``sim-5``); retune when the world's
agents change."""
VIS_MIN_VEHICLE_TRACK_RETURNS = 20
"""A vehicle is labelled at all only when at some step the LiDAR put at least this many returns on its
box (``sim-6``): nuScenes' annotators label a box "as long as you can be reasonably sure you know the
location and shape", which a car's length, width and heading need an outline of points for, so far or
mostly hidden cars with a few returns in every sweep go unlabelled (pedestrians, cyclists, cones and
barriers are small, of known shape, and keep the per-step rule alone). On the 24 demo scenes of
``benchmarks/world_realism.py`` the never-moving vehicle tracks fell from 75.3 % to 67.7 % against
nuScenes-mini's 65.5 % (71.9 to 64.6 % on seeds 24-47; 16 returns gave 69.0 %, 20-30 all 67.6-67.8 %),
with full 2 s pasts 91.6 % against 88.8 % (91.5 before) and every other row as before; a minimum
per step that grows with range (2 + 0.5-2 per m beyond 30-40 m) cut full 6 s futures to 50-55 %
against 65 % and left the share at 72-73 %, and one rule for every type removed too many
pedestrians (track completeness +5 pp)."""
VIS_GAP_STEPS = 30
"""Annotators keep a track through an occlusion of at most this many 10 Hz steps (3 s; ``sim-5``,
from 2 s: on 48 demo scenes of the straighter roads the full 6 s futures near the ego were 60 %
against nuScenes-mini's 65 %, now 62 %, with full 2 s pasts 90 % against 89 %)."""

# Label jitter (the hand-annotation error of nuScenes' 2 Hz boxes, see ``visibility.label_jitter``).
LABEL_JITTER_DEFAULT_M = 0.040
"""Default ``WorldConfig.label_jitter_m``: core std along the heading of a 4.5 m car (m).

Calibrated with ``benchmarks/world_realism.py`` on the demo's 80 train scenes of world ``sim-7``
against nuScenes-mini (sim / real, gap): |jerk| p50 1.57 / 2.24 m/s³ (-29.9 %; 0.36 without jitter)
and |longitudinal acceleration| p50 0.77 / 0.59 m/s² (+30.1 %; 0.45 without) are the two rows the
core trades against each other, and 0.040 puts both at the 30 % edge (0.041: -28 / +31 %, 0.045:
-23 / +36 %): nuScenes' |acceleration| p50 is about what its annotation noise alone gives, while
the world's own accelerations already reach 0.45 m/s² at p50, so no core meets both with margin.
The other rows it moves: |acceleration| p90 2.67 / 2.97 (-10 %; -41 % without), acceleration /
braking p99 5.42 / 6.41 (-15 %) and 5.90 / 6.63 (-11 %) (-64 / -60 % without), |jerk| p90 / p99
-19 / -11 % (-87 % without), constant-velocity error at 1 / 3 / 6 s +9 / +13 / +12 % ("without":
world ``sim-6``, the same scenes without jitter and before ``sim-7``'s traffic changes). On 24 scenes
(seeds 0..23, world ``sim-6``) cores of 0.05 (wide 11 x) and 0.07 (wide 8 x, lateral 0.4) and one
growing with range from the ego were worse."""
LABEL_JITTER_OUTLIER_SHARE = 0.1
"""Share of keyframe boxes whose centre error is drawn from the wide component of the mixture."""
LABEL_JITTER_OUTLIER_SCALE = 12.0
"""Standard deviation of the wide component, in units of the core one (``WorldConfig.label_jitter_m``).
On nuScenes-mini's moving vehicles the |second difference| of the 2 Hz box centres along the heading
has p50 / p90 / p99 of 0.13 / 0.76 / 2.16 m (p90 / p50 = 5.7, p99 / p50 = 16; a Gaussian gives 2.4
and 3.8, a Laplace 2.8 and 5.1, Student-t with 3 dof 2.8 and 6.3); third differences of this mixture
(10 % at 8 sigma) give 4.3 and 11.9 against the real |jerk|'s 4.4 and 12.4; 12 sigma with a smaller
core (``LABEL_JITTER_DEFAULT_M``) keeps the wide std at 0.54 m and the p99 rows on nuScenes'."""
LABEL_JITTER_LATERAL = 0.3
"""Across-heading error std as a share of the along-heading one (nuScenes-mini's moving vehicles:
|second difference| across the heading is 0.28-0.45 of the along-heading one at p50 / p90 / p99)."""
LABEL_JITTER_FULL_SPEED = 2.0
"""m/s: the error grows linearly with the agent's true speed up to this, so standing agents keep
their box (nuScenes' parked cars: |second difference| p50 exactly 0 m, p90 0.03 m; moving ones
0.13 / 0.76 m, the same at 2-5 m/s as above 10 m/s)."""
LABEL_JITTER_REF_SIZE_M = (4.5, 1.9)
"""Length, width of the box whose error std is ``WorldConfig.label_jitter_m`` (along) and
``LABEL_JITTER_LATERAL`` times that (across); other boxes scale with the square root of their length
and width (a longer box is harder to place along its length)."""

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

# Population: parked rows, kerbside road works, crowds, parked two-wheelers (issue 13).
PARKING_SLOT_M = 6.0
"""Spacing of the parking slots along a parking strip (m along the road centreline)."""
PARKED_ROW_SLOTS = 7.0
"""Mean length of a row of parked cars (slots): occupancy along a curb is a two-state Markov chain."""
PARKED_GAP_M = 0.5
"""Least bumper-to-bumper gap between two parked vehicles (inner curbs of curves shorten slots)."""
PARKED_ROW_REACH_M = 20.0
"""Rows of parked vehicles stand at most this far beyond the map (|x|, |y| <= map / 2 + this)."""
PARKED_CLASSES = {  # (probability, AgentType code, length, width, height ranges (m))
    "car": (0.77, 0, (3.9, 4.9), (1.72, 1.92), (1.4, 1.65)),
    "van": (0.14, 0, (4.8, 5.5), (1.9, 2.05), (1.8, 2.3)),
    "two-wheeler": (0.09, 2, (1.8, 2.2), (0.6, 0.85), (1.1, 1.4)),
}
"""What stands in a parking slot: cars, delivery vans, parked motorcycles and bicycles (CYCLIST)."""
ROADWORK_LENGTH_M = (12.0, 60.0)
"""Length range of a kerbside road-works zone in the parking strip."""
CONE_SPACING_M = (1.0, 2.5)
"""Spacing range of the cones of a kerbside zone."""
P_BARRIER_ROW = 0.45
"""Share of kerbside zones that are a row of barriers instead of cones."""
CONE_SIZE_M = (0.36, 0.36, 0.7)
"""Length, width, height of a traffic cone."""
BARRIER_SIZE_M = ((1.2, 2.0), (0.35, 0.5), (0.9, 1.1))
"""Length, width, height ranges of a road barrier."""
BARRIER_GAP_M = (0.1, 0.6)
"""Gap range between neighbouring barriers of a row."""
CROWD_SIGMA = 0.6
"""Log-normal sigma of a scene's crowd size around ``WorldConfig.crowd_median``."""
CROWD_BUSY_FACTOR = 11.0
"""A crowded scene (``WorldConfig.p_crowded``) has this many times the crowd: the heavy tail of
nuScenes' busy downtown scenes (per-frame p90 three times the mean), which a log-normal alone
cannot give."""
P_CROWD_ON_EGO_PATH = 0.5
"""Share of the crowd placed along the sidewalks of the ego's own drive (the busy street it is on);
the rest anywhere along the arms."""
CROWD_MAX = 250
"""Largest crowd of one scene."""
P_CROWD_STANDING = 0.3
"""Share of crowd pedestrians that stand (waiting, chatting) all scene; the rest walk."""
P_CROWD_GROUP = 0.4
"""Share of crowd walkers that walk in a group of two or three."""
CROWD_WALK_M = (30.0, 80.0)
"""Sidewalk stretch a crowd walker walks (long enough to stay all scene)."""
CROWD_NEAR_CROSSWALK = 0.35
"""Share of standing pedestrians that wait near a crosswalk (the rest stand anywhere on a sidewalk)."""
CROWD_JUNCTION_CLEAR_M = 6.0
"""Crowd pedestrians keep this far (m along the arm) from an arm's junction end (its corners lie on
the other roads' ground)."""
