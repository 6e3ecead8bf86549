"""How realistic is the embedded world? Its statistics beside nuScenes-mini's, as a Markdown table.

Sim: ``--scenes`` scenes of the ``--preset`` world config (default ``demo``, what ``bevtraj demo``
trains on; ``realistic`` for the nuScenes-like sensor rig, slow: use few scenes; train-split seeds
0..N-1; by default the demo's 80 train scenes: the statistics of 24 scenes swing with how many of
them happen to be roundabouts, 8 on seeds 0..23 against the nominal share of 18 %), generated into
``--out`` (kept) or a temporary folder. Real: the 10 nuScenes v1.0-mini scenes as ScenarioNet
tracks (source ``scenarionet``) and the one real nuScenes sensor keyframe of the mmdet3d demo (its
LIDAR_TOP sweep and six 1600 x 900 images, read with the ``nuscenes`` source's
readers), from ``../shared/data/real`` or $BEVTRAJ_REAL_DATA.

nuScenes annotates at 2 Hz (ScenarioNet's 10 Hz steps between keyframes are linear interpolation),
so every track statistic is measured on 2 Hz columns for both: nuScenes' keyframes and every 5th step
of the world, with derivatives as backward differences on the columns' time stamps
(:mod:`bevtraj.data.statistics`). The ``sim @ 10 Hz`` column repeats the world's values on all its
steps (what a 10 Hz derivative of the same tracks gives); the "1 Hz" rows take the acceleration
statistics on every 2nd column of both (differences over 1 s, where nuScenes' box annotation noise
weighs half as much as over 0.5 s). The gap is (sim - real) / real, or
sim - real in percentage points (pp) for shares.

Ten scenes make an uncertain reference: the agents of one scene share its roads, its traffic and its
ego. Each real track statistic therefore also gets a 90 % percentile-bootstrap interval over
``--bootstrap`` resamples of the 10 scenes (the scene is the resampled unit), and the table says
whether the sim value lies inside it. A row outside its interval is a gap the real sample resolves;
a row inside it, however large its point gap, is one that 10 scenes cannot tell from noise.

    python benchmarks/world_realism.py [--scenes 80] [--preset demo] [--workers 2] [--out DIR] [--json FILE]
                                       [--bootstrap 400]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bevtraj.conventions import CAMERA_NAMES, KEYFRAME_STRIDE, AgentType
from bevtraj.data import statistics as st
from bevtraj.data.safe_pickle import load_pickle
from bevtraj.data.schema import CameraFrame, Scene, SensorFrame
from bevtraj.data.sources.base import make_source
from bevtraj.data.sources.nuscenes import load_scaled_image, read_lidar_bin
from bevtraj.sim.config import PRESETS
from bevtraj.sim.lidar import LIDAR_MOUNT
from bevtraj.train.config import load_config

ROOT = Path(__file__).resolve().parents[1]
DEMO_TRAIN_SCENES = int(load_config("demo").data.options["num_scenes"]["train"])
"""Scenes of the demo's train split (the packaged ``demo`` config)."""
REAL = Path(os.environ.get("BEVTRAJ_REAL_DATA", ROOT.parent / "shared" / "data" / "real"))
DEFAULT_RESAMPLES = 400
"""Scene resamples behind the real values' intervals (about 0.1 s each on 2 CPU cores)."""
V, P, C, O = AgentType.VEHICLE, AgentType.PEDESTRIAN, AgentType.CYCLIST, AgentType.OTHER


@dataclass(frozen=True)
class Row:
    """One table row: ``key`` in the stats dicts, how to show it, and the rate it is measured at."""

    key: str
    label: str
    rate: str
    kind: str = "value"  # "value" (relative gap), "share" (pp gap) or "text"
    unit: str = ""
    digits: int = 2


