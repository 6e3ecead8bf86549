"""Configuration of the scene context encoder (Pre-Encoder, BDA, local attention, dense future).

Plain dataclasses with defaults, usable as OmegaConf structured configs. Defaults are the paper's
sizes (Sec. IV-B: D = 256, 2 Pre-Encoder layers, 256 BDA queries x 3 layers, 6 local-attention
layers); where the paper is silent the authors' release fills in (8 heads x 6 points, FFN 512 in BDA,
k = 7 neighbours, sine temperature 20 for BDA positions). The ``tiny`` preset
(``configs/presets/tiny.yaml``) is the CPU size.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bevtraj.conventions import BEV_RANGE_M, BEV_SIZE, FUTURE_STEPS, NUM_AGENT_FEATURES, PAST_STEPS
from bevtraj.geometry import BEVGrid


@dataclass
class BDAConfig:
    """BEV Deformable Aggregation (encoder side; the decoder's SGCP builds its own copy).

    Attributes:
        d_model: Token size D.
        value_dim: Channels of the BEV map it reads (0: D, the map reduced to D channels; set by
            ``ModelConfig.bev_reduction``).
        num_queries: BA queries N_m.
        num_layers: Refinement layers.
        num_heads: Heads of self- and deformable attention.
        num_points: Sampling points per head.
        ffn_dim: Hidden size of each layer's FFN.
        dropout: Dropout in attention / FFN.
        range_m: Half extent R of the BEV map (metres).
        grid_size: Cells per side of the BEV map.
        positional_keys: Deformable attention with explicit positional keys (paper) or not (ablation).
        pe_temperature: Sine-encoding frequency base for reference positions.
        reference_init_extent: Learnable references start uniform in (-e, e) · R (normalised space).
        learnable_reference: Own learnable reference positions (encoder). False for a BDA that is
            always given ``reference_init`` (decoder side), so no parameter goes unused.
        detach_reference: Stop gradients through the reference chain between layers (DAB does;
            the authors' BDA does not).
    """

    d_model: int = 256
    value_dim: int = 0
    num_queries: int = 256
    num_layers: int = 3
    num_heads: int = 8
    num_points: int = 6
    ffn_dim: int = 512
    dropout: float = 0.1
    range_m: float = BEV_RANGE_M
    grid_size: int = BEV_SIZE
    positional_keys: bool = True
    pe_temperature: float = 20.0
    reference_init_extent: float = 0.9
    learnable_reference: bool = True
    detach_reference: bool = False

    @property
    def grid(self) -> BEVGrid:
        return BEVGrid(self.range_m, self.grid_size)


@dataclass
class EncoderConfig:
    """Scene context encoder.

    Attributes:
        d_model: Token size D.
        num_agent_features: Columns of ``agents_past`` (``AgentFeature``).
        past_steps: Past steps t.
        future_steps: Dense-future horizon T.
        use_pre_encoder: Temporal/social Pre-Encoder on (paper) or off (ablation: PointNet directly
            on the embedded steps).
        normalize: Agent features enter in units of 10 m and the dense future head predicts in them
            (:mod:`bevtraj.model.scaling`; set from ``ModelConfig.normalize``).
        pre_encoder_layers: Temporal+social layer pairs.
        pre_encoder_heads: Heads in the Pre-Encoder.
        pre_encoder_ffn_dim: FFN hidden size in the Pre-Encoder.
        pointnet_layers: Linear layers of the PointNet-like encoder before / after the first pool.
        use_bda: Aggregate the BEV into BDA tokens (False: agents only, for the trajectory-only model).
        bda: BDA settings (its d_model must equal ``d_model``).
        local_layers: Local self-attention layers.
        local_heads: Heads of local self-attention.
        local_k: Neighbours per token (itself included).
        local_ffn_dim: FFN hidden size of the local attention layers.
        pe_temperature: Sine-encoding base for token positions in local attention.
        position_scale_m: Metres mapped to 1 by the token-position sine encoding.
        dropout: Dropout throughout.
        target_patch: Points per side of the target-centred BEV patch added to the target's feature
            (:mod:`bevtraj.model.scene_encoder.target_patch`; a multiple of 4; 0 = off, the paper).
        target_patch_m: Half side R of that patch (x from -R/2 to 3R/2 ahead of the target, y ±R).
    """

    d_model: int = 256
    num_agent_features: int = NUM_AGENT_FEATURES
    past_steps: int = PAST_STEPS
    future_steps: int = FUTURE_STEPS
    use_pre_encoder: bool = True
    normalize: bool = False
    pre_encoder_layers: int = 2
    pre_encoder_heads: int = 8
    pre_encoder_ffn_dim: int = 512
    pointnet_layers: int = 3
    use_bda: bool = True
    bda: BDAConfig = field(default_factory=BDAConfig)
    local_layers: int = 6
    local_heads: int = 8
    local_k: int = 7
    local_ffn_dim: int = 1024
    pe_temperature: float = 10000.0
    position_scale_m: float = BEV_RANGE_M
    dropout: float = 0.1
    target_patch: int = 0
    target_patch_m: float = 32.0
