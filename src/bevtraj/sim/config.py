"""Frozen, validated configuration of the embedded driving world and its sensor rig.

Every invalid value is refused with a one-line ``ValueError`` when the config is built, i.e.
before any scene is generated.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from bevtraj.conventions import BEV_RANGE_M, BEV_SIZE, DT, FUTURE_STEPS, KEYFRAME_STRIDE, PAST_STEPS
from bevtraj.geometry import BEVGrid
from bevtraj.sim.parameters import (
    EGO_MIN_SPEED,
    EGO_ROUTE_EXTRA_M,
    EGO_ROUTE_SLACK,
    LABEL_JITTER_DEFAULT_M,
    MIN_VEHICLE_SPACING_M,
    SPEED_CLASSES,
)

LAYOUTS: tuple[str, ...] = ("road", "t_junction", "cross", "double", "roundabout")
"""Road-network templates: one curved road, a T junction, a 4-way junction, two linked junctions, and
a one-way (counter-clockwise) roundabout with 3 or 4 arms."""
ROUNDABOUT_RADIUS_LIMITS_M = (12.0, 30.0)
"""Allowed ring radii (ring lane centreline): smaller rings cannot turn a truck, larger ones leave
the map too little room for the arms."""


def _check(cond: bool, message: str) -> None:
    if not cond:
        raise ValueError(f"sim config: {message}")


def _check_range(name: str, value: tuple[float, float], low: float, high: float = math.inf) -> None:
    _check(
        len(value) == 2 and all(math.isfinite(v) for v in value),
        f"{name} must be a (min, max) pair of finite numbers, got {value}",
    )
    _check(value[0] <= value[1], f"{name} must have min <= max, got {value}")
    _check(low <= value[0] and value[1] <= high, f"{name} must lie in [{low}, {high}], got {value}")


@dataclass(frozen=True)
class SensorConfig:
    """The nuScenes-like rig on the ego: a spinning LiDAR and six surround pinhole cameras.

    Attributes:
        lidar: Render LiDAR sweeps.
        lidar_beams: Number of laser beams (vertical channels).
        lidar_elevation_deg: (lowest, highest) beam elevation in degrees.
        lidar_azimuth_res_deg: Horizontal angular step in degrees (360 / columns).
        lidar_sweeps: Sweeps aggregated per frame (the current one and the previous ones, 0.1 s apart).
        lidar_max_range_m: Returns beyond this range are dropped.
        lidar_height_m: Sensor height above the ground.
        lidar_dropout: Probability that a return is lost (rain adds to it).
        lidar_range_noise_m: Standard deviation of the range noise (rain adds to it).
        cameras: Render the six cameras.
        image_height: Image rows.
        image_width: Image columns.
        camera_far_m: Rays longer than this see the sky.
    """

    lidar: bool = True
    lidar_beams: int = 32
    lidar_elevation_deg: tuple[float, float] = (-30.67, 10.67)
    lidar_azimuth_res_deg: float = 0.5
    lidar_sweeps: int = 3
    lidar_max_range_m: float = 70.0
    lidar_height_m: float = 1.84
    lidar_dropout: float = 0.03
    lidar_range_noise_m: float = 0.02
    cameras: bool = True
    image_height: int = 64
    image_width: int = 112
    camera_far_m: float = 150.0

    def __post_init__(self) -> None:
        _check(1 <= self.lidar_beams <= 256, f"lidar_beams must be in 1..256, got {self.lidar_beams}")
        lo, hi = self.lidar_elevation_deg
        _check(-89 < lo < hi < 89, f"lidar_elevation_deg must satisfy -89 < low < high < 89, got {lo}, {hi}")
        _check(
            0.05 <= self.lidar_azimuth_res_deg <= 10,
            f"lidar_azimuth_res_deg must be in [0.05, 10], got {self.lidar_azimuth_res_deg}",
        )
        _check(1 <= self.lidar_sweeps <= 10, f"lidar_sweeps must be in 1..10, got {self.lidar_sweeps}")
        _check(self.lidar_max_range_m > 1, f"lidar_max_range_m must be > 1, got {self.lidar_max_range_m}")
        _check(
            0.5 <= self.lidar_height_m <= 5, f"lidar_height_m must be in [0.5, 5], got {self.lidar_height_m}"
        )
        _check(0 <= self.lidar_dropout < 1, f"lidar_dropout must be in [0, 1), got {self.lidar_dropout}")
        _check(
            0 <= self.lidar_range_noise_m <= 1,
            f"lidar_range_noise_m must be in [0, 1], got {self.lidar_range_noise_m}",
        )
        _check(8 <= self.image_height <= 900, f"image_height must be in 8..900, got {self.image_height}")
        _check(8 <= self.image_width <= 1600, f"image_width must be in 8..1600, got {self.image_width}")
        _check(self.camera_far_m > 5, f"camera_far_m must be > 5, got {self.camera_far_m}")

    @property
    def lidar_columns(self) -> int:
        return round(360.0 / self.lidar_azimuth_res_deg)


@dataclass(frozen=True)
class WorldConfig:
    """Procedural world, traffic and labels of one scene.

    Attributes:
        map_size_m: Side of the square mapped area where traffic lives (roads continue
            ``margin_m`` beyond it so sensors near the edge still see a world).
        margin_m: Extra world beyond the map on every side.
        raster_res_m: Resolution of the world's ground rasters (materials and labels).
        layouts: Road-network templates to draw from (see ``LAYOUTS``).
        p_roundabout: Share of scenes that are roundabouts when ``layouts`` holds ``"roundabout"``
            (drawn in place of a single-junction layout, so the other seeds keep their roads).
            0.08 since ``sim-7`` (was 0.18): every vehicle of a roundabout scene drives its ring
            and 9 m entry / exit arcs, so those scenes gave 70-74 % of the moving vehicles' steps
            turning faster than nuScenes-mini's |yaw rate| p90 (0.146 rad/s); the world's p90 was
            0.33 rad/s (``benchmarks/world_realism.py``, 24 demo scenes), now 0.19.
        roundabout_radius_m: (min, max) ring lane centreline radius, within
            ``ROUNDABOUT_RADIUS_LIMITS_M``.
        lanes_per_direction: (min, max) lanes per travel direction (1 or 2).
        lane_width_m: Lane width.
        curve_radius_m: (min, max) radius of curved road sections (centreline).
        p_curve: Share of the road pieces beyond a junction approach that are curves of
            ``curve_radius_m``; the others are straights or gentle bends of ``bend_radius_m``
            (0.25 again since ``sim-7``: ``sim-5`` had lowered it to 0.10 when roundabout scenes,
            almost all curve, kept 53-57 % of the steps near-straight against nuScenes-mini's 66 %;
            with fewer roundabouts 0.10 gave 74-78 % and 0.25 gives 66-68 %).
        bend_radius_m: (min, max) radius of the gentle bends of the straight pieces (at least
            ``curve_radius_m`` min).
        p_straight_bend: Share of the straight pieces that bend gently (the others are exactly straight).
        p_stop_sign: Share of plain junctions (not roundabouts) with stop signs on every arm.
        p_signal: Share of the other plain junctions with traffic lights (fixed-time, two phases);
            the rest give way by reservation (first come, first served).
        speed_class_shares: Shares of scenes whose roads are residential, urban or arterial (the
            desired speeds of their traffic and ego, see ``parameters.SPEED_CLASS_FACTORS``).
        sidewalk_width_m: Sidewalk width beyond the curb.
        num_vehicles: (min, max) moving vehicles at the start (the ego included).
        num_pedestrians: (min, max) pedestrians.
        num_cyclists: (min, max) cyclists.
        num_parked: (min, max) parked cars scattered along the curb (besides the rows).
        parking_occupancy: (min, max) share of the parking-strip slots taken by rows of parked
            vehicles; each scene draws its share uniformly.
        num_roadworks: (min, max) kerbside road-works zones (a row of cones or barriers in the
            parking strip, agents of type OTHER) besides a construction zone.
        crowd_median: Median number of extra pedestrians (walkers, groups, standing) per scene;
            each scene draws log-normally around it.
        p_crowded: Share of scenes with a crowd ``CROWD_BUSY_FACTOR`` times larger (busy downtown).
        spawn_rate_hz: Per entry lane, rate of new vehicles entering at the world edge.
        p_rain, p_night, p_construction, p_heavy_traffic: Probabilities of the scene conditions.
        num_steps: Scene length in 10 Hz steps.
        sensor_start: First step with sensors (needs a full past).
        sensor_stride: Steps between sensor frames.
        sensors: The sensor rig.
        bev_range_m: Half extent of the BEV label grid.
        bev_size: Cells per side of the BEV label grid.
        max_targets_per_step: Prediction targets per sensor step (besides the ego).
        include_ego_target: Whether the ego is also a prediction target.
        min_target_displacement_m: A target must move at least this far over its past + future.
        visibility_labels: Annotate an agent only at the steps where the ego's LiDAR would hit its
            box (within range, not hidden behind buildings, walls or other agents), kept through
            brief occlusions, as nuScenes labels only what its sensors saw (see
            :mod:`bevtraj.sim.visibility`); off: every agent is annotated wherever it exists.
        keyframe_labels: nuScenes-style 2 Hz labels: ground truth only at every 5th step (aligned
            to the sensor frames), linearly interpolated in between, as ScenarioNet converts
            nuScenes (for sim-to-real studies); ``Scene.keyframe`` marks the annotated steps.
        label_jitter_m: Hand-annotation error of the labelled box centres (m): at every 2 Hz
            keyframe each moving agent's label is offset by a heavy-tailed random error whose core
            std along the heading is this for a 4.5 m car, linearly interpolated in between
            (:func:`bevtraj.sim.visibility.label_jitter`); 0 turns it off (labels = true poses).
            The default is calibrated on nuScenes-mini with ``benchmarks/world_realism.py``.
    """

    map_size_m: float = 200.0
    margin_m: float = 60.0
    raster_res_m: float = 0.2
    layouts: tuple[str, ...] = LAYOUTS
    p_roundabout: float = 0.08
    roundabout_radius_m: tuple[float, float] = (12.0, 25.0)
    lanes_per_direction: tuple[int, int] = (1, 2)
    lane_width_m: float = 3.5
    curve_radius_m: tuple[float, float] = (25.0, 150.0)
    p_curve: float = 0.25
    bend_radius_m: tuple[float, float] = (600.0, 3000.0)
    p_straight_bend: float = 0.5
    p_stop_sign: float = 0.1
    p_signal: float = 0.3
    speed_class_shares: tuple[float, float, float] = (0.3, 0.4, 0.3)
    sidewalk_width_m: float = 2.5
    num_vehicles: tuple[int, int] = (14, 30)
    num_pedestrians: tuple[int, int] = (4, 12)
    num_cyclists: tuple[int, int] = (1, 5)
    num_parked: tuple[int, int] = (0, 8)
    parking_occupancy: tuple[float, float] = (0.65, 1.0)
    num_roadworks: tuple[int, int] = (2, 10)
    crowd_median: float = 6.5
    p_crowded: float = 0.25
    spawn_rate_hz: float = 0.2
    p_rain: float = 0.2
    p_night: float = 0.2
    p_construction: float = 0.4
    p_heavy_traffic: float = 0.2
    num_steps: int = 200
    sensor_start: int = PAST_STEPS - 1
    sensor_stride: int = 10
    sensors: SensorConfig = field(default_factory=SensorConfig)
    bev_range_m: float = BEV_RANGE_M
    bev_size: int = BEV_SIZE
    max_targets_per_step: int = 4
    include_ego_target: bool = True
    min_target_displacement_m: float = 3.0
    visibility_labels: bool = True
    keyframe_labels: bool = False
    label_jitter_m: float = LABEL_JITTER_DEFAULT_M

    def __post_init__(self) -> None:
        _check(
            50 <= self.map_size_m <= 1000, f"map_size_m must be in [50, 1000] metres, got {self.map_size_m}"
        )
        _check(0 <= self.margin_m <= 200, f"margin_m must be in [0, 200], got {self.margin_m}")
        _check(
            0.05 <= self.raster_res_m <= 0.5, f"raster_res_m must be in [0.05, 0.5], got {self.raster_res_m}"
        )
        cells = (self.map_size_m + 2 * self.margin_m) / self.raster_res_m
        _check(cells <= 8000, f"world raster would be {cells:.0f} cells wide (> 8000); raise raster_res_m")
        _check(len(self.layouts) > 0, "layouts must name at least one layout")
        unknown = sorted(set(self.layouts) - set(LAYOUTS))
        _check(not unknown, f"unknown layouts {unknown}; known: {', '.join(LAYOUTS)}")
        _check(0 <= self.p_roundabout <= 1, f"p_roundabout must be in [0, 1], got {self.p_roundabout}")
        _check_range("roundabout_radius_m", self.roundabout_radius_m, *ROUNDABOUT_RADIUS_LIMITS_M)
        lo, hi = self.lanes_per_direction
        _check(
            isinstance(lo, int) and isinstance(hi, int) and 1 <= lo <= hi <= 2,
            f"lanes_per_direction must be a (min, max) pair within 1..2, got {self.lanes_per_direction}",
        )
        _check(2.5 <= self.lane_width_m <= 5, f"lane_width_m must be in [2.5, 5], got {self.lane_width_m}")
        _check(
            1 <= self.sidewalk_width_m <= 6,
            f"sidewalk_width_m must be in [1, 6], got {self.sidewalk_width_m}",
        )
        _check_range("curve_radius_m", self.curve_radius_m, 0.0)
        road_half = self.max_road_half_width_m
        _check(
            self.curve_radius_m[0] >= road_half + self.sidewalk_width_m + 5,
            f"curve_radius_m min {self.curve_radius_m[0]} is impossible: a road "
            f"{2 * road_half:.1f} m wide needs a centreline radius >= "
            f"{road_half + self.sidewalk_width_m + 5:.1f} m",
        )
        _check(
            self.curve_radius_m[1] <= 10 * self.map_size_m,
            f"curve_radius_m max {self.curve_radius_m[1]} is far larger than the map ({self.map_size_m} m)",
        )
        _check(0 <= self.p_curve <= 1, f"p_curve must be a probability in [0, 1], got {self.p_curve}")
        _check_range("bend_radius_m", self.bend_radius_m, self.curve_radius_m[0], 1e5)
        _check(
            0 <= self.p_straight_bend <= 1,
            f"p_straight_bend must be a probability in [0, 1], got {self.p_straight_bend}",
        )
        for name in ("p_stop_sign", "p_signal"):
            p = getattr(self, name)
            _check(0 <= p <= 1, f"{name} must be a probability in [0, 1], got {p}")
        shares = self.speed_class_shares
        _check(
            len(shares) == len(SPEED_CLASSES)
            and all(math.isfinite(p) and p >= 0 for p in shares)
            and abs(sum(shares) - 1) < 1e-6,
            f"speed_class_shares must be {len(SPEED_CLASSES)} shares >= 0 summing to 1 "
            f"({', '.join(SPEED_CLASSES)}), got {shares}",
        )
        for name in ("num_vehicles", "num_pedestrians", "num_cyclists", "num_parked"):
            value = getattr(self, name)
            _check(
                len(value) == 2 and all(isinstance(v, int) for v in value),
                f"{name} must be a (min, max) pair of ints, got {value}",
            )
            _check_range(name, value, 0)
        _check(self.num_vehicles[0] >= 1, f"num_vehicles min must be >= 1 (the ego), got {self.num_vehicles}")
        capacity = self.vehicle_capacity
        _check(
            self.num_vehicles[1] <= capacity,
            f"num_vehicles max {self.num_vehicles[1]} does not fit: the smallest road network of this "
            f"config holds at most {capacity} vehicles",
        )
        _check(
            self.num_parked[1] <= capacity // 2,
            f"num_parked max {self.num_parked[1]} does not fit along the curbs (at most {capacity // 2})",
        )
        _check_range("parking_occupancy", self.parking_occupancy, 0.0, 1.0)
        _check(
            len(self.num_roadworks) == 2 and all(isinstance(v, int) for v in self.num_roadworks),
            f"num_roadworks must be a (min, max) pair of ints, got {self.num_roadworks}",
        )
        _check_range("num_roadworks", self.num_roadworks, 0, 50)
        _check(
            math.isfinite(self.crowd_median) and 0 <= self.crowd_median <= 100,
            f"crowd_median must be in [0, 100], got {self.crowd_median}",
        )
        walk = int(4 * (self.map_size_m + 2 * self.margin_m) / 1.0)
        _check(
            self.num_pedestrians[1] + self.num_cyclists[1] <= walk,
            f"num_pedestrians + num_cyclists max ({self.num_pedestrians[1] + self.num_cyclists[1]}) "
            f"exceeds the sidewalk capacity {walk}",
        )
        _check(0 <= self.spawn_rate_hz <= 2, f"spawn_rate_hz must be in [0, 2], got {self.spawn_rate_hz}")
        for name in ("p_rain", "p_night", "p_construction", "p_heavy_traffic", "p_crowded"):
            p = getattr(self, name)
            _check(0 <= p <= 1, f"{name} must be a probability in [0, 1], got {p}")
        need = self.sensor_start + FUTURE_STEPS + 1
        _check(
            isinstance(self.num_steps, int) and self.num_steps >= need,
            f"num_steps must be an int >= sensor_start + {FUTURE_STEPS} + 1 = {need}, got {self.num_steps}",
        )
        _check(self.num_steps <= 2000, f"num_steps must be <= 2000, got {self.num_steps}")
        _check(
            self.sensor_start >= PAST_STEPS - 1,
            f"sensor_start must be >= {PAST_STEPS - 1} (a full past), got {self.sensor_start}",
        )
        _check(self.sensor_stride >= 1, f"sensor_stride must be >= 1, got {self.sensor_stride}")
        _check(
            self.sensor_start >= self.sensors.lidar_sweeps - 1,
            "sensor_start must leave room for the LiDAR sweeps before it",
        )
        _check(self.bev_range_m > 0, f"bev_range_m must be > 0, got {self.bev_range_m}")
        _check(8 <= self.bev_size <= 1024, f"bev_size must be in 8..1024, got {self.bev_size}")
        _check(
            0 <= self.max_targets_per_step <= 64,
            f"max_targets_per_step must be in 0..64, got {self.max_targets_per_step}",
        )
        _check(self.min_target_displacement_m >= 0, "min_target_displacement_m must be >= 0")
        for name in ("visibility_labels", "keyframe_labels"):
            _check(
                isinstance(getattr(self, name), bool), f"{name} must be a bool, got {getattr(self, name)!r}"
            )
        jitter = self.label_jitter_m
        _check(
            not isinstance(jitter, bool) and isinstance(jitter, int | float) and math.isfinite(jitter),
            f"label_jitter_m must be a finite number, got {jitter!r}",
        )
        _check(0 <= jitter <= 1, f"label_jitter_m must be in [0, 1] metres (0 = off), got {jitter}")
        _check(
            not self.keyframe_labels or self.sensor_stride % KEYFRAME_STRIDE == 0,
            f"keyframe_labels needs sensor_stride a multiple of {KEYFRAME_STRIDE} (sensor frames on "
            f"keyframes), got {self.sensor_stride}",
        )

    @property
    def max_road_half_width_m(self) -> float:
        """Half width of the widest road: lanes plus a parking strip."""
        return self.lanes_per_direction[1] * self.lane_width_m + PARKING_WIDTH_M

    @property
    def vehicle_capacity(self) -> int:
        """Vehicles that fit bumper to bumper on the smallest network (one straight two-way road)."""
        length = self.map_size_m + 2 * self.margin_m
        return int(2 * self.lanes_per_direction[0] * length / MIN_VEHICLE_SPACING_M)

    @property
    def bev_grid(self) -> BEVGrid:
        return BEVGrid(range_m=self.bev_range_m, size=self.bev_size)

    @property
    def world_half_m(self) -> float:
        """Half extent of the simulated world (map plus margin)."""
        return self.map_size_m / 2 + self.margin_m

    @property
    def ego_half_m(self) -> float:
        """Half side of the central square the ego starts in (well inside the map)."""
        return self.map_size_m / 2 - 10.0

    @property
    def ego_route_min_m(self) -> float:
        """Route length ahead of the slowest possible ego (it must stay in the world all scene)."""
        return EGO_MIN_SPEED * self.num_steps * DT * EGO_ROUTE_SLACK + EGO_ROUTE_EXTRA_M

    def sensor_steps(self) -> tuple[int, ...]:
        """Scene steps with sensors: every ``sensor_stride`` from ``sensor_start`` to T - 61."""
        return tuple(range(self.sensor_start, self.num_steps - FUTURE_STEPS, self.sensor_stride))

    def fingerprint(self) -> str:
        """Short hash of every field: the cache folder of scenes generated with this config."""
        blob = json.dumps(asdict(self), sort_keys=True, default=str).encode()
        return hashlib.sha256(blob + GENERATOR_VERSION.encode()).hexdigest()[:12]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(values: dict[str, Any]) -> WorldConfig:
        """Build from a (possibly partial, possibly nested) mapping; unknown keys are refused."""
        known = {f.name for f in fields(WorldConfig)}
        unknown = sorted(set(values) - known)
        _check(not unknown, f"unknown WorldConfig keys {unknown}")
        kwargs = dict(values)
        if isinstance(kwargs.get("sensors"), dict):
            sknown = {f.name for f in fields(SensorConfig)}
            sunknown = sorted(set(kwargs["sensors"]) - sknown)
            _check(not sunknown, f"unknown SensorConfig keys {sunknown}")
            kwargs["sensors"] = SensorConfig(**_tuples(kwargs["sensors"]))
        return WorldConfig(**_tuples(kwargs))

    @staticmethod
    def preset(name: str) -> WorldConfig:
        """Named configs (see ``PRESETS``).

        ``default``; ``demo``: cheap sensors for the CPU demo (1 degree LiDAR azimuth, 2 sweeps,
        112 x 64 cameras, a sensor frame every 2 s); ``realistic``: a nuScenes-like rig (32 beams,
        0.33 degree azimuth as nuScenes' HDL-32E at 20 Hz, 5 sweeps (0.5 s, as nuScenes' usual 10
        sweeps at 20 Hz), 100 m range, 1600 x 900 cameras; about 30 s per sensor frame on one
        CPU core, minutes per scene);
        ``tiny``: small scenes for the tests.
        """
        if name == "default":
            return WorldConfig()
        if name == "demo":
            return WorldConfig(
                sensor_stride=20,
                sensors=SensorConfig(lidar_azimuth_res_deg=1.0, lidar_sweeps=2),
            )
        if name == "realistic":
            return WorldConfig(
                sensors=SensorConfig(
                    lidar_azimuth_res_deg=REALISTIC_AZIMUTH_RES_DEG,
                    lidar_sweeps=5,
                    lidar_max_range_m=100.0,
                    image_height=900,
                    image_width=1600,
                ),
            )
        if name == "tiny":
            return WorldConfig(
                num_steps=PAST_STEPS + FUTURE_STEPS + 10,
                sensor_stride=10,
                num_vehicles=(6, 10),
                num_pedestrians=(2, 4),
                sensors=SensorConfig(
                    lidar_beams=16, lidar_azimuth_res_deg=2.0, lidar_sweeps=2, image_height=32, image_width=56
                ),
            )
        raise ValueError(f"sim config: unknown preset {name!r}; known: {', '.join(PRESETS)}")

    def with_updates(self, **changes: Any) -> WorldConfig:
        return replace(self, **changes)


PRESETS: tuple[str, ...] = ("default", "demo", "realistic", "tiny")
"""Names :meth:`WorldConfig.preset` knows."""

REALISTIC_AZIMUTH_RES_DEG = 0.33
"""Horizontal step of the ``realistic`` LiDAR: nuScenes' HDL-32E fires each laser about 21,700
times a second and spins at 20 Hz, about 1,085 columns (0.33 deg) and 34,700 rays per sweep, the
point count of a real nuScenes sweep (0.2 deg would give 1.8 times as many points)."""

PARKING_WIDTH_M = 2.4
"""Asphalt strip between the outer lane and the curb (parked cars stand there)."""

GENERATOR_VERSION = "sim-7"
"""Bumped whenever generation changes, so stale caches are never reused."""


def _tuples(values: dict[str, Any]) -> dict[str, Any]:
    # YAML / JSON give lists where the dataclasses want tuples.
    return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