ROWS: tuple[Row, ...] = (
    # The table.
    Row("never_moving", "vehicles that never move (path <= 6 m)", "2 Hz, per track", "share"),
    Row("standing_near", "standing vehicles (< 0.5 m/s) within 50 m, per frame (mean)", "2 Hz frames"),
    Row("parked_near", "never-moving vehicles within 50 m, per frame (mean)", "2 Hz frames"),
    Row("ped_near_mean", "pedestrians within 50 m, per frame (mean)", "2 Hz frames"),
    Row("ped_near_p90", "pedestrians within 50 m, per frame (p90)", "2 Hz frames", digits=1),
    Row("other_near", "static objects (type OTHER: cones, barriers) within 50 m, per frame", "2 Hz frames"),
    Row("speed_p99", "moving-vehicle speed p99", "2 Hz", unit="m/s"),
    Row("accel_p99", "longitudinal acceleration p99", "2 Hz", unit="m/s²"),
    Row("brake_p99", "braking (deceleration) p99", "2 Hz", unit="m/s²"),
    Row("accel_p99_1hz", "longitudinal acceleration p99", "1 Hz", unit="m/s²"),
    Row("brake_p99_1hz", "braking (deceleration) p99", "1 Hz", unit="m/s²"),
    Row("future_standing", "6 s futures standing throughout", "2 Hz windows", "share"),
    Row("future_start", "6 s futures accelerating from a stop", "2 Hz windows", "share"),
    Row("curv_p50", "median |curvature| at speed > 2 m/s", "2 Hz", unit="1/m", digits=5),
    Row("near_straight", "near-straight steps (radius > 500 m) at speed > 2 m/s", "2 Hz", "share"),
    Row("full_past", "agents within 50 m with a full 2 s past", "2 Hz frames", "share"),
    Row("full_future", "agents within 50 m with a full 6 s future", "2 Hz frames", "share"),
    Row("lidar_points", "LiDAR points per sweep at >= 1 m", "one sweep", digits=0),
    Row("lidar_far", "LiDAR points per sweep beyond 40 m", "one sweep", digits=0),
    Row("lidar_max_range", "LiDAR max range per sweep", "one sweep", unit="m", digits=0),
    Row("lidar_high", "LiDAR share of points above 0.5 m", "one sweep", "share"),
    Row("camera_resolution", "camera resolution (W x H)", "image", "text"),
    Row("saturation", "camera saturation, daytime, at 112 x 63 (HSV S, %)", "image", digits=1),
    # More.
    Row("veh_near", "vehicles within 50 m, per frame (mean)", "2 Hz frames"),
    Row("cyc_near", "cyclists within 50 m, per frame (mean)", "2 Hz frames"),
    Row("speed_p50", "moving-vehicle speed p50", "2 Hz", unit="m/s"),
    Row("speed_p90", "moving-vehicle speed p90", "2 Hz", unit="m/s"),
    Row("ped_speed_p50", "pedestrian speed p50 (all steps)", "2 Hz", unit="m/s"),
    Row("ped_speed_p90", "pedestrian speed p90 (all steps)", "2 Hz", unit="m/s"),
    Row("accel_abs_p50", "|longitudinal acceleration| p50", "2 Hz", unit="m/s²"),
    Row("accel_abs_p90", "|longitudinal acceleration| p90", "2 Hz", unit="m/s²"),
    Row("accel_abs_p90_1hz", "|longitudinal acceleration| p90", "1 Hz", unit="m/s²"),
    Row("jerk_p50", "|jerk| p50", "2 Hz", unit="m/s³"),
    Row("jerk_p90", "|jerk| p90", "2 Hz", unit="m/s³"),
    Row("jerk_p99", "|jerk| p99", "2 Hz", unit="m/s³"),
    Row("yaw_p50", "|yaw rate| p50 at speed > 2 m/s", "2 Hz", unit="rad/s", digits=4),
    Row("yaw_p90", "|yaw rate| p90 at speed > 2 m/s", "2 Hz", unit="rad/s", digits=3),
    Row("yaw_p99", "|yaw rate| p99 at speed > 2 m/s", "2 Hz", unit="rad/s", digits=3),
    Row("curv_p90", "|curvature| p90 at speed > 2 m/s", "2 Hz", unit="1/m", digits=4),
    Row("curv_p99", "|curvature| p99 at speed > 2 m/s", "2 Hz", unit="1/m", digits=4),
    Row("cv_1s", "constant-velocity error at 1 s (mean)", "2 Hz windows", unit="m"),
    Row("cv_3s", "constant-velocity error at 3 s (mean)", "2 Hz windows", unit="m"),
    Row("cv_6s", "constant-velocity error at 6 s (mean)", "2 Hz windows", unit="m"),
    Row("man_straight", "6 s futures: straight", "2 Hz windows", "share"),
    Row("man_left", "6 s futures: left turn (> 15°)", "2 Hz windows", "share"),
    Row("man_right", "6 s futures: right turn (> 15°)", "2 Hz windows", "share"),
    Row("man_stop", "6 s futures: standing at 6 s", "2 Hz windows", "share"),
    Row("windows", "6 s vehicle windows measured (count)", "2 Hz windows", digits=0),
    Row(
        "track_valid_share",
        "track completeness: share of the log an agent is annotated",
        "per track",
        "share",
    ),
    Row("track_whole_log", "tracks annotated over the whole log", "per track", "share"),
    Row("tracks_vehicle", "vehicle tracks measured (count)", "per track", digits=0),
)
SHARE_KEYS = {r.key for r in ROWS if r.kind == "share"}
ONE_HZ_KEYS: tuple[str, ...] = ("accel_p99", "brake_p99", "accel_abs_p90")
"""Statistics also taken on 1 Hz columns (every 2nd keyframe): a difference over 1 s halves the
annotation noise that nuScenes' 0.5 s differences amplify (the acceleration tails are mostly that)."""


