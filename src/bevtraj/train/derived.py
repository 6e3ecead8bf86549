"""Values of the experiment config that follow another key, and the refusal of a contradiction.

Some sizes exist in several nested configs because the modules built from them need them
(``model.encoder.d_model``, ``model.decoder.sgcp_bda.range_m``, ...). Each has one owner
(``model.d_model``, ``sensor.bev_range_m``, ...): :func:`bevtraj.train.config.finalize` copies the
owner's value into its followers. A follower that a config file or the command line sets to
another value than its owner would be overwritten without a word; :func:`contradiction` names it
so that the config loader refuses it, naming both keys.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, Final

from omegaconf import DictConfig, OmegaConf

FOLLOWERS: Final[dict[str, str]] = {
    "model.encoder.d_model": "model.d_model",
    "model.encoder.bda.d_model": "model.d_model",
    "model.decoder.sgcp_bda.d_model": "model.d_model",
    "model.encoder.past_steps": "model.past_steps",
    "model.encoder.future_steps": "model.future_steps",
    "model.encoder.use_pre_encoder": "model.pre_encoder",
    "model.encoder.normalize": "model.normalize",
    "model.encoder.bda.range_m": "sensor.bev_range_m",
    "model.encoder.bda.grid_size": "sensor.bev_size",
    "model.decoder.sgcp_bda.range_m": "sensor.bev_range_m",
    "model.decoder.sgcp_bda.grid_size": "sensor.bev_size",
    "model.bev_range_m": "sensor.bev_range_m",
    "model.bev_size": "sensor.bev_size",
    "model.bev_channels": "sensor.bev_channels",
}
"""Follower key -> the key that owns its value (``sensor.bev_channels``: the sensor encoder's
output channels, ``sensor.out_channels``, or the label raster's classes in ``sensor.mode=labels``)."""


SET_INSTEAD: Final[dict[str, str]] = {"sensor.bev_channels": "sensor.out_channels"}
"""Owners that are computed, not set: the key a user sets instead."""


def lookup(cfg: Any, key: str) -> Any:
    """``cfg.a.b.c`` for ``key = "a.b.c"`` (attributes of the nested dataclasses)."""
    value = cfg
    for part in key.split("."):
        value = getattr(value, part)
    return value


def set_followers(layers: Iterable[DictConfig]) -> dict[str, Any]:
    """The followers that ``layers`` (a config file, the command line) set, with the last value."""
    found: dict[str, Any] = {}
    for layer in layers:
        for key in FOLLOWERS:
            value = OmegaConf.select(layer, key, default=None)
            if value is not None:
                found[key] = value
    return found


def contradiction(cfg: Any, requested: Mapping[str, Any]) -> str | None:
    """The first follower whose requested value differs from its owner's final value, as a message.

    Args:
        cfg: The finalised :class:`bevtraj.train.config.ExperimentConfig`.
        requested: Follower key -> the value a config file or the command line gave it.

    Returns:
        ``"KEY=VALUE contradicts OWNER=FINAL; ..."`` or None when every follower agrees.
    """
    for key, value in requested.items():
        owner = FOLLOWERS[key]
        final = lookup(cfg, owner)
        same = float(value) == float(final) if isinstance(final, float) else value == final
        if not same:
            instead = SET_INSTEAD.get(owner, owner)
            return (
                f"{key}={value} contradicts {owner}={final}; {key} follows {owner}, so set {instead} instead"
            )
    return None
