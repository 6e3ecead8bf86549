"""Frames, the BEV grid and plane geometry: the one SE(2) type, the one ego-metres <-> grid mapping,
box corners and polyline helpers (arc length, uniform resampling, tangents, curvature).

Frames (see docs/contract.md):
  * world frame: whatever the dataset's global frame is (z up);
  * ego frame (= BEV frame): origin at the ego at "now", x forward, y left;
  * target frame: origin at the target agent at "now", x along its heading.

A pose ``T_a_b`` maps coordinates in frame b into frame a: ``p_a = R(theta) p_b + t``.
``Sample.target_to_ego`` is such a pose (b = target, a = ego).

BEV grid layout: a tensor (C, H, W) covering [-R, R]^2 in the ego frame. Row 0 is the far front
(x = +R), column 0 the far left (y = +R), so ``imshow`` shows forward up and left on the left.
In ``F.grid_sample`` coordinates (align_corners=False): u = -y / R (width axis), v = -x / R.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt
import torch

from bevtraj.conventions import BEV_RANGE_M, BEV_SIZE
from bevtraj.typing import NDArrayF

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)


AngleT = TypeVar("AngleT", float, np.ndarray, torch.Tensor)


def wrap_angle(angle: AngleT) -> AngleT:
    """Wrap angles (a float, an array or a tensor) to [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class SE2:
    """A rigid 2D transform ``p_a = R(theta) p_b + (x, y)``.

    Attributes:
        x: Translation along x (metres).
        y: Translation along y (metres).
        theta: Rotation (radians).
    """

    x: float
    y: float
    theta: float

    def __post_init__(self) -> None:
        if not np.isfinite([self.x, self.y, self.theta]).all():
            raise ValueError(f"SE2 needs finite x, y, theta; got {self.x}, {self.y}, {self.theta}")

    @staticmethod
    def identity() -> SE2:
        return SE2(0.0, 0.0, 0.0)

    @staticmethod
    def from_array(pose: npt.ArrayLike) -> SE2:
        """Build from ``(x, y, theta)``."""
        x, y, theta = (float(v) for v in np.asarray(pose, dtype=np.float64).reshape(3))
        return SE2(x, y, theta)

    def as_array(self) -> NDArrayF:
        """``(x, y, theta)`` as float64, shape (3,)."""
        return np.array([self.x, self.y, self.theta], dtype=np.float64)

    def as_matrix(self) -> NDArrayF:
        """Homogeneous 3x3 matrix."""
        c, s = np.cos(self.theta), np.sin(self.theta)
        return np.array([[c, -s, self.x], [s, c, self.y], [0.0, 0.0, 1.0]])

    def rotation(self) -> NDArrayF:
        c, s = np.cos(self.theta), np.sin(self.theta)
        return np.array([[c, -s], [s, c]])

    def compose(self, other: SE2) -> SE2:
        """``self ∘ other``: first ``other`` (c -> b), then ``self`` (b -> a); gives c -> a."""
        tx, ty = self.rotation() @ np.array([other.x, other.y])
        return SE2(self.x + tx, self.y + ty, wrap_angle(self.theta + other.theta))

    def __matmul__(self, other: SE2) -> SE2:
        return self.compose(other)

    def inverse(self) -> SE2:
        """The transform a -> b: ``p_b = R(-theta)(p_a - t)``."""
        c, s = np.cos(self.theta), np.sin(self.theta)
        return SE2(
            -(c * self.x + s * self.y),
            -(-s * self.x + c * self.y),
            wrap_angle(-self.theta),
        )

    def apply_points(self, points: npt.ArrayLike) -> NDArrayF:
        """Transform points of shape (..., 2)."""
        pts = np.asarray(points, dtype=np.float64)
        return pts @ self.rotation().T + np.array([self.x, self.y])

    def apply_vectors(self, vectors: npt.ArrayLike) -> NDArrayF:
        """Rotate free vectors (velocities, directions) of shape (..., 2); no translation."""
        return np.asarray(vectors, dtype=np.float64) @ self.rotation().T

    def apply_headings(self, headings: npt.ArrayLike) -> NDArrayF:
        """Headings (radians, any shape) expressed in frame a, wrapped to [-pi, pi)."""
        return wrap_angle(np.asarray(headings, dtype=np.float64) + self.theta)


def se2_apply(pose: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Batched ``R(theta) p + t`` in torch.

    Args:
        pose: (B, 3) poses (x, y, theta).
        points: (B, ..., 2) points in the source frame.

    Returns:
        (B, ..., 2) points in the destination frame.
    """
    shape = (pose.shape[0],) + (1,) * (points.dim() - 2)
    c = torch.cos(pose[:, 2]).view(shape)
    s = torch.sin(pose[:, 2]).view(shape)
    px, py = points[..., 0], points[..., 1]
    return torch.stack(
        (c * px - s * py + pose[:, 0].view(shape), s * px + c * py + pose[:, 1].view(shape)), -1
    )


def se2_apply_inverse(pose: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Batched inverse ``R(-theta)(p - t)`` in torch; exact inverse of :func:`se2_apply`."""
    shape = (pose.shape[0],) + (1,) * (points.dim() - 2)
    c = torch.cos(pose[:, 2]).view(shape)
    s = torch.sin(pose[:, 2]).view(shape)
    dx = points[..., 0] - pose[:, 0].view(shape)
    dy = points[..., 1] - pose[:, 1].view(shape)
    return torch.stack((c * dx + s * dy, -s * dx + c * dy), -1)


def se2_rotate(pose: torch.Tensor, vectors: torch.Tensor) -> torch.Tensor:
    """Batched rotation of free vectors (B, ..., 2) by the poses' angles (B, 3)."""
    zero = torch.zeros_like(pose)
    zero[:, 2] = pose[:, 2]
    return se2_apply(zero, vectors)


@dataclass(frozen=True)
class BEVGrid:
    """The square BEV grid over [-range_m, range_m]^2 of the ego frame.

    Attributes:
        range_m: Half extent R in metres.
        size: Cells per side (H = W = size).
    """

    range_m: float = BEV_RANGE_M
    size: int = BEV_SIZE

    def __post_init__(self) -> None:
        if not (self.range_m > 0 and np.isfinite(self.range_m)):
            raise ValueError(f"BEVGrid.range_m must be a positive finite number, got {self.range_m}")
        if int(self.size) != self.size or self.size < 1:
            raise ValueError(f"BEVGrid.size must be a positive integer, got {self.size}")

    @property
    def cell_m(self) -> float:
        """Cell edge length in metres."""
        return 2.0 * self.range_m / self.size

    def ego_to_grid(self, xy: ArrayT) -> ArrayT:
        """Ego-frame metres (..., 2) -> ``grid_sample`` coordinates (..., 2) = (u, v) in [-1, 1]."""
        u = -xy[..., 1] / self.range_m
        v = -xy[..., 0] / self.range_m
        return _stack(u, v, xy)

    def grid_to_ego(self, uv: ArrayT) -> ArrayT:
        """Inverse of :meth:`ego_to_grid`."""
        x = -uv[..., 1] * self.range_m
        y = -uv[..., 0] * self.range_m
        return _stack(x, y, uv)

    def ego_to_cell(self, xy: ArrayT) -> ArrayT:
        """Ego-frame metres (..., 2) -> fractional (row, col); cell (i, j) spans [i, i+1) x [j, j+1)."""
        row = (self.range_m - xy[..., 0]) / self.cell_m
        col = (self.range_m - xy[..., 1]) / self.cell_m
        return _stack(row, col, xy)

    def cell_centers(self) -> NDArrayF:
        """Ego-frame (x, y) of every cell centre, shape (H, W, 2)."""
        idx = (np.arange(self.size) + 0.5) * self.cell_m
        x = self.range_m - idx
        y = self.range_m - idx
        return np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1)

    def contains(self, xy: ArrayT) -> ArrayT:
        """Boolean mask (...) of points inside the grid's extent."""
        inside = (xy[..., 0].abs() if isinstance(xy, torch.Tensor) else np.abs(xy[..., 0])) < self.range_m
        inside2 = (xy[..., 1].abs() if isinstance(xy, torch.Tensor) else np.abs(xy[..., 1])) < self.range_m
        return inside & inside2


def _stack(a: Any, b: Any, like: ArrayT) -> ArrayT:
    if isinstance(like, torch.Tensor):
        return torch.stack((a, b), dim=-1)
    return np.stack((a, b), axis=-1)


def box_corners(center: NDArrayF, yaw: Any, half_length: Any, half_width: Any) -> NDArrayF:
    """Footprint corners of oriented boxes, shape (..., 4, 2).

    Args:
        center: (..., 2) box centres.
        yaw: (...) headings of the boxes' length axes.
        half_length: (...) half lengths.
        half_width: (...) half widths.

    Returns:
        Corners front-left, front-right, rear-right, rear-left (length axis forward, width to the left).
    """
    c, s = np.asarray(np.cos(yaw))[..., None], np.asarray(np.sin(yaw))[..., None]
    lx = np.asarray(half_length)[..., None] * np.array([1.0, 1.0, -1.0, -1.0])
    ly = np.asarray(half_width)[..., None] * np.array([1.0, -1.0, -1.0, 1.0])
    return np.stack((center[..., None, 0] + c * lx - s * ly, center[..., None, 1] + s * lx + c * ly), -1)


def arc_length(xy: NDArrayF) -> NDArrayF:
    """Cumulative arc length (M,) of a polyline (M, 2)."""
    return np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))))


