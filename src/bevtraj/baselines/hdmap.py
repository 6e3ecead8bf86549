"""A learned HD-map baseline: a compact vector-map transformer (``bevtraj train hdmap``, ``--model hdmap``).

In the style of AutoBots / Wayformer, at the size of the tiny BEVTraj: every agent's 21-step history
(all :class:`~bevtraj.conventions.AgentFeature` columns, flattened) and every polyline piece of the
sample's vector-map crop (:mod:`bevtraj.data.map_crop`; its P points' positions and directions,
flattened, plus a map-type embedding) become D-wide tokens, each through an MLP. ``fusion="early"``
runs one transformer encoder over all tokens together (Wayformer's early fusion); ``fusion="late"``
encodes agents and map apart and only the decoder joins them. K learned mode queries, seeded with
the target's token, cross-attend to the scene tokens; each mode predicts per-step velocities
(integrated over time, as the plain MLP), sigmas, rho and a logit. Trained winner-takes-all like the MLP
(:func:`bevtraj.model.losses.wta_terms`). Output: :class:`bevtraj.prediction.Prediction`, scored
with BEVTraj's metrics.

The map is restricted to ``map_range_m`` around the ego (50 m by default, the paper's fair setting;
``inf`` for the whole map), both by the crop the data is cut with (:meth:`HDMapConfig.crop`) and by
the model itself (:mod:`bevtraj.baselines.hdmap_inputs`), which also masks agents beyond that range.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import torch
from torch import nn

from bevtraj.baselines.hdmap_inputs import POINT_FEATURES, agent_inputs, map_points
from bevtraj.baselines.velocity_modes import WTALossConfig, velocity_prediction, wta_loss
from bevtraj.conventions import FUTURE_STEPS, NUM_AGENT_FEATURES, PAST_STEPS
from bevtraj.data.map_crop import VectorMapConfig
from bevtraj.data.schema import Batch
from bevtraj.data.vector_map import MapType
from bevtraj.nn.mlp import MLP
from bevtraj.nn.top_mode import check_top_mode, with_top_mode
from bevtraj.prediction import Prediction, predict_in_eval

FUSIONS: tuple[str, ...] = ("early", "late")


@dataclass
class HDMapConfig(WTALossConfig):
    """The HD-map baseline (the ``hdmap`` section of an experiment config).

    The number of modes is the experiment's ``model.num_modes`` (one K for every model of a table).
    The map range lives here, not under ``model`` (BEVTraj's own section, which never reads a map).

    Attributes:
        map_range_m: Half side of the ego-centred square of map (and agents) the model sees, metres;
            ``inf`` for the full map.
        max_polylines: Polyline pieces per sample (M of the crop), nearest to the target first.
        points_per_polyline: Points per piece (P of the crop, >= 2).
        point_spacing_m: Resampling step along the polylines (metres).
        hidden_dim: Token width D.
        num_heads: Attention heads (divides hidden_dim).
        encoder_layers: Scene-encoder transformer layers (per modality with late fusion).
        decoder_layers: Mode-decoder layers (self-attention over modes, cross-attention to tokens).
        ffn_dim: Feed-forward width of every transformer layer.
        dropout: Dropout of the transformer layers.
        fusion: ``early`` (one encoder over agent and map tokens) or ``late`` (one per modality).

    The loss fields (``sigma_min``, ``reg_weight``, ...) are :class:`WTALossConfig`'s.
    """

    map_range_m: float = 50.0
    max_polylines: int = 128
    points_per_polyline: int = 20
    point_spacing_m: float = 1.0
    hidden_dim: int = 64
    num_heads: int = 4
    encoder_layers: int = 2
    decoder_layers: int = 2
    ffn_dim: int = 128
    dropout: float = 0.0
    fusion: str = "early"

    def validate(self) -> None:
        """Raise ValueError naming the first bad field."""
        checks = (
            ("map_range_m", self.map_range_m > 0 and not math.isnan(self.map_range_m)),
            ("max_polylines", self.max_polylines >= 1),
            ("points_per_polyline", self.points_per_polyline >= 2),
            ("point_spacing_m", 0 < self.point_spacing_m < float("inf")),
            ("hidden_dim", self.hidden_dim >= 1),
            ("num_heads", self.num_heads >= 1 and self.hidden_dim % self.num_heads == 0),
            ("encoder_layers", self.encoder_layers >= 1),
            ("decoder_layers", self.decoder_layers >= 1),
            ("ffn_dim", self.ffn_dim >= 1),
            ("dropout", 0 <= self.dropout < 1),
            ("fusion", self.fusion in FUSIONS),
            *self.loss_checks(),
        )
        for name, ok in checks:
            if not ok:
                extra = " (must divide hidden_dim)" if name == "num_heads" else ""
                extra = f" (one of {', '.join(FUSIONS)})" if name == "fusion" else extra
                raise ValueError(f"HDMapConfig.{name} is out of range{extra}, got {getattr(self, name)!r}")

    def crop(self) -> VectorMapConfig:
        """The vector-map crop the data must carry for this model."""
        return VectorMapConfig(
            range_m=float(self.map_range_m),
            max_polylines=self.max_polylines,
            points_per_polyline=self.points_per_polyline,
            point_spacing_m=self.point_spacing_m,
        )


def _encoder(cfg: HDMapConfig) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(
        cfg.hidden_dim, cfg.num_heads, cfg.ffn_dim, cfg.dropout, batch_first=True, norm_first=True
    )
    return nn.TransformerEncoder(layer, cfg.encoder_layers, enable_nested_tensor=False)


class HDMapBaseline(nn.Module):
    """The vector-map transformer with BEVTraj's model interface (``forward``, ``loss``, ``predict``).

    Args:
        cfg: Its configuration.
        num_modes: Modes K.
        top_mode: Which mode carries the highest probability in eval mode (:mod:`bevtraj.nn.top_mode`).

    Attributes:
        vector_map: The crop the data must carry (``evaluate`` and the data module read it).
        stats: Running counts of repaired map input (:class:`~bevtraj.baselines.hdmap_inputs.MapInputStats`).
    """

    def __init__(self, cfg: HDMapConfig, num_modes: int, top_mode: str = "probability") -> None:
        super().__init__()
        cfg.validate()
        self.top_mode = check_top_mode(top_mode)
        if num_modes < 1:
            raise ValueError(f"HDMapBaseline: num_modes must be >= 1, got {num_modes}")
        self.cfg = cfg
        self.num_modes = num_modes
        self.vector_map = cfg.crop()
        self.stats: Counter[str] = Counter()
        d = cfg.hidden_dim
        self.agent_encoder = MLP(PAST_STEPS * (NUM_AGENT_FEATURES + 1), d, d, 3, nn.ReLU)
        self.polyline_encoder = MLP(cfg.points_per_polyline * POINT_FEATURES, d, d, 3, nn.ReLU)
        self.map_type = nn.Embedding(len(MapType), d)
        self.modality = nn.Embedding(2, d)  # 0 = agent token, 1 = map token
        self.agent_self = _encoder(cfg)
        self.map_self = _encoder(cfg) if cfg.fusion == "late" else None
        self.mode_queries = nn.Parameter(torch.randn(num_modes, d) * 0.1)
        layer = nn.TransformerDecoderLayer(
            d, cfg.num_heads, cfg.ffn_dim, cfg.dropout, batch_first=True, norm_first=True
        )
        self.decoder = nn.TransformerDecoder(layer, cfg.decoder_layers)
        self.norm = nn.LayerNorm(d)
        self.head = MLP(d, d, FUTURE_STEPS * 5 + 1, 2, nn.ReLU)

    def tokens(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Encoded scene tokens (B, N + M, D) and their mask (B, N + M) (agents first, target at 0)."""
        dtype = self.mode_queries.dtype
        feats, agent_mask = agent_inputs(batch, self.cfg.map_range_m)
        agents = self.agent_encoder(feats.to(dtype)) + self.modality.weight[0]
        points, types, map_mask, stats = map_points(batch, self.cfg.map_range_m)
        for name, count in stats.as_counts().items():
            self.stats[name] += count
        kinds = types.clamp(0, len(MapType) - 1)
        polylines = self.polyline_encoder(points.flatten(2).to(dtype))
        polylines = polylines + self.map_type(kinds) + self.modality.weight[1]
        if self.map_self is None:
            tokens = torch.cat((agents, polylines), dim=1)
            mask = torch.cat((agent_mask, map_mask), dim=1)
            return self.agent_self(tokens, src_key_padding_mask=~mask), mask
        agents = self.agent_self(agents, src_key_padding_mask=~agent_mask)
        # A window without any map piece: one dummy key keeps the attention defined; it is masked
        # for the decoder below.
        empty = ~map_mask.any(dim=1)
        keys = map_mask.clone()
        keys[:, 0] |= empty
        polylines = self.map_self(polylines, src_key_padding_mask=~keys)
        return torch.cat((agents, polylines), dim=1), torch.cat((agent_mask, map_mask), dim=1)

    def forward(self, batch: Batch) -> Prediction:
        """trajs (B, K, T, 5), probs (B, K); aux ``layer_trajs`` / ``layer_logits`` (one layer)."""
        b, k = batch.batch_size, self.num_modes
        memory, mask = self.tokens(batch)
        queries = self.mode_queries[None].expand(b, -1, -1) + memory[:, :1]
        out = self.head(self.norm(self.decoder(queries, memory, memory_key_padding_mask=~mask)))
        logits = out[..., 0]
        raw = out[..., 1:].reshape(b, k, FUTURE_STEPS, 5)
        pred = velocity_prediction(raw, logits, self.cfg.sigma_min)
        return pred if self.training else with_top_mode(pred, self.top_mode)

    def loss(self, pred: Prediction, batch: Batch) -> dict[str, torch.Tensor]:
        """``reg``, ``sigma``, ``cls`` (weighted) and ``total`` (:func:`wta_loss`)."""
        return wta_loss(pred, batch, self.cfg)

    def predict(self, batch: Batch) -> Prediction:
        """Inference in eval mode without gradients."""
        return predict_in_eval(self, batch)


__all__ = ["FUSIONS", "HDMapBaseline", "HDMapConfig"]
