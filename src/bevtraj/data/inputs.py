"""Which inputs a window offers at "now" (LiDAR, cameras, BEV labels) and which a model reads.

A sensor model cannot serve a window without its sensors: a fused checkpoint needs LiDAR and
cameras at "now", a LiDAR-only one a sweep, BEV pre-training a label raster. Real recordings lack
them often (Argoverse 2 logs without images, keyframes without a sweep file), so
:class:`~bevtraj.data.dataset.WindowDataset` selects such windows out with one warning, or refuses
the split when none is left, instead of letting them reach the model.

Lazy ``Scene.sensors`` mappings may answer :func:`inputs_at` cheaply through an
``inputs_at(step) -> frozenset[str]`` method (without reading a sweep or an image); other mappings
are asked for the frame itself.
"""

from __future__ import annotations

from collections.abc import Collection

from bevtraj.data.schema import Sample, Scene, SensorFrame

LIDAR = "lidar"
CAMERAS = "cameras"
BEV_LABELS = "bev_labels"
INPUTS: tuple[str, ...] = (LIDAR, CAMERAS, BEV_LABELS)

_ENCODER_INPUTS: dict[str, frozenset[str]] = {
    "fused": frozenset((LIDAR, CAMERAS)),
    "lidar": frozenset((LIDAR,)),
    "camera": frozenset((CAMERAS,)),
    "labels": frozenset((BEV_LABELS,)),
}
_CAMERA_FIELDS = ("images", "intrinsics", "cam_to_ego", "camera_valid")


def encoder_inputs(mode: str) -> frozenset[str]:
    """The inputs a sensor encoder of ``mode`` reads at "now" (none for ``precomputed``)."""
    return _ENCODER_INPUTS.get(mode, frozenset())


def frame_inputs(frame: SensorFrame) -> frozenset[str]:
    """The sensor inputs one loaded frame holds."""
    have = {LIDAR} if len(frame.lidar) else set()
    if frame.cameras:
        have.add(CAMERAS)
    return frozenset(have)


def inputs_at(scene: Scene, step: int) -> frozenset[str]:
    """The inputs ``scene`` offers at ``step``."""
    have: set[str] = {BEV_LABELS} if step in scene.bev_labels else set()
    sensors = scene.sensors
    if step in sensors:
        probe = getattr(sensors, "inputs_at", None)
        have |= probe(step) if callable(probe) else frame_inputs(sensors[step])
    return frozenset(have)


def describe(inputs: Collection[str]) -> str:
    """``lidar + cameras`` (in :data:`INPUTS` order)."""
    return " + ".join(name for name in INPUTS if name in inputs)


def keep_sensor_inputs(sample: Sample, inputs: Collection[str]) -> Sample:
    """Drop the sensor inputs of ``sample`` that are not in ``inputs`` (a LiDAR model gets no images).

    Batches stay uniform this way even when only some frames of a split have cameras.
    """
    if LIDAR not in inputs:
        sample.lidar = None
    if CAMERAS not in inputs:
        for name in _CAMERA_FIELDS:
            setattr(sample, name, None)
    return sample
