"""Keyframe resampling: 2 Hz annotated keyframes -> the 10 Hz model timeline.

Between two consecutive keyframes ``k`` and ``k + 1`` the ``factor - 1`` inserted steps are placed
at equal fractions of the interval (timestamps interpolated too, so jittery keyframe times stay
strictly increasing). Positions and sizes are interpolated linearly, headings along the shortest arc.
An inserted step is valid only when BOTH bracketing keyframes are valid: a gap is never bridged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from bevtraj.conventions import KEYFRAME_STRIDE
from bevtraj.data.schema import DataError
from bevtraj.geometry import wrap_angle
from bevtraj.typing import NDArray


@dataclass(frozen=True)
class Resampled:
    """Keyframe tracks on the dense timeline (T = (K - 1) * factor + 1 steps).

    Attributes:
        times: (T,) float64 timestamps.
        positions: (A, T, 2) float64 (zeros where invalid).
        headings: (A, T) float64 in [-pi, pi) (zeros where invalid).
        valid: (A, T) bool.
        keyframe: (T,) bool, True at the real keyframes (every ``factor``-th step).
        sizes: (A, T, 3) float64, or None when no sizes were given.
    """

    times: NDArray
    positions: NDArray
    headings: NDArray
    valid: NDArray
    keyframe: NDArray
    sizes: NDArray | None = None


def interpolate_keyframes(
    times_kf: npt.ArrayLike,
    positions: npt.ArrayLike,
    headings: npt.ArrayLike,
    valid: npt.ArrayLike,
    sizes: npt.ArrayLike | None = None,
    factor: int = KEYFRAME_STRIDE,
) -> Resampled:
    """Upsample keyframe tracks by ``factor`` (nuScenes: 2 Hz -> 10 Hz with factor 5).

    Args:
        times_kf: (K,) strictly increasing keyframe timestamps (any unit).
        positions: (A, K, 2) keyframe positions.
        headings: (A, K) keyframe yaw (radians).
        valid: (A, K) bool, True where the agent is annotated at the keyframe.
        sizes: Optional (A, K, 3) per-keyframe box sizes.
        factor: Dense steps per keyframe interval (>= 1).

    Returns:
        The dense arrays; keyframes are reproduced exactly (headings wrapped to [-pi, pi)).

    Raises:
        DataError: On inconsistent shapes, non-increasing times or non-finite valid values.
    """
    t = np.asarray(times_kf, dtype=np.float64)
    pos = np.asarray(positions, dtype=np.float64)
    yaw = np.asarray(headings, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool)
    if factor < 1:
        raise DataError(f"interpolate_keyframes: factor must be >= 1, got {factor}")
    if t.ndim != 1 or t.size == 0:
        raise DataError(f"interpolate_keyframes: times_kf must be (K,) with K >= 1, got {t.shape}")
    k = t.size
    a = pos.shape[0] if pos.ndim == 3 else -1
    if pos.shape != (a, k, 2) or yaw.shape != (a, k) or ok.shape != (a, k):
        raise DataError(
            f"interpolate_keyframes: expected positions (A, {k}, 2), headings and valid (A, {k}); "
            f"got {pos.shape}, {yaw.shape}, {ok.shape}"
        )
    size = None if sizes is None else np.asarray(sizes, dtype=np.float64)
    if size is not None and size.shape != (a, k, 3):
        raise DataError(f"interpolate_keyframes: sizes must be ({a}, {k}, 3), got {size.shape}")
    if k > 1 and not (np.diff(t) > 0).all():
        raise DataError("interpolate_keyframes: keyframe times are not strictly increasing")
    if not (np.isfinite(pos[ok]).all() and np.isfinite(yaw[ok]).all()):
        raise DataError("interpolate_keyframes: NaN or inf in a valid keyframe position or heading")
    if size is not None and not np.isfinite(size[ok]).all():
        raise DataError("interpolate_keyframes: NaN or inf in a valid keyframe size")

    # Zero the invalid entries first so that garbage there never reaches a valid step.
    pos = np.where(ok[..., None], pos, 0.0)
    yaw = np.where(ok, yaw, 0.0)
    n = (k - 1) * factor + 1
    kf = np.minimum(np.arange(n) // factor, max(k - 2, 0))  # left keyframe of every dense step
    frac = (np.arange(n) - kf * factor) / factor  # in [0, 1]; 1 only at the very last step
    if k == 1:
        kf, frac = np.zeros(1, dtype=np.int64), np.zeros(1)
    right = np.minimum(kf + 1, k - 1)

    times = t[kf] + frac * (t[right] - t[kf])
    times[::factor] = t
    both = ok[:, kf] & ok[:, right]
    on_left, on_right = frac == 0.0, frac == 1.0
    dense_valid = np.where(on_left, ok[:, kf], np.where(on_right, ok[:, right], both))
    out_pos = pos[:, kf] + frac[None, :, None] * (pos[:, right] - pos[:, kf])
    dyaw = wrap_angle(yaw[:, right] - yaw[:, kf])
    out_yaw = wrap_angle(yaw[:, kf] + frac[None, :] * dyaw)
    # Keyframes exactly as given (no round-off from the interpolation formula).
    out_pos[:, on_left] = pos[:, kf[on_left]]
    out_pos[:, on_right] = pos[:, right[on_right]]
    out_yaw[:, on_left] = wrap_angle(yaw[:, kf[on_left]])
    out_yaw[:, on_right] = wrap_angle(yaw[:, right[on_right]])
    out_pos[~dense_valid] = 0.0
    out_yaw[~dense_valid] = 0.0

    out_size = None
    if size is not None:
        size = np.where(ok[..., None], size, 0.0)
        out_size = size[:, kf] + frac[None, :, None] * (size[:, right] - size[:, kf])
        out_size[:, on_left] = size[:, kf[on_left]]
        out_size[:, on_right] = size[:, right[on_right]]
        out_size[~dense_valid] = 0.0

    keyframe = np.zeros(n, dtype=bool)
    keyframe[::factor] = True
    return Resampled(
        times=times,
        positions=out_pos,
        headings=out_yaw,
        valid=dense_valid,
        keyframe=keyframe,
        sizes=out_size,
    )
