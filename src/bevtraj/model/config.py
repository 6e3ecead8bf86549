"""Configuration of the whole BEVTraj model: encoder + decoder + loss, with the ablation switches.

Plain dataclasses (int / float / bool / str / nested dataclass fields only), so they work as OmegaConf
structured configs. The top-level fields of :class:`ModelConfig` are the single source of truth for
sizes and switches shared by several modules (``d_model``, ``num_modes``, BEV range, ...):
:func:`resolve` copies them into the nested configs; the model always builds from ``resolve(cfg)``.

Switches (paper ablations):
  * ``pre_encoder``: Pre-Encoder on/off (component ablation, Table "impact of different components").
  * ``sgcp``: Sparse Goal Candidate Proposal on/off. Off = K learned mode queries (seeds plus the
    encoded target history) without goal proposal; ITP then uses K learnable per-mode anchor points
    (target frame, DAB-style) as its deformable reference points and positional queries, and the
    goal / displacement losses are zero.
  * ``positional_keys``: explicit positional keys in the ITP/ITR deformable attention (Table IX).
  * ``decoder.bev_attention``: ``"deformable"`` (paper) or ``"vanilla"``: ITP / ITR attend to every
    BEV cell with global attention instead (the runtime ablation, Table VII).
  * ``sgcp_reference``: which encodings of the target history predict the decoder-side BDA
    reference points: ``"ego"``, ``"target"`` or ``"both"`` (Table VIII).
  * ``use_bev``: False = trajectory-only variant: no BEV input, every BEV branch (encoder BDA,
    decoder BDA, deformable attention) is skipped; SGCP's mode queries cross-attend to the scene
    context C instead of BDA tokens.

Training-recipe switches (not in the paper; each measured by ``benchmarks/recipe_ablation.py``,
documented in docs/training.md; the ``paper`` preset keeps the paper's choice, ``tiny`` the measured
one):
  * ``normalize``: agent features and position heads in units of 10 m (:mod:`bevtraj.model.scaling`).
  * ``bev_reduction``: ``"conv"`` (paper: a 1x1 conv + GroupNorm + ReLU per branch maps the BEV to D
    channels over the whole map, for every window) or ``"none"``: every deformable attention reads the
    C-channel BEV directly through its own (linear) value projection, so no full-map work remains.
  * ``decoder.anchor``: ``"none"`` (paper: ITP means are absolute) or ``"goal"``: goals are offsets
    from the constant-velocity end point and ITP builds each mode on the constant-acceleration path
    that starts at the target's velocity and reaches that mode's goal (a residual on top).
  * ``decoder.goal_center``: with ``anchor="goal"``, what the goals (or, SGCP off, the anchors) are
    offsets from: ``"cv"``, the constant-velocity end point, or ``"learned"``, an end point regressed
    from the target's history and scene feature and trained on every sample
    (:class:`~bevtraj.model.decoder.anchor.LearnedCenter`, ``loss.center_weight``).
  * ``decoder.goal_offset``: with ``anchor="goal"``, how SGCP's goal head gives each goal's offset
    from that origin: ``"metres"`` (an offset in metres) or ``"speed"``: a part relative to the
    constant-velocity distance ``|v| H`` plus a part in metres
    (:func:`~bevtraj.model.decoder.anchor.speed_scaled_offsets`), so one mode can mean "stop
    halfway" or "turn left" at every speed, and an offset learned for fast targets no longer lands
    behind a standing one.
  * ``decoder.sgcp_context``: with BEV, SGCP's mode queries cross-attend to the scene context C (the
    encoded agents) as well as to the BDA tokens (paper: the BDA tokens only, so the goals see the
    other agents only as far as the BEV shows them; the trajectory-only variant attends to C).
  * ``decoder.cumulative``: ITP's per-step outputs are displacements summed over time.
  * ``decoder.steps_per_token``: ITP / ITR tokens stand for this many steps (paper: 1).
  * ``loss``: see :class:`LossConfig` (``recipe``, ``shared_winner``, ``goal_loss``).
  * ``top_mode``: ``"probability"`` (paper) or ``"expected_fde"``: in eval mode the mode of least
    expected final displacement under the predicted mixture takes the highest probability
    (:mod:`bevtraj.nn.top_mode`); every learned architecture of an experiment reads it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from bevtraj.conventions import BEV_RANGE_M, BEV_SIZE, FUTURE_STEPS, PAST_STEPS
from bevtraj.geometry import BEVGrid
from bevtraj.model.presets import preset_config
from bevtraj.model.scene_encoder.config import BDAConfig, EncoderConfig
from bevtraj.nn.global_attention import BEV_ATTENTIONS
from bevtraj.nn.top_mode import TOP_MODES

SGCP_REFERENCES: tuple[str, ...] = ("ego", "target", "both")


def _decoder_bda() -> BDAConfig:
    # Decoder-side BDA: always given reference points predicted from the target history.
    return BDAConfig(learnable_reference=False)


@dataclass
class DecoderConfig:
    """Iterative Deformable Decoder (SGCP -> ITP -> ITR).

    Attributes:
        num_heads: Heads of every attention in the decoder.
        ffn_dim: FFN hidden size.
        dropout: Dropout throughout the decoder.
        num_points: Deformable sampling points per head (ITP / ITR).
        deform_pe_temperature: Sine base of the deformable positional keys / queries.
        pe_temperature: Sine base of the goal / trajectory positional queries and token keys.
        history_step_dim: Per-step width of the target-history encoder before flattening over t.
        sgcp_layers: SGCP blocks (cross-attention to the BDA tokens, mode self-attention, FFN).
        sgcp_bda: Decoder-side BDA (its d_model / range / grid are set by :func:`resolve`).
        num_refine_layers: ITR layers L.
        bottleneck_dim: Per-step width of the ITP temporal bottleneck (D -> T x bottleneck -> D).
        cls_step_dim: Per-step width of the mode-score head.
        sigma_min: Floor of the predicted sigmas (metres).
        rho_max: Bound of |rho|.
        anchor_init_m: SGCP off only: the learnable per-mode anchors start uniform in this radius.
        anchor: ``"none"`` or ``"goal"`` (see the module docstring).
        goal_center: ``"cv"`` or ``"learned"`` (see the module docstring; needs ``anchor="goal"``).
        goal_offset: ``"metres"`` or ``"speed"`` (see the module docstring; ``"speed"`` needs
            ``anchor="goal"`` and SGCP).
        sgcp_context: SGCP's mode queries also attend to the scene context C (see the module
            docstring; needs SGCP and BEV).
        cumulative: ITP per-step outputs are displacements summed over time.
        steps_per_token: Future steps each ITP / ITR token stands for (paper: 1, a token per step;
            5 = 2 Hz tokens, 5x fewer decoder tokens; every step is still predicted).
        bev_attention: How ITP / ITR read the BEV: ``"deformable"`` (paper) or ``"vanilla"``
            (global attention over every cell, :mod:`bevtraj.nn.global_attention`; Table VII).
    """

    num_heads: int = 8
    ffn_dim: int = 512
    dropout: float = 0.1
    num_points: int = 6
    deform_pe_temperature: float = 20.0
    pe_temperature: float = 10000.0
    history_step_dim: int = 64
    sgcp_layers: int = 2
    sgcp_bda: BDAConfig = field(default_factory=_decoder_bda)
    num_refine_layers: int = 5
    bottleneck_dim: int = 32
    cls_step_dim: int = 32
    sigma_min: float = 0.01
    rho_max: float = 0.9
    anchor_init_m: float = 20.0
    anchor: str = "none"
    goal_center: str = "cv"
    goal_offset: str = "metres"
    sgcp_context: bool = False
    cumulative: bool = False
    steps_per_token: int = 1
    bev_attention: str = "deformable"


ANCHORS: tuple[str, ...] = ("none", "goal")
GOAL_CENTERS: tuple[str, ...] = ("cv", "learned")
GOAL_OFFSETS: tuple[str, ...] = ("metres", "speed")
LOSS_RECIPES: tuple[str, ...] = ("paper", "wta")
GOAL_LOSSES: tuple[str, ...] = ("squared", "smooth_l1")
MODE_TARGETS: tuple[str, ...] = ("posterior", "best")


@dataclass
class LossConfig:
    """Loss terms and weights.

    ``recipe="paper"`` is the paper's Sec. III-C (AutoBots multimodal loss with the posterior over
    modes); ``recipe="wta"`` trains winner-takes-all, as MTR and QCNet do: one winning mode per
    sample (least ADE + FDE of the means), SmoothL1 on its means, the Gaussian NLL of its sigmas and
    rho (means detached), and cross-entropy of the mode logits toward it, at every decoder layer.
    :func:`loss_preset` gives both with their weights (``loss=paper`` / ``loss=wta`` in a config).

    Attributes:
        recipe: ``"paper"`` or ``"wta"``.
        shared_winner: wta: one winner, picked on the final layer, for every layer and the goals
            (False: each layer picks its own, and the goal loss takes the nearest goal).
        goal_loss: ``"squared"`` (paper: squared L2) or ``"smooth_l1"`` of the goal error.
        goal_relax: Relaxed winner-takes-all for the goals (Rupprecht et al., ICCV 2017): the goal
            nearest to the truth gets weight ``1 - goal_relax`` and every other goal
            ``goal_relax / (K - 1)``, so a goal that is never the nearest still moves toward the
            futures instead of staying where it is (a dead mode); 0 (paper): only the nearest.
        mode_target: paper recipe: the mode probabilities are trained toward the likelihood
            ``"posterior"`` (paper, KL) or toward the ``"best"`` mode (least ADE + FDE, cross-entropy).
        goal_weight, disp_weight, dense_weight: Goal, displacement and dense-future weights.
        center_weight: ``decoder.goal_center="learned"``: weight of the learned center's error
            (SmoothL1 against the final GT position, whatever ``goal_loss`` is; every valid sample).
        multi_weight, nll_weight, kl_weight, entropy_weight, aux_weight: paper recipe.
        reg_weight, sigma_weight, cls_weight: wta recipe (means, sigmas, mode logits).
        smooth_l1_beta: SmoothL1 transition (metres) of the displacement, goal and wta terms.
    """

    recipe: str = "paper"
    shared_winner: bool = True
    goal_loss: str = "squared"
    goal_relax: float = 0.0
    mode_target: str = "posterior"
    goal_weight: float = 15.0
    center_weight: float = 15.0
    disp_weight: float = 5.0
    dense_weight: float = 1.0
    multi_weight: float = 1.0
    nll_weight: float = 1.0
    kl_weight: float = 10.0
    entropy_weight: float = 10.0
    aux_weight: float = 100.0
    reg_weight: float = 1.0
    sigma_weight: float = 0.1
    cls_weight: float = 1.0
    smooth_l1_beta: float = 1.0


def loss_preset(name: str) -> LossConfig:
    """``"paper"``: the paper's losses and weights exactly; ``"wta"``: the measured CPU recipe."""
    if name == "paper":
        return LossConfig()
    if name == "wta":
        return LossConfig(
            recipe="wta", shared_winner=True, goal_loss="smooth_l1", goal_weight=1.0, disp_weight=1.0
        )
    raise ValueError(f"unknown loss preset {name!r} (expected one of {', '.join(LOSS_RECIPES)})")


