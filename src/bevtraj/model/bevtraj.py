"""The full BEVTraj model: BEV -> Scene Context Encoder -> Iterative Deformable Decoder -> Prediction.

The incoming BEV (B, C_bev, H, W) is reduced to D channels by 1x1 conv + GroupNorm + ReLU, one copy
for the encoder and one for the decoder (paper / authors); with ``bev_reduction="none"`` both read
the C_bev-channel map itself (each deformable attention projects what it samples). Where the BEV
comes from, in order: the ``bev`` argument, the sensor encoder, ``batch.bev_features``, the
rasterised ``batch.bev_labels`` (as float). With ``cfg.use_bev`` False the BEV is never read
(trajectory-only variant).
"""

from __future__ import annotations

import weakref
from dataclasses import asdict
from typing import Any

import torch
from torch import nn

from bevtraj.data.schema import Batch
from bevtraj.model.bev_reduction import BEVReduction
from bevtraj.model.config import ModelConfig, resolve
from bevtraj.model.decoder.decoder import IterativeDeformableDecoder
from bevtraj.model.losses import bevtraj_loss
from bevtraj.model.scene_encoder.encoder import SceneContextEncoder
from bevtraj.model.validate import validate_batch, validate_bev
from bevtraj.nn.top_mode import with_top_mode
from bevtraj.prediction import Prediction, PredictionAux, SamplingLocations, predict_in_eval


