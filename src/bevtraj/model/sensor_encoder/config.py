"""Configuration of the sensor encoder: plain dataclasses usable as OmegaConf structured configs.

Two presets: ``"paper"`` (the authors' BEVFusion sizes: B = 512 x 128 x 128 over +-51.2 m, images
256 x 704, depth bins [1, 60) @ 0.5 m) and ``"tiny"`` (B = 32 x 64 x 64, 64 x 112 images, a few depth
bins; trains on two CPU cores).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from bevtraj.conventions import BEV_RANGE_M, BEV_SIZE, BEVClass
from bevtraj.geometry import BEVGrid
from bevtraj.model.presets import preset_config

MODES: tuple[str, ...] = ("fused", "lidar", "camera", "precomputed", "labels")


@dataclass
class LidarConfig:
    """LiDAR branch: pillars on a BEVGrid, PointNet pillar features, SECOND-like 2D backbone.

    Attributes:
        z_min: Lowest kept point height (ego frame, metres; the ground is at about 0). BEVFusion's
            [-5, 3] m is in the LiDAR frame, about 1.8 m above the ground: [-3, 5] m here.
        z_max: Highest kept point height (exclusive).
        pillar_factor: Pillars per BEV cell edge (pillar grid = BEVGrid(range, size * factor)).
        pillar_channels: Channels of the per-point / per-pillar features.
        backbone_channels: Channels of each backbone stage.
        backbone_layers: Extra 3x3 conv layers per stage (after its first, strided, conv).
        backbone_strides: Stride of each stage's first conv (relative to the previous stage).
        upsample_channels: Channels of each stage after it is brought back to the BEV resolution;
            the branch output has ``sum(upsample_channels)`` channels.
    """

    z_min: float = -3.0
    z_max: float = 5.0
    pillar_factor: int = 2
    pillar_channels: int = 64
    backbone_channels: list[int] = field(default_factory=lambda: [128, 256])
    backbone_layers: list[int] = field(default_factory=lambda: [3, 5])
    backbone_strides: list[int] = field(default_factory=lambda: [2, 2])
    upsample_channels: list[int] = field(default_factory=lambda: [128, 128])

    @property
    def out_channels(self) -> int:
        return sum(self.upsample_channels)


@dataclass
class CameraConfig:
    """Camera branch: ResNet-ish backbone (stride-8 features), LSS depth bins, lift-splat to BEV.

    Attributes:
        image_height: Network input height (after augmentation / resize).
        image_width: Network input width.
        backbone_channels: Channels of the four residual stages (strides 4, 8, 16, 32).
        backbone_blocks: Basic blocks per stage.
        feature_channels: Channels of the stride-8 image features (FPN output).
        depth_min: First depth bin's lower edge (metres along the optical axis).
        depth_max: Upper edge of the depth range (exclusive).
        depth_step: Depth bin width; bins are centred at ``depth_min + (k + 0.5) * depth_step``.
        z_min: Lowest kept frustum point height (ego frame).
        z_max: Highest kept frustum point height (exclusive).
        bev_channels: Channels splatted to BEV (the LSS context features).
        bev_factor: Splat cells per BEV cell edge; > 1 splats finer and downsamples with a strided conv.
        pretrained_path: Optional user-supplied backbone weights (``torch.load(weights_only=True)``).
    """

    image_height: int = 256
    image_width: int = 704
    backbone_channels: list[int] = field(default_factory=lambda: [64, 128, 256, 512])
    backbone_blocks: list[int] = field(default_factory=lambda: [2, 2, 2, 2])
    feature_channels: int = 256
    depth_min: float = 1.0
    depth_max: float = 60.0
    depth_step: float = 0.5
    z_min: float = -10.0
    z_max: float = 10.0
    bev_channels: int = 80
    bev_factor: int = 2
    pretrained_path: str | None = None

    @property
    def num_depth_bins(self) -> int:
        return round((self.depth_max - self.depth_min) / self.depth_step)


@dataclass
class AugmentConfig:
    """Image augmentation (train mode only): resize, crop, flip, small rotation.

    The eval transform resizes each image so it covers the network input and crops it (centred
    horizontally, bottom-aligned so the sky goes). Training draws, per image, a scale around that one,
    a crop offset, a horizontal flip and a rotation; the 3x3 matrix of the whole transform reaches the
    lift step, so geometry is never wrong. Points and trajectories are never augmented (as the paper).

    Attributes:
        enabled: Augment in train mode (eval mode never augments).
        resize_range: Scale factor range relative to the eval scale.
        crop_up_fraction: Max upward shift of the bottom-aligned crop, as a fraction of the input height.
        flip_prob: Probability of a horizontal flip.
        rotate_deg: Max absolute rotation (degrees) about the image centre.
    """

    enabled: bool = True
    resize_range: list[float] = field(default_factory=lambda: [0.9, 1.1])
    crop_up_fraction: float = 0.1
    flip_prob: float = 0.5
    rotate_deg: float = 5.4


@dataclass
class SensorEncoderConfig:
    """The whole sensor encoder.

    Attributes:
        mode: ``fused`` (cameras + LiDAR), ``lidar``, ``camera``, ``precomputed`` (``batch.bev_features``)
            or ``labels`` (the ground-truth label raster ``batch.bev_labels`` as the BEV: an upper
            bound on what a perfect map-segmentation encoder could give; ``len(BEVClass)`` channels).
        bev_range_m: Half extent R of the BEV grid (metres).
        bev_size: BEV cells per side (H = W).
        out_channels: C_bev of the output B; must equal ``sum(neck_upsample_channels)``.
        fuser_channels: Output channels of the concat + conv fuser.
        neck_channels: Channels of the BEV neck stages (SECOND).
        neck_layers: Extra 3x3 conv layers per neck stage.
        neck_strides: Stride of each neck stage's first conv.
        neck_upsample_channels: Channels of each neck stage after upsampling (concatenated: C_bev).
        lidar: LiDAR branch.
        camera: Camera branch.
        augment: Image augmentation.
    """

    mode: str = "fused"
    bev_range_m: float = BEV_RANGE_M
    bev_size: int = BEV_SIZE
    out_channels: int = 512
    fuser_channels: int = 256
    neck_channels: list[int] = field(default_factory=lambda: [128, 256])
    neck_layers: list[int] = field(default_factory=lambda: [5, 5])
    neck_strides: list[int] = field(default_factory=lambda: [1, 2])
    neck_upsample_channels: list[int] = field(default_factory=lambda: [256, 256])
    lidar: LidarConfig = field(default_factory=LidarConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)

    @property
    def grid(self) -> BEVGrid:
        """The output BEV grid."""
        return BEVGrid(self.bev_range_m, self.bev_size)

    @property
    def bev_channels(self) -> int:
        """Channels of the BEV this encoder hands to the model."""
        return len(BEVClass) if self.mode == "labels" else self.out_channels

    @property
    def reads_sensors(self) -> bool:
        """Whether the encoder needs LiDAR / camera inputs in the batch."""
        return self.mode in ("fused", "lidar", "camera")

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first inconsistent field."""
        if self.mode not in MODES:
            raise ValueError(f"SensorEncoderConfig.mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        BEVGrid(self.bev_range_m, self.bev_size)
        if self.out_channels < 1:
            raise ValueError(f"SensorEncoderConfig.out_channels must be >= 1, got {self.out_channels}")
        if not self.reads_sensors:
            return
        _check_stages("neck", self.neck_channels, self.neck_layers, self.neck_strides)
        if len(self.neck_upsample_channels) != len(self.neck_channels):
            raise ValueError("SensorEncoderConfig.neck_upsample_channels needs one entry per neck stage")
        if sum(self.neck_upsample_channels) != self.out_channels:
            raise ValueError(
                f"SensorEncoderConfig: sum(neck_upsample_channels) = {sum(self.neck_upsample_channels)} "
                f"must equal out_channels = {self.out_channels}"
            )
        if self.neck_strides[0] != 1:
            raise ValueError("SensorEncoderConfig.neck_strides[0] must be 1 (B keeps the BEV grid size)")
        _check_divisible("bev_size", self.bev_size, _prod(self.neck_strides))
        lid = self.lidar
        if self.mode in ("fused", "lidar"):
            if not lid.z_max > lid.z_min:
                raise ValueError(f"lidar.z_max ({lid.z_max}) must exceed lidar.z_min ({lid.z_min})")
            if lid.pillar_factor < 1:
                raise ValueError(f"lidar.pillar_factor must be >= 1, got {lid.pillar_factor}")
            _check_stages("lidar backbone", lid.backbone_channels, lid.backbone_layers, lid.backbone_strides)
            if len(lid.upsample_channels) != len(lid.backbone_channels):
                raise ValueError("lidar.upsample_channels needs one entry per backbone stage")
            _check_divisible(
                "bev_size * lidar.pillar_factor",
                self.bev_size * lid.pillar_factor,
                _prod(lid.backbone_strides),
            )
            stride = 1
            for s in lid.backbone_strides:
                stride *= s
                if stride % lid.pillar_factor and lid.pillar_factor % stride:
                    raise ValueError(
                        f"lidar: a backbone stage at stride {stride} cannot be resampled to the BEV grid "
                        f"(pillar_factor {lid.pillar_factor}); use strides that divide or are divided by it"
                    )
        cam = self.camera
        if self.mode in ("fused", "camera"):
            if cam.image_height % 8 or cam.image_width % 8:
                raise ValueError(
                    f"camera image size must be a multiple of 8, got {cam.image_height}x{cam.image_width}"
                )
            if len(cam.backbone_channels) != 4 or len(cam.backbone_blocks) != 4:
                raise ValueError("camera.backbone_channels and camera.backbone_blocks need 4 entries")
            if not (0 < cam.depth_min < cam.depth_max) or cam.depth_step <= 0 or cam.num_depth_bins < 1:
                raise ValueError(
                    f"camera depth bins need 0 < depth_min < depth_max and depth_step > 0, got "
                    f"[{cam.depth_min}, {cam.depth_max}) @ {cam.depth_step}"
                )
            if not cam.z_max > cam.z_min:
                raise ValueError(f"camera.z_max ({cam.z_max}) must exceed camera.z_min ({cam.z_min})")
            if cam.bev_factor < 1:
                raise ValueError(f"camera.bev_factor must be >= 1, got {cam.bev_factor}")
        aug = self.augment
        if len(aug.resize_range) != 2 or not 0 < aug.resize_range[0] <= aug.resize_range[1]:
            raise ValueError(
                f"augment.resize_range must be [lo, hi] with 0 < lo <= hi, got {aug.resize_range}"
            )


def _prod(values: list[int]) -> int:
    out = 1
    for v in values:
        out *= int(v)
    return out


def _check_stages(name: str, channels: list[int], layers: list[int], strides: list[int]) -> None:
    if not channels or len(channels) != len(layers) or len(channels) != len(strides):
        raise ValueError(f"{name}: channels, layers and strides need the same (non-zero) length")
    if min(channels) < 1 or min(layers) < 0 or min(strides) < 1:
        raise ValueError(f"{name}: channels and strides must be >= 1 and layers >= 0")


def _check_divisible(name: str, value: int, by: int) -> None:
    if value % by:
        raise ValueError(f"SensorEncoderConfig: {name} = {value} must be divisible by the total stride {by}")


def sensor_encoder_preset(name: str, **overrides: Any) -> SensorEncoderConfig:
    """The ``sensor`` section of ``bevtraj/configs/presets/NAME.yaml`` on the defaults, plus overrides.

    Args:
        name: Preset name.
        **overrides: Top-level fields to replace (e.g. ``mode="lidar"``).

    Returns:
        A validated :class:`SensorEncoderConfig`.
    """
    cfg = preset_config(name, "sensor", SensorEncoderConfig())
    for key, value in overrides.items():
        if not hasattr(cfg, key):
            raise ValueError(f"SensorEncoderConfig has no field {key!r}")
        setattr(cfg, key, value)
    cfg.validate()
    return cfg