@dataclass
class ModelConfig:
    """The full model.

    Attributes:
        d_model: Token size D everywhere.
        num_modes: Modes K.
        past_steps: Past steps t.
        future_steps: Future steps T.
        bev_channels: Channels C of the incoming BEV map (sensor encoder output, precomputed features
            or the rasterised labels).
        bev_range_m: Half extent R of the BEV map.
        bev_size: Cells per side of the BEV map.
        bev_norm_groups: GroupNorm groups of the BEV channel reductions.
        bev_reduction: ``"conv"`` or ``"none"`` (see the module docstring).
        use_bev: False = trajectory-only variant.
        normalize: Inputs and position heads in units of 10 m (see the module docstring).
        pre_encoder: Pre-Encoder on/off.
        sgcp: SGCP on/off.
        positional_keys: Positional keys in the ITP/ITR deformable attention.
        sgcp_reference: ``"ego"`` | ``"target"`` | ``"both"``.
        encoder: Scene context encoder settings.
        decoder: Decoder settings.
        loss: Loss weights.
        top_mode: Which mode carries the highest probability in eval mode (:mod:`bevtraj.nn.top_mode`).
    """

    d_model: int = 256
    num_modes: int = 10
    past_steps: int = PAST_STEPS
    future_steps: int = FUTURE_STEPS
    bev_channels: int = 512
    bev_range_m: float = BEV_RANGE_M
    bev_size: int = BEV_SIZE
    bev_norm_groups: int = 32
    bev_reduction: str = "conv"
    use_bev: bool = True
    normalize: bool = False
    pre_encoder: bool = True
    sgcp: bool = True
    positional_keys: bool = True
    sgcp_reference: str = "both"
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    decoder: DecoderConfig = field(default_factory=DecoderConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    top_mode: str = "probability"

    @property
    def grid(self) -> BEVGrid:
        return BEVGrid(self.bev_range_m, self.bev_size)

    @property
    def bev_value_channels(self) -> int | None:
        """Channels of the BEV the deformable attentions read (None: D, the reduced map)."""
        return self.bev_channels if self.bev_reduction == "none" else None


BEV_REDUCTIONS: tuple[str, ...] = ("conv", "none")


def validate_config(cfg: ModelConfig) -> None:
    """Raise ValueError naming the field when the configuration cannot build a model."""
    if cfg.sgcp_reference not in SGCP_REFERENCES:
        raise ValueError(
            f"ModelConfig.sgcp_reference must be one of {SGCP_REFERENCES}, got {cfg.sgcp_reference!r}"
        )
    for name in ("d_model", "num_modes", "past_steps", "future_steps", "bev_channels", "bev_norm_groups"):
        if int(getattr(cfg, name)) < 1:
            raise ValueError(f"ModelConfig.{name} must be >= 1, got {getattr(cfg, name)}")
    if cfg.d_model % 4 != 0:
        raise ValueError(f"ModelConfig.d_model must be a multiple of 4 (sine encodings), got {cfg.d_model}")
    if cfg.d_model % cfg.decoder.num_heads != 0:
        raise ValueError(
            f"ModelConfig.d_model {cfg.d_model} is not divisible by decoder.num_heads {cfg.decoder.num_heads}"
        )
    if cfg.d_model % cfg.bev_norm_groups != 0:
        raise ValueError(
            f"ModelConfig.d_model {cfg.d_model} is not divisible by bev_norm_groups {cfg.bev_norm_groups}"
        )
    choices = (
        ("decoder.anchor", cfg.decoder.anchor, ANCHORS),
        ("decoder.goal_center", cfg.decoder.goal_center, GOAL_CENTERS),
        ("decoder.goal_offset", cfg.decoder.goal_offset, GOAL_OFFSETS),
        ("bev_reduction", cfg.bev_reduction, BEV_REDUCTIONS),
        ("loss.recipe", cfg.loss.recipe, LOSS_RECIPES),
        ("loss.goal_loss", cfg.loss.goal_loss, GOAL_LOSSES),
        ("loss.mode_target", cfg.loss.mode_target, MODE_TARGETS),
        ("decoder.bev_attention", cfg.decoder.bev_attention, BEV_ATTENTIONS),
        ("top_mode", cfg.top_mode, TOP_MODES),
    )
    for name, value, allowed in choices:
        if value not in allowed:
            raise ValueError(f"ModelConfig.{name} must be one of {allowed}, got {value!r}")
    if cfg.decoder.goal_offset == "speed" and (cfg.decoder.anchor != "goal" or not cfg.sgcp):
        raise ValueError(
            "ModelConfig.decoder.goal_offset='speed' needs decoder.anchor='goal' and sgcp=true "
            f"(got anchor {cfg.decoder.anchor!r}, sgcp {cfg.sgcp}): it shapes SGCP's goal offsets "
            "from the constant-velocity end point; set decoder.goal_offset=metres otherwise"
        )
    if cfg.decoder.sgcp_context and not (cfg.sgcp and cfg.use_bev):
        raise ValueError(
            "ModelConfig.decoder.sgcp_context=true needs sgcp=true and use_bev=true "
            f"(got sgcp {cfg.sgcp}, use_bev {cfg.use_bev}): without BEV, SGCP attends to the scene "
            "context already; set decoder.sgcp_context=false"
        )
    if not 0.0 <= cfg.loss.goal_relax < 1.0:
        raise ValueError(f"ModelConfig.loss.goal_relax must be in [0, 1), got {cfg.loss.goal_relax}")
    if cfg.decoder.goal_center == "learned" and cfg.decoder.anchor != "goal":
        raise ValueError(
            "ModelConfig.decoder.goal_center='learned' needs decoder.anchor='goal' "
            f"(got anchor {cfg.decoder.anchor!r}): the center is what the goals are offsets from; "
            "set decoder.goal_center=cv with that anchor"
        )
    spt = cfg.decoder.steps_per_token
    if spt < 1 or cfg.future_steps % spt:
        raise ValueError(
            f"ModelConfig.decoder.steps_per_token must divide future_steps {cfg.future_steps}, got {spt}"
        )
    if cfg.decoder.num_refine_layers < 0 or cfg.decoder.sgcp_layers < 1:
        raise ValueError("DecoderConfig: num_refine_layers must be >= 0 and sgcp_layers >= 1")


def resolve(cfg: ModelConfig) -> ModelConfig:
    """A copy with the shared top-level values pushed into the nested configs (the model builds from it).

    Raises:
        ValueError: When the configuration is inconsistent (see :func:`validate_config`).
    """
    validate_config(cfg)
    range_m, size = float(cfg.bev_range_m), int(cfg.bev_size)
    value_dim = cfg.bev_value_channels or 0
    enc_bda = replace(
        cfg.encoder.bda, d_model=cfg.d_model, value_dim=value_dim, range_m=range_m, grid_size=size
    )
    encoder = replace(
        cfg.encoder,
        d_model=cfg.d_model,
        past_steps=cfg.past_steps,
        future_steps=cfg.future_steps,
        use_pre_encoder=cfg.pre_encoder,
        normalize=cfg.normalize,
        use_bda=cfg.use_bev and cfg.encoder.use_bda,
        bda=enc_bda,
    )
    dec_bda = replace(
        cfg.decoder.sgcp_bda,
        d_model=cfg.d_model,
        value_dim=value_dim,
        learnable_reference=False,
        range_m=range_m,
        grid_size=size,
    )
    decoder = replace(cfg.decoder, sgcp_bda=dec_bda)
    return replace(cfg, encoder=encoder, decoder=decoder)


def model_preset(name: str) -> ModelConfig:
    """The ``model`` section of ``bevtraj/configs/presets/NAME.yaml`` on the defaults, resolved.

    ``"paper"``: the paper's sizes (D = 256, K = 10, T = 60, BEV 512 x 128 x 128 over ±51.2 m, ...) and
    its recipe with no switch on. ``"tiny"``: D = 64, K = 6, BEV 64 x 64, 1-2 layers each, and the
    recipe the CPU measurements support (``loss=paper`` in a config restores the paper's losses).
    """
    return resolve(preset_config(name, "model", ModelConfig()))