def resample_uniform(xy: NDArrayF, step: float) -> NDArrayF:
    """Resample a polyline (M, 2) at uniform arc length of at most ``step``, both ends kept.

    A length a rounding error above a whole number of steps (30 m summed as 30.000000001) gets no
    extra point.
    """
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate(([0.0], np.cumsum(seg)))
    n = max(int(np.ceil(s[-1] / step - 1e-9)), 1)
    t = np.linspace(0.0, s[-1], n + 1)
    return np.stack((np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])), axis=1)


def tangent_headings(xy: NDArrayF) -> NDArrayF:
    """Tangent heading (M,) of a polyline (M, 2) (central differences)."""
    d = np.gradient(xy, axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def left_normals(xy: NDArrayF) -> NDArrayF:
    """Unit normals (M, 2) pointing left of a polyline (M, 2)."""
    h = tangent_headings(xy)
    return np.stack((-np.sin(h), np.cos(h)), axis=1)


def signed_curvature(xy: NDArrayF) -> NDArrayF:
    """Signed curvature (M,) of a uniformly sampled polyline (M, 2) (positive turning left)."""
    h = np.unwrap(tangent_headings(xy))
    s = arc_length(xy)
    return np.gradient(h, s, edge_order=1) if len(xy) > 2 else np.zeros(len(xy))


def hermite_curve(p0: NDArrayF, h0: float, p1: NDArrayF, h1: float, step: float) -> NDArrayF:
    """A cubic Hermite curve from ``p0`` (heading h0) to ``p1`` (heading h1), resampled every ``step``.

    Tangent lengths follow the cubic-Bezier circle approximation, so a 90 degree turn is close to
    a circular arc and a straight connection is a straight line.
    """
    chord = float(np.linalg.norm(p1 - p0))
    turn = abs(float(wrap_angle(np.asarray(h1 - h0))))
    half = max(turn / 2, 1e-6)
    scale = 3.0 * (4.0 / 3.0) * np.tan(turn / 4) / (2 * np.sin(half)) if turn > 1e-3 else 1.0
    m = chord * scale
    t = np.linspace(0, 1, max(int(chord / 0.1), 20))[:, None]
    d0 = m * np.array([np.cos(h0), np.sin(h0)])
    d1 = m * np.array([np.cos(h1), np.sin(h1)])
    h00, h10, h01, h11 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2
    return resample_uniform(h00 * p0 + h10 * d0 + h01 * p1 + h11 * d1, step)