class BEVTraj(nn.Module):
    """BEVTraj.

    Args:
        cfg: Model configuration (resolved here, see :func:`bevtraj.model.config.resolve`).
        sensor_encoder: Module mapping a :class:`Batch` to a (B, C_bev, H, W) ego-frame BEV map, or
            None (then the BEV comes from ``forward(bev=...)`` or the batch).
    """

    def __init__(self, cfg: ModelConfig, sensor_encoder: nn.Module | None = None) -> None:
        super().__init__()
        cfg = resolve(cfg)
        self.cfg = cfg
        out_channels = getattr(sensor_encoder, "out_channels", None)
        if sensor_encoder is not None and out_channels is not None and int(out_channels) != cfg.bev_channels:
            raise ValueError(
                f"sensor_encoder.out_channels {out_channels} != ModelConfig.bev_channels {cfg.bev_channels}"
            )
        self.sensor_encoder = sensor_encoder
        self.reduce = cfg.use_bev and cfg.bev_reduction == "conv"
        if self.reduce:
            self.encoder_reduce = BEVReduction(cfg.bev_channels, cfg.d_model, cfg.bev_norm_groups)
            self.decoder_reduce = BEVReduction(cfg.bev_channels, cfg.d_model, cfg.bev_norm_groups)
        self.encoder = SceneContextEncoder(cfg.encoder)
        self._checked: weakref.ref[Batch] | None = None
        self.decoder = IterativeDeformableDecoder(cfg)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_checked"] = None  # a weak reference neither pickles nor deep-copies
        return state

    def config_dict(self) -> dict[str, object]:
        """The resolved configuration as a plain dict (for checkpoints)."""
        return asdict(self.cfg)

    def _bev(self, batch: Batch, bev: torch.Tensor | None, first: torch.Tensor | None) -> torch.Tensor:
        """The BEV of every window, or with ``first`` (F,) of every distinct frame only."""
        if bev is None and self.sensor_encoder is not None:
            frames = batch if first is None else batch.select(first)  # encode each frame once
            bev = self.sensor_encoder(frames)
            validate_bev(bev, frames.batch_size, self.cfg.bev_channels, "sensor_encoder output")
            return bev
        name, from_batch = "bev", False  # batch fields were already checked for NaN / inf
        if bev is None and batch.bev_features is not None:
            bev, name, from_batch = batch.bev_features, "batch.bev_features", True
        if bev is None and batch.bev_labels is not None:
            bev, name, from_batch = batch.bev_labels.float(), "batch.bev_labels", True
        if bev is None:
            raise ValueError(
                "BEVTraj needs a BEV map: pass bev=, give a sensor_encoder, or provide batch.bev_features "
                "or batch.bev_labels (or set ModelConfig.use_bev False for the trajectory-only variant)"
            )
        validate_bev(bev, batch.batch_size, self.cfg.bev_channels, name, check_finite=not from_batch)
        return bev if first is None else bev.index_select(0, first)

    def forward(self, batch: Batch, bev: torch.Tensor | None = None) -> Prediction:
        """Predict K trajectories for each target.

        Args:
            batch: Input batch (agents_past (B, N, t, F) etc.; see :class:`Batch`).
            bev: (B, C_bev, H, W) ego-frame BEV map, or None (see the module docstring).

        Returns:
            :class:`Prediction` with trajs (B, K, T, 5), probs (B, K), goals (B, K, 2) (None with SGCP
            off) and ``aux`` (:class:`PredictionAux`): ``layer_trajs`` / ``layer_logits`` (ITP then
            each ITR layer), ``goal_fde`` (B, K) (None with SGCP off), ``dense_future`` (B, N, T, 4),
            ``references`` (B, K, 2) (ITP reference points, target frame), ``sgcp_token_positions``
            (B, Nq, 2) target frame (None without SGCP or BEV), ``encoder_bda_positions`` (B, Nm, 2)
            target frame and ``locations`` (:class:`SamplingLocations`, ego metres: ``encoder_bda`` /
            ``sgcp_bda`` per layer (B, Nq, heads, points, 2); ``itp`` (B, K, heads, points, 2);
            ``itr`` per layer (B, K, T', heads, points, 2)).

        Raises:
            ValueError: A wrong shape or NaN / inf in any input tensor (the message names it).
        """
        cfg = self.cfg
        validate_batch(batch, cfg.past_steps, cfg.future_steps)
        self._checked = weakref.ref(batch)  # loss() on this same batch need not check it again
        dtype = next(self.parameters()).dtype
        enc_bev = dec_bev = frames = None
        if cfg.use_bev:
            # Windows of one sensor frame share its map: encode, reduce and aggregate it once.
            shared = batch.frame_index()
            first, frames = shared if shared is not None else (None, None)
            raw = self._bev(batch, bev, first).to(dtype)
            # Channels-last: every deformable attention gathers per-cell channel vectors.
            if self.reduce:
                enc_bev, dec_bev = self.encoder_reduce(raw), self.decoder_reduce(raw)
            else:
                enc_bev = dec_bev = raw.contiguous(memory_format=torch.channels_last)
        ctx = self.encoder.encode(batch, enc_bev, frames)  # the batch was checked above
        pose = batch.target_to_ego.to(dtype)
        out = self.decoder(
            batch.agents_past[:, 0].to(dtype),
            batch.agents_past_valid[:, 0],
            pose,
            ctx.agent_features,
            ctx.agent_mask,
            dec_bev,
            frames,  # the decoder's attentions read each window's frame map in place
        )
        sgcp = out.sgcp
        aux = PredictionAux(
            layer_trajs=out.trajs,
            layer_logits=out.logits,
            goal_fde=out.goal_fde,
            goal_center=out.center,
            dense_future=ctx.dense_future,
            references=out.references,
            sgcp_token_positions=None if sgcp is None else sgcp.token_positions,
            encoder_bda_positions=ctx.bda_positions,
            locations=SamplingLocations(
                encoder_bda=ctx.bda_locations,
                sgcp_bda=[] if sgcp is None else sgcp.locations,
                itp=out.itp_locations,
                itr=out.itr_locations,
            ),
        )
        pred = Prediction(out.trajs[-1], out.logits[-1].softmax(-1), out.goals, aux)
        return pred if self.training else with_top_mode(pred, cfg.top_mode)

    def loss(self, pred: Prediction, batch: Batch) -> dict[str, torch.Tensor]:
        """Weighted loss terms and ``total`` (see :func:`bevtraj.model.losses.bevtraj_loss`).

        A batch is checked once: here only when it is not the one the last forward checked."""
        if self._checked is None or self._checked() is not batch:
            validate_batch(batch, self.cfg.past_steps, self.cfg.future_steps)
        return bevtraj_loss(pred, batch, self.cfg.loss)

    def predict(self, batch: Batch) -> Prediction:
        """Inference: eval mode, no gradients (the previous train/eval mode is restored)."""
        return predict_in_eval(self, batch)