def with_one_hz(two_hz: dict[str, float], grids_1hz: list[st.TrackGrid]) -> dict[str, float]:
    """``two_hz`` plus the ``ONE_HZ_KEYS`` of the 1 Hz grids, as ``<key>_1hz``."""
    one = track_statistics(grids_1hz)
    return two_hz | {f"{k}_1hz": one[k] for k in ONE_HZ_KEYS}


def _mean(values: Iterable[float]) -> float:
    v = np.asarray(list(values), dtype=np.float64)
    return float(v.mean()) if v.size else float("nan")


def track_statistics(grids: list[st.TrackGrid]) -> dict[str, float]:
    """Every track row (see ``ROWS``) over the grids of several scenes.

    Vehicle statistics exclude the ego (an annotated agent is what a model predicts) and, per track,
    the agents the annotators never saw (valid at no measured column); the windows
    are vehicles within 50 m of the ego whose track moves (path > 6 m), at every column with a
    velocity and a full 6 s future.
    """
    acc: dict[str, list[Any]] = {
        k: []
        for k in (
            "path",
            "standing",
            "parked",
            "ped",
            "other",
            "veh",
            "cyc",
            "speed",
            "ped_speed",
            "accel",
            "jerk",
            "yaw",
            "curv",
            "past",
            "future",
            "valid_share",
        )
    }
    fut: list[st.Futures] = []
    for g in grids:
        k = st.kinematics(g)
        near = st.near_ego(g)
        veh = st.type_rows(g, V)
        path = st.path_lengths(g)
        acc["path"].append(path[veh & st.annotated(g)])  # a track is an annotated agent
        parked = veh & (path <= st.NEVER_MOVING_PATH_M)
        standing = k.speed_ok & (k.speed < st.MOVING_SPEED)
        acc["standing"].append(st.counts_per_frame(g, near & veh[:, None] & standing))
        acc["parked"].append(st.counts_per_frame(g, near & parked[:, None]))
        for key, t in (("ped", P), ("other", O), ("veh", V), ("cyc", C)):
            acc[key].append(st.counts_per_frame(g, near & st.type_rows(g, t)[:, None]))
        vok = veh[:, None]
        acc["speed"].append(k.speed[vok & k.speed_ok & (k.speed > st.MOVING_SPEED)])
        acc["ped_speed"].append(k.speed[st.type_rows(g, P)[:, None] & k.speed_ok])
        acc["accel"].append(k.accel[vok & k.accel_ok])
        acc["jerk"].append(np.abs(k.jerk[vok & k.jerk_ok]))
        acc["yaw"].append(np.abs(k.yaw_rate[vok & k.turn_ok]))
        acc["curv"].append(np.abs(k.curvature[vok & k.turn_ok]))
        past, future = st.horizon_completeness(g, near)
        acc["past"].append(past)
        acc["future"].append(future)
        seen = near.any(axis=1)
        acc["valid_share"].append(st.track_completeness(g, np.flatnonzero(seen)))
        moving = veh & (path > st.NEVER_MOVING_PATH_M)
        fut.append(st.futures(g, near & moving[:, None]))
    cat = {key: np.concatenate(v) if v else np.zeros(0) for key, v in acc.items()}
    f = _concat_futures(fut)
    man = st.manoeuvres(f)
    pc = st.percentile
    out = {
        "never_moving": float((cat["path"] <= st.NEVER_MOVING_PATH_M).mean()),
        "standing_near": _mean(cat["standing"]),
        "parked_near": _mean(cat["parked"]),
        "ped_near_mean": _mean(cat["ped"]),
        "ped_near_p90": pc(cat["ped"], 90),
        "other_near": _mean(cat["other"]),
        "veh_near": _mean(cat["veh"]),
        "cyc_near": _mean(cat["cyc"]),
        "speed_p50": pc(cat["speed"], 50),
        "speed_p90": pc(cat["speed"], 90),
        "speed_p99": pc(cat["speed"], 99),
        "ped_speed_p50": pc(cat["ped_speed"], 50),
        "ped_speed_p90": pc(cat["ped_speed"], 90),
        "accel_p99": pc(cat["accel"], 99),
        "brake_p99": pc(-cat["accel"], 99),
        "accel_abs_p50": pc(np.abs(cat["accel"]), 50),
        "accel_abs_p90": pc(np.abs(cat["accel"]), 90),
        "jerk_p50": pc(cat["jerk"], 50),
        "jerk_p90": pc(cat["jerk"], 90),
        "jerk_p99": pc(cat["jerk"], 99),
        "yaw_p50": pc(cat["yaw"], 50),
        "yaw_p90": pc(cat["yaw"], 90),
        "yaw_p99": pc(cat["yaw"], 99),
        "curv_p50": pc(cat["curv"], 50),
        "curv_p90": pc(cat["curv"], 90),
        "curv_p99": pc(cat["curv"], 99),
        "near_straight": float((cat["curv"] < 1.0 / st.STRAIGHT_RADIUS_M).mean()),
        "full_past": float(cat["past"].mean()),
        "full_future": float(cat["future"].mean()),
        "future_standing": float(st.standing_throughout(f).mean()),
        "future_start": float(st.starting_from_stop(f).mean()),
        "windows": float(f.count),
        "track_valid_share": float(cat["valid_share"].mean()),
        "track_whole_log": float((cat["valid_share"] >= 1.0).mean()),
        "tracks_vehicle": float(cat["path"].size),
    }
    for h, key in zip(f.horizons_s, ("cv_1s", "cv_3s", "cv_6s"), strict=True):
        out[key] = float(f.cv_error[:, list(f.horizons_s).index(h)].mean())
    for i, name in enumerate(st.MANOEUVRES):
        out[f"man_{name}"] = float((man == i).mean())
    return out


