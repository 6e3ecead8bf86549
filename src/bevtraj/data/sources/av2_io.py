"""Argoverse 2 Sensor file reading (pyarrow only) and ego odometry from cuboid tracks.

Every reader raises a one-line :class:`DataError` naming the file and what is wrong: a missing file,
a truncated or corrupt feather, a missing column, or NaN / inf values.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bevtraj.data.schema import DataError
from bevtraj.typing import NDArray

POSE_COLUMNS = ("qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m")


def read_feather(path: Path, columns: Sequence[str], finite: Sequence[str] = ()) -> dict[str, NDArray]:
    """Read ``columns`` of a feather file as numpy arrays.

    Args:
        path: The ``.feather`` file.
        columns: Columns that must be present.
        finite: Numeric columns that must hold no NaN / inf.

    Returns:
        Column name -> (N,) array (strings as object arrays).
    """
    import pyarrow as pa
    import pyarrow.feather as feather

    if not path.is_file():
        raise DataError(f"{path}: file not found")
    try:
        table = feather.read_table(path)
    except (pa.ArrowException, OSError, ValueError) as err:
        raise DataError(f"{path}: not a readable feather file ({type(err).__name__}: {err})") from None
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(missing)}")
    out: dict[str, NDArray] = {}
    for c in columns:
        col = table.column(c)
        if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
            out[c] = np.asarray(col.to_pylist(), dtype=object)
        else:
            out[c] = col.to_numpy()
        if col.null_count:
            raise DataError(f"{path}: column {c} has {col.null_count} missing (null or NaN) value(s)")
    for c in finite:
        bad = ~np.isfinite(out[c].astype(np.float64))
        if bad.any():
            raise DataError(f"{path}: column {c} has {int(bad.sum())} NaN/inf value(s)")
    return out


def quat_to_matrix(qw: NDArray, qx: NDArray, qy: NDArray, qz: NDArray) -> NDArray:
    """(N,) unit quaternions (w, x, y, z) -> (N, 3, 3) rotation matrices (normalised first)."""
    q = np.stack([qw, qx, qy, qz], axis=-1).astype(np.float64)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if (norm < 1e-9).any():
        raise DataError("zero-norm quaternion")
    w, x, y, z = np.moveaxis(q / norm, -1, 0)
    r = np.empty((*w.shape, 3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def pose_matrices(cols: dict[str, NDArray]) -> NDArray:
    """Columns qw..qz, tx_m..tz_m -> (N, 4, 4) homogeneous transforms."""
    n = len(cols["qw"])
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, :3, :3] = quat_to_matrix(cols["qw"], cols["qx"], cols["qy"], cols["qz"])
    out[:, :3, 3] = np.stack([cols["tx_m"], cols["ty_m"], cols["tz_m"]], axis=-1)
    return out


def city_poses_at(path: Path, timestamps_ns: NDArray, tolerance_ns: int = 50_000_000) -> NDArray:
    """``city_SE3_egovehicle`` at each sweep time: the exact pose, else the nearest one.

    Args:
        path: ``city_SE3_egovehicle.feather`` (~200 Hz).
        timestamps_ns: (T,) int64 sweep timestamps.
        tolerance_ns: Largest accepted distance to the nearest pose.

    Returns:
        (T, 4, 4) ego -> city transforms.
    """
    cols = read_feather(path, ("timestamp_ns", *POSE_COLUMNS), finite=POSE_COLUMNS)
    if len(cols["timestamp_ns"]) == 0:
        raise DataError(f"{path}: no poses")
    order = np.argsort(cols["timestamp_ns"], kind="stable")
    pose_ts = cols["timestamp_ns"][order].astype(np.int64)
    idx = np.clip(np.searchsorted(pose_ts, timestamps_ns), 1, len(pose_ts) - 1) if len(pose_ts) > 1 else None
    if idx is None:
        nearest = np.zeros(len(timestamps_ns), dtype=np.int64)
    else:
        left_closer = np.abs(timestamps_ns - pose_ts[idx - 1]) <= np.abs(pose_ts[idx] - timestamps_ns)
        nearest = np.where(left_closer, idx - 1, idx)
    gap = np.abs(pose_ts[nearest] - timestamps_ns)
    if (gap > tolerance_ns).any():
        worst = int(np.argmax(gap))
        raise DataError(
            f"{path}: no pose within {tolerance_ns * 1e-6:.0f} ms of sweep {int(timestamps_ns[worst])} "
            f"(nearest is {gap[worst] * 1e-6:.0f} ms away)"
        )
    try:
        return pose_matrices({k: v[order][nearest] for k, v in cols.items()})
    except DataError as err:
        raise DataError(f"{path}: {err}") from None


def _fit_se2(src: NDArray, dst: NDArray, weight: NDArray) -> NDArray:
    """Weighted least-squares 2D rigid transform (3, 3) with ``dst ≈ R src + t``."""
    w = weight / weight.sum()
    ms, md = w @ src, w @ dst
    h = ((src - ms) * w[:, None]).T @ (dst - md)
    theta = np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = np.cos(theta), np.sin(theta)
    out = np.eye(3)
    out[:2, :2] = [[c, -s], [s, c]]
    out[:2, 2] = md - out[:2, :2] @ ms
    return out


def odometry_from_tracks(
    timestamps_ns: NDArray, track_ids: NDArray, row_time: NDArray, centres: NDArray, where: str
) -> NDArray:
    """Ego poses of a log without ``city_SE3_egovehicle``, from its own cuboid tracks.

    Most annotated objects in a sensor log are static (parked cars, signs, bollards), so the rigid
    motion that the majority of the boxes agree on between consecutive sweeps is the ego motion.
    Each step is a robust (iteratively trimmed) 2D Kabsch fit of the boxes seen in both sweeps;
    the steps are chained from the first sweep, which defines the "city" frame of the log. On the
    fixture logs that have true poses this drifts by < 0.25 m and < 0.003 rad over 15 s.

    Args:
        timestamps_ns: (T,) sorted sweep timestamps.
        track_ids: (N,) track id of every cuboid row.
        row_time: (N,) sweep index of every row.
        centres: (N, 3) cuboid centres in the ego frame of their sweep.
        where: File name used in error messages.

    Returns:
        (T, 4, 4) ego -> log-frame transforms (yaw and planar translation; z kept at 0).
    """
    t = len(timestamps_ns)
    per_step: list[dict[Any, NDArray]] = [{} for _ in range(t)]
    for tid, ti, c in zip(track_ids, row_time, centres[:, :2], strict=True):
        per_step[ti][tid] = c
    poses = np.tile(np.eye(4), (t, 1, 1))
    world = np.eye(3)
    for i in range(1, t):
        common = sorted(per_step[i - 1].keys() & per_step[i].keys())
        if len(common) < 3:
            raise DataError(
                f"{where}: no ego poses and only {len(common)} boxes shared by sweeps {i - 1} and {i}; "
                "cannot estimate the ego motion"
            )
        src = np.array([per_step[i][k] for k in common])  # ego frame at i
        dst = np.array([per_step[i - 1][k] for k in common])  # ego frame at i - 1
        weight = np.ones(len(common))
        for _ in range(10):
            step = _fit_se2(src, dst, weight)
            resid = np.linalg.norm(src @ step[:2, :2].T + step[:2, 2] - dst, axis=1)
            keep = resid < max(0.05, 3.0 * float(np.median(resid)))
            weight = keep + 1e-9
        world = world @ step
        poses[i, :2, :2] = world[:2, :2]
        poses[i, :2, 3] = world[:2, 2]
    return poses


def yaw_of(rotation: NDArray) -> NDArray:
    """(..., 3, 3) rotations -> (...,) yaw of the x axis about z (radians)."""
    return np.arctan2(rotation[..., 1, 0], rotation[..., 0, 0])
