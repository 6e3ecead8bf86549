"""Scene Context Encoder (paper Sec. III-A): Pre-Encoder + PointNet-like encoder -> agent features,
BEV Deformable Aggregation (BDA) -> map tokens, local self-attention over both, dense future
prediction for every agent -> scene context.

The BDA lives here because the paper introduces it in the encoder; the decoder's Sparse Goal
Candidate Proposal reuses it (:mod:`bevtraj.model.decoder.sgcp`)."""

from bevtraj.model.scene_encoder.bda import BDAOutput, BEVDeformableAggregation
from bevtraj.model.scene_encoder.config import BDAConfig, EncoderConfig
from bevtraj.model.scene_encoder.dense_future import DenseFuture
from bevtraj.model.scene_encoder.encoder import SceneContext, SceneContextEncoder, last_valid_position
from bevtraj.model.scene_encoder.pointnet import PointNetEncoder, masked_max
from bevtraj.model.scene_encoder.pre_encoder import PreEncoder

__all__ = [
    "BDAConfig",
    "BDAOutput",
    "BEVDeformableAggregation",
    "DenseFuture",
    "EncoderConfig",
    "PointNetEncoder",
    "PreEncoder",
    "SceneContext",
    "SceneContextEncoder",
    "last_valid_position",
    "masked_max",
]