def _concat_futures(parts: list[st.Futures]) -> st.Futures:
    names = ("speed_now", "max_speed", "end_speed", "heading_change", "cv_error")
    a, b, c, d, e = (np.concatenate([getattr(p, name) for p in parts]) for name in names)
    return st.Futures(a, b, c, d, e, parts[0].horizons_s)


def sensor_statistics(
    frames: list[tuple[SensorFrame, bool]], sensor_xy: tuple[float, float]
) -> dict[str, float | str]:
    """LiDAR and camera rows over sensor frames (each with whether it is daytime)."""
    lidar = [st.lidar_sweep_stats(f.lidar, sensor_xy) for f, _ in frames]
    sat = [st.mean_saturation(c.image) for f, day in frames if day for c in f.cameras]
    sizes = sorted({(c.image.shape[1], c.image.shape[0]) for f, _ in frames for c in f.cameras})
    return {
        "lidar_points": _mean(s.points for s in lidar),
        "lidar_far": _mean(s.far_points for s in lidar),
        "lidar_max_range": _mean(s.max_range_m for s in lidar),
        "lidar_high": _mean(s.high_share for s in lidar),
        "saturation": _mean(sat),
        "camera_resolution": ", ".join(f"{w} x {h}" for w, h in sizes),
        "camera_pixels": float(sizes[0][0] * sizes[0][1]) if sizes else float("nan"),
    }


