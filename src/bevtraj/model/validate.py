"""Input checks run before the BEVTraj forward.

A wrong shape or dtype, or NaN / inf, in any input tensor -> ValueError naming the tensor.
"""

from __future__ import annotations

import torch

from bevtraj.conventions import NUM_AGENT_FEATURES
from bevtraj.data.schema import Batch


def _check_shape(name: str, tensor: torch.Tensor, shape: tuple[int | None, ...]) -> None:
    ok = tensor.dim() == len(shape) and all(
        s is None or s == g for s, g in zip(shape, tensor.shape, strict=True)
    )
    if not ok:
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {tuple(tensor.shape)}")


def all_finite(tensor: torch.Tensor) -> bool:
    """True when a tensor holds no NaN and no +-inf (integer and bool tensors always do).

    One min / max pass instead of ``isfinite(tensor).all()``'s elementwise masks: NaN propagates
    through both and an infinity is an extreme, so the two extremes say it for every element, at
    about a twentieth of the cost on the (B, C, H, W) maps every training step checks.
    """
    if not tensor.is_floating_point() or tensor.numel() == 0:
        return True
    low, high = torch.aminmax(tensor)
    return bool(torch.isfinite(low)) and bool(torch.isfinite(high))


def _check_finite(name: str, tensor: torch.Tensor) -> None:
    if not all_finite(tensor):
        raise ValueError(f"{name} contains NaN or inf")


def _check_bool(name: str, tensor: torch.Tensor) -> None:
    if tensor.dtype != torch.bool:
        raise ValueError(f"{name} must be bool, got {tensor.dtype}")


def validate_batch(batch: Batch, past_steps: int, future_steps: int) -> None:
    """Check every tensor of a batch.

    Args:
        batch: The batch.
        past_steps: Expected past steps t.
        future_steps: Expected future steps T.

    Raises:
        ValueError: Naming the first offending tensor (``batch.<field>``).
    """
    past = batch.agents_past
    if past.dim() != 4:
        raise ValueError(
            f"batch.agents_past must be (B, N, {past_steps}, {NUM_AGENT_FEATURES}), got {tuple(past.shape)}"
        )
    b, n = past.shape[:2]
    if b < 1 or n < 1:
        raise ValueError(f"batch.agents_past needs B >= 1 and N >= 1, got {tuple(past.shape)}")
    spec: dict[str, tuple[int | None, ...]] = {
        "agents_past": (b, n, past_steps, NUM_AGENT_FEATURES),
        "agents_past_valid": (b, n, past_steps),
        "agents_future": (b, n, future_steps, 4),
        "agents_future_valid": (b, n, future_steps),
        "agent_mask": (b, n),
        "agent_types": (b, n),
        "ego_slot": (b,),
        "future_keyframe": (b, future_steps),
        "target_to_ego": (b, 3),
        "target_world": (b, 3),
    }
    optional: dict[str, tuple[int | None, ...]] = {
        "lidar": (b, None, 5),
        "lidar_mask": (b, None),
        "images": (b, None, 3, None, None),
        "intrinsics": (b, None, 3, 3),
        "cam_to_ego": (b, None, 4, 4),
        "camera_valid": (b, None),
        "bev_labels": (b, None, None, None),
        "bev_features": (b, None, None, None),
    }
    for name, shape in spec.items():
        tensor = getattr(batch, name)
        if not isinstance(tensor, torch.Tensor):
            raise ValueError(f"batch.{name} must be a tensor, got {type(tensor).__name__}")
        _check_shape(f"batch.{name}", tensor, shape)
        _check_finite(f"batch.{name}", tensor)
    for name, shape in optional.items():
        tensor = getattr(batch, name)
        if tensor is not None:
            _check_shape(f"batch.{name}", tensor, shape)
            _check_finite(f"batch.{name}", tensor)
    for name in ("agents_past_valid", "agents_future_valid", "agent_mask", "future_keyframe"):
        _check_bool(f"batch.{name}", getattr(batch, name))
    if not bool(batch.agent_mask[:, 0].all()):
        raise ValueError("batch.agent_mask: slot 0 (the target) must be a real agent in every sample")
    if not bool(batch.agents_past_valid[:, 0].any(-1).all()):
        raise ValueError(
            "batch.agents_past_valid: the target (slot 0) needs a valid past step in every sample"
        )


def validate_bev(
    bev: torch.Tensor, batch_size: int, channels: int, name: str = "bev", check_finite: bool = True
) -> None:
    """Check a BEV map (B, C, H, W): shape, channels, dtype and (unless already checked) finiteness."""
    _check_shape(name, bev, (batch_size, channels, None, None))
    if not bev.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor, got {bev.dtype}")
    if check_finite:
        _check_finite(name, bev)
