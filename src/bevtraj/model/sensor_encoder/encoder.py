"""The sensor encoder: surround cameras + LiDAR -> BEV feature map B (BEVFusion-style).

Modes:
  * ``fused``: camera BEV and LiDAR BEV, concatenated and fused by a conv, then the BEV neck;
  * ``lidar`` / ``camera``: one branch, then the same fuser conv and neck;
  * ``precomputed``: returns ``batch.bev_features`` (e.g. from the real BEVFusion), checked for shape;
  * ``labels``: returns the ground-truth label raster ``batch.bev_labels`` as floats, area-resampled
    to the BEV grid (the upper bound of a perfect map-segmentation encoder).

Missing data (documented, tested): a camera with ``camera_valid`` False never reaches the image
network and adds nothing to the camera BEV (its calibration may be zeros); the other cameras'
contributions are unchanged. A sample with no valid camera has an all-zero camera BEV. A sweep with no
kept point (all ``lidar_mask`` False or out of range) gives an all-zero LiDAR BEV and no NaN.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf
from torch import nn

from bevtraj.data.schema import Batch
from bevtraj.model.sensor_encoder.augment import ImageAugmentation
from bevtraj.model.sensor_encoder.camera import CameraBEV
from bevtraj.model.sensor_encoder.config import SensorEncoderConfig
from bevtraj.model.sensor_encoder.fuser import ConvFuser
from bevtraj.model.sensor_encoder.lidar import LidarBEV
from bevtraj.model.sensor_encoder.neck import SecondFPN
from bevtraj.model.validate import all_finite


class SensorEncoder(nn.Module):
    """Batch -> B (B, C_bev, H, W) in the ego frame on the ``BEVGrid`` layout.

    Args:
        cfg: Encoder configuration (validated here).

    Attributes:
        out_channels: C_bev.
        grid: The output BEV grid.
    """

    def __init__(self, cfg: SensorEncoderConfig) -> None:
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        self.mode = cfg.mode
        self.grid = cfg.grid
        self.out_channels = cfg.bev_channels
        self.uses_lidar = cfg.mode in ("fused", "lidar")
        self.uses_camera = cfg.mode in ("fused", "camera")
        self.lidar: LidarBEV | None = LidarBEV(cfg.lidar, self.grid) if self.uses_lidar else None
        self.augment: ImageAugmentation | None = None
        self.camera: CameraBEV | None = None
        if self.uses_camera:
            self.augment = ImageAugmentation(cfg.augment, (cfg.camera.image_height, cfg.camera.image_width))
            self.camera = CameraBEV(cfg.camera, self.grid)
        self.fuser: ConvFuser | None = None
        self.neck: SecondFPN | None = None
        if cfg.reads_sensors:
            in_ch = ([self.camera.out_channels] if self.camera else []) + (
                [self.lidar.out_channels] if self.lidar else []
            )
            self.fuser = ConvFuser(in_ch, cfg.fuser_channels)
            self.neck = SecondFPN(
                cfg.fuser_channels,
                cfg.neck_channels,
                cfg.neck_layers,
                cfg.neck_strides,
                cfg.neck_upsample_channels,
                out_stride=1,
            )

    def lidar_bev(self, batch: Batch) -> torch.Tensor:
        """LiDAR branch output (B, C_lidar, H, W)."""
        if self.lidar is None:
            raise ValueError(f"sensor encoder mode {self.mode!r} has no LiDAR branch")
        points = batch.lidar
        if points is None:
            raise ValueError(
                f"batch.lidar is None, but sensor encoder mode {self.mode!r} needs a LiDAR sweep"
            )
        if points.dim() != 3 or points.shape[-1] != 5:
            raise ValueError(
                f"batch.lidar must be (B, P, 5) x, y, z, intensity, time_lag, got {tuple(points.shape)}"
            )
        mask = batch.lidar_mask
        if mask is None:
            mask = torch.ones(points.shape[:2], dtype=torch.bool, device=points.device)
        if mask.shape != points.shape[:2]:
            raise ValueError(f"batch.lidar_mask must be {tuple(points.shape[:2])}, got {tuple(mask.shape)}")
        return self.lidar(points, mask.bool())

    def camera_bev(self, batch: Batch) -> torch.Tensor:
        """Camera branch output (B, C_camera, H, W)."""
        if self.camera is None or self.augment is None:
            raise ValueError(f"sensor encoder mode {self.mode!r} has no camera branch")
        images, intr, c2e = batch.images, batch.intrinsics, batch.cam_to_ego
        if images is None or intr is None or c2e is None:
            raise ValueError(
                f"batch.images / intrinsics / cam_to_ego are missing, but sensor encoder mode {self.mode!r} "
                "needs cameras"
            )
        if images.dim() != 5 or images.shape[2] != 3:
            raise ValueError(f"batch.images must be (B, V, 3, H, W), got {tuple(images.shape)}")
        bv = images.shape[:2]
        if intr.shape != (*bv, 3, 3):
            raise ValueError(f"batch.intrinsics must be {(*bv, 3, 3)}, got {tuple(intr.shape)}")
        if c2e.shape != (*bv, 4, 4):
            raise ValueError(f"batch.cam_to_ego must be {(*bv, 4, 4)}, got {tuple(c2e.shape)}")
        valid = batch.camera_valid
        if valid is None:
            valid = torch.ones(bv, dtype=torch.bool, device=images.device)
        if valid.shape != bv:
            raise ValueError(f"batch.camera_valid must be {tuple(bv)}, got {tuple(valid.shape)}")
        valid = valid.bool()
        for name, tensor in (("intrinsics", intr), ("cam_to_ego", c2e)):
            if not all_finite(tensor[valid]):
                raise ValueError(f"batch.{name} has NaN or inf for a valid camera")
        net_images, img_aug = self.augment(images)
        return self.camera(net_images, intr, c2e, img_aug, valid)

    def forward(self, batch: Batch) -> torch.Tensor:
        if self.mode == "precomputed":
            return self._precomputed(batch)
        if self.mode == "labels":
            return self._labels(batch)
        assert self.fuser is not None and self.neck is not None
        maps = ([self.camera_bev(batch)] if self.uses_camera else []) + (
            [self.lidar_bev(batch)] if self.uses_lidar else []
        )
        return self.neck(self.fuser(maps))

    def _precomputed(self, batch: Batch) -> torch.Tensor:
        feats = batch.bev_features
        if feats is None:
            raise ValueError("batch.bev_features is None, but sensor encoder mode 'precomputed' reads it")
        want = (self.out_channels, self.grid.size, self.grid.size)
        if feats.dim() != 4 or tuple(feats.shape[1:]) != want:
            raise ValueError(
                f"batch.bev_features must be (B, {want[0]}, {want[1]}, {want[2]}) "
                f"(C_bev = out_channels, H = W = bev_size), got {tuple(feats.shape)}"
            )
        if not all_finite(feats):
            raise ValueError("batch.bev_features has NaN or inf")
        return feats.float()

    def _labels(self, batch: Batch) -> torch.Tensor:
        labels = batch.bev_labels
        if labels is None:
            raise ValueError("batch.bev_labels is None, but sensor encoder mode 'labels' reads it")
        if labels.dim() != 4 or labels.shape[1] != self.out_channels:
            raise ValueError(
                f"batch.bev_labels must be (B, {self.out_channels}, H, W), got {tuple(labels.shape)}"
            )
        bev = labels.float()
        size = self.grid.size
        if bev.shape[-2:] != (size, size):  # same extent, other resolution: average the cells
            bev = F.adaptive_avg_pool2d(bev, size)
        return bev


def build_sensor_encoder(cfg: SensorEncoderConfig | DictConfig | dict[str, Any]) -> SensorEncoder:
    """Build the encoder from a dataclass, an OmegaConf config of it, or a plain dict of its fields."""
    if not isinstance(cfg, SensorEncoderConfig):
        base = OmegaConf.structured(SensorEncoderConfig)
        merged = OmegaConf.merge(base, cfg)
        obj = OmegaConf.to_object(merged)
        assert isinstance(obj, SensorEncoderConfig)
        cfg = obj
    return SensorEncoder(cfg)