def load_real_keyframe(folder: Path) -> tuple[SensorFrame, tuple[float, float]]:
    """The mmdet3d demo keyframe as a one-sweep ``SensorFrame`` and its LiDAR's x, y in the ego frame."""
    info = load_pickle(next(folder.glob("*.pkl")))["data_list"][0]
    raw = read_lidar_bin(folder / info["lidar_points"]["lidar_path"])
    l2e = np.asarray(info["lidar_points"]["lidar2ego"], dtype=np.float64)
    xyz = raw[:, :3].astype(np.float64) @ l2e[:3, :3].T + l2e[:3, 3]
    lidar = np.column_stack((xyz, raw[:, 3], np.zeros(len(raw)))).astype(np.float32)
    cams = []
    for name in CAMERA_NAMES:
        cam = info["images"][name]
        k = np.asarray(cam["cam2img"], dtype=np.float64)[:3, :3]
        image, k = load_scaled_image(folder / cam["img_path"], k, 1.0)
        cams.append(CameraFrame(name, image, k, np.asarray(cam["cam2ego"], dtype=np.float64)))
    return SensorFrame(lidar, tuple(cams)), (float(l2e[0, 3]), float(l2e[1, 3]))


def sim_statistics(
    scenes: int, workers: int, out: Path, preset: str = "demo"
) -> tuple[dict[str, float], dict[str, float], dict[str, float | str], float]:
    """(2 Hz track stats with the 1 Hz rows, 10 Hz track stats, sensor stats, generation seconds)."""
    src = make_source(
        "sim",
        root=out,
        num_scenes={"train": scenes, "val": 0, "test": 0},
        config=preset,
        workers=workers,
        progress=False,
    )
    t0 = time.perf_counter()
    src.prepare("train")
    gen_s = time.perf_counter() - t0
    g1, g2, g10, frames = [], [], [], []
    for name in src.scene_names("train"):
        scene = src.load_scene(name)
        # A world with 2 Hz keyframe labels (``keyframe_labels``) is measured on its keyframes.
        stride = KEYFRAME_STRIDE if np.all(scene.keyframe) else 1
        g1.append(st.track_grid(scene, stride=2 * stride))
        g2.append(st.track_grid(scene, stride=stride))
        g10.append(st.track_grid(scene, stride=1))
        frames += [(scene.sensors[t], "night" not in scene.tags) for t in sorted(scene.sensors)]
    sensor_xy = (float(LIDAR_MOUNT[0]), float(LIDAR_MOUNT[1]))
    tracks = with_one_hz(track_statistics(g2), g1)
    return tracks, track_statistics(g10), sensor_statistics(frames, sensor_xy), gen_s


def real_statistics(
    real: Path, resamples: int = 0
) -> tuple[dict[str, float], dict[str, float | str], int, dict[str, tuple[float, float]]]:
    """(track stats on nuScenes-mini keyframes, sensor stats of the demo keyframe, scene count,
    the track stats' scene-bootstrap intervals: see ``scene_intervals``)."""
    src = make_source("scenarionet", root=real / "scenarionet_nuscenes_mini")
    scenes: list[Scene] = [src.load_scene(n) for n in src.scene_names("all")]
    g2 = [st.track_grid(s) for s in scenes]
    g1 = [st.track_grid(s, stride=2) for s in scenes]
    tracks = with_one_hz(track_statistics(g2), g1)
    frame, sensor_xy = load_real_keyframe(real / "mmdet3d_nuscenes_demo" / "demo" / "data" / "nuscenes")
    intervals = scene_intervals(g2, g1, resamples) if resamples > 0 else {}
    return tracks, sensor_statistics([(frame, True)], sensor_xy), len(scenes), intervals


def scene_intervals(
    grids: list[st.TrackGrid], grids_1hz: list[st.TrackGrid], resamples: int
) -> dict[str, tuple[float, float]]:
    """The 90 % interval of every track statistic over resamples of whole scenes
    (:func:`bevtraj.data.statistics.scene_bootstrap`)."""

    def statistic(pick: Sequence[int]) -> dict[str, float]:
        return with_one_hz(track_statistics([grids[i] for i in pick]), [grids_1hz[i] for i in pick])

    return st.scene_bootstrap(statistic, len(grids), resamples)


def _fmt(value: Any, row: Row) -> str:
    if isinstance(value, str):
        return value
    if value is None or not math.isfinite(value):
        return "n/a"
    if row.kind == "share":
        return f"{100 * value:.1f} %"
    text = f"{value:,.{row.digits}f}"
    return f"{text} {row.unit}".strip()


def gap(sim: Any, real: Any, row: Row, pixels: tuple[float, float] | None = None) -> str:
    """The gap column: (sim - real) / real in %, or sim - real in percentage points for shares."""
    if row.kind == "text":
        if pixels is None or not all(math.isfinite(p) and p > 0 for p in pixels):
            return "n/a"
        return f"{100 * (pixels[0] / pixels[1] - 1):+.1f} % pixels"
    if not (isinstance(sim, float) and isinstance(real, float)) or not (
        math.isfinite(sim) and math.isfinite(real)
    ):
        return "n/a"
    if row.kind == "share":
        return f"{100 * (sim - real):+.1f} pp"
    if real == 0:
        return "n/a (real is 0)"
    return f"{100 * (sim - real) / abs(real):+.0f} %"


def interval_cells(sim: Any, bounds: tuple[float, float] | None, row: Row) -> tuple[str, str]:
    """The real value's interval as text and whether the sim value lies inside it (empty cells
    where no interval was taken: sensor rows, counts, ``--bootstrap 0``)."""
    if bounds is None or row.kind == "text" or not all(math.isfinite(b) for b in bounds):
        return "", ""
    lo, hi = bounds
    text = f"{_fmt(lo, row)} – {_fmt(hi, row)}"
    if not (isinstance(sim, float) and math.isfinite(sim)):
        return text, "n/a"
    return text, "yes" if lo <= sim <= hi else "no"


COUNT_KEYS: frozenset[str] = frozenset({"windows", "tracks_vehicle"})
"""Rows that count the sample itself: an interval of them says nothing about realism."""


def table(
    sim: dict[str, Any],
    sim10: dict[str, Any],
    real: dict[str, Any],
    preset: str = "demo",
    intervals: dict[str, tuple[float, float]] | None = None,
) -> tuple[str, list[dict[str, Any]]]:
    """The Markdown table and its rows as dicts (for ``--json``).

    ``intervals``: the real track statistics' scene-bootstrap intervals (``scene_intervals``), shown
    with whether the sim value lies inside; None or empty leaves those columns empty.
    """
    intervals = intervals or {}
    lines = [
        f"| statistic | measured at | sim ({preset} preset) | real (nuScenes) | gap | "
        "real, 90 % interval over scene resamples | sim inside | sim @ 10 Hz |",
        "|---|---|---|---|---|---|---|---|",
    ]
    records = []
    for row in ROWS:
        s, r = sim.get(row.key, float("nan")), real.get(row.key, float("nan"))
        native = row.rate.startswith("2 Hz") and row.key in sim10 and row.key not in ("tracks_vehicle",)
        s10 = sim10[row.key] if native else None
        pixels = (sim.get("camera_pixels", math.nan), real.get("camera_pixels", math.nan))
        g = gap(s, r, row, pixels if row.kind == "text" else None)
        bounds = None if row.key in COUNT_KEYS else intervals.get(row.key)
        span, inside = interval_cells(s, bounds, row)
        lines.append(
            f"| {row.label} | {row.rate} | {_fmt(s, row)} | {_fmt(r, row)} | {g} | {span} | {inside} | "
            f"{_fmt(s10, row) if native else ''} |"
        )
        records.append(
            {"key": row.key, "label": row.label, "rate": row.rate, "kind": row.kind, "unit": row.unit}
            | {"sim": s, "real": r, "gap": g, "sim_10hz": s10}
            | {"real_interval": list(bounds) if bounds is not None else None, "sim_inside": inside or None}
        )
    return "\n".join(lines), records


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--scenes",
        type=int,
        default=DEMO_TRAIN_SCENES,
        help=f"sim scenes to generate (default {DEMO_TRAIN_SCENES}: the demo's train split)",
    )
    parser.add_argument(
        "--preset", default="demo", choices=PRESETS, help="world config of the sim scenes (default demo)"
    )
    parser.add_argument("--workers", type=int, default=2, help="processes generating the world")
    parser.add_argument("--out", type=Path, default=None, help="keep the generated world here")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows to this JSON file")
    parser.add_argument("--real", type=Path, default=REAL, help="the shared real-data folder")
    parser.add_argument(
        "--bootstrap",
        type=int,
        default=DEFAULT_RESAMPLES,
        help=f"scene resamples for the real values' 90 %% intervals (default {DEFAULT_RESAMPLES}; 0: none)",
    )
    args = parser.parse_args(argv)
    if args.scenes < 1:
        parser.error(f"--scenes must be at least 1, got {args.scenes}")
    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    if args.bootstrap < 0:
        parser.error(f"--bootstrap must be 0 or more, got {args.bootstrap}")
    t0 = time.perf_counter()
    if args.out is not None:
        sim_tracks, sim10, sim_sensors, gen_s = sim_statistics(
            args.scenes, args.workers, args.out, args.preset
        )
    else:
        with tempfile.TemporaryDirectory() as tmp:
            sim_tracks, sim10, sim_sensors, gen_s = sim_statistics(
                args.scenes, args.workers, Path(tmp), args.preset
            )
    sim: dict[str, Any] = {**sim_tracks, **sim_sensors}
    real: dict[str, Any] = {}
    intervals: dict[str, tuple[float, float]] = {}
    n_real = 0
    if (args.real / "scenarionet_nuscenes_mini").is_dir() and (args.real / "mmdet3d_nuscenes_demo").is_dir():
        real_tracks, real_sensors, n_real, intervals = real_statistics(args.real, args.bootstrap)
        real = {**real_tracks, **real_sensors}
    else:
        print(f"real data not found under {args.real}: the real column is empty", file=sys.stderr)
    text, records = table(sim, sim10, real, args.preset, intervals)
    print(
        f"sim: {args.scenes} {args.preset}-preset scenes "
        f"(generated in {gen_s:.0f} s, {args.workers} workers) | "
        f"real: {n_real} nuScenes-mini scenes + 1 sensor keyframe | {time.perf_counter() - t0:.0f} s in all\n"
    )
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "scenes": args.scenes,
            "preset": args.preset,
            "real_scenes": n_real,
            "bootstrap_resamples": args.bootstrap if intervals else 0,
            "rows": records,
        }
        args.json.write_text(json.dumps(payload, indent=2, default=float) + "\n")


if __name__ == "__main__":
    main()
