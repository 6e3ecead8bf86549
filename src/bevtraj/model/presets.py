"""The named model presets (``paper``, ``tiny``): their sizes live in ``bevtraj/configs/presets/*.yaml``.

Each file holds a ``model`` and a ``sensor`` section, merged onto the dataclass defaults (the paper's
values). Only owners are set there; the nested copies of ``d_model`` and of the BEV grid follow them
(``bevtraj.model.config.resolve``, ``bevtraj.train.derived.FOLLOWERS``).
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from typing import Any, Final, TypeVar

from omegaconf import OmegaConf

PRESETS: Final[tuple[str, ...]] = ("tiny", "paper")
"""Names of the packaged presets."""
SECTIONS: Final[dict[str, str]] = {"model": "model", "sensor": "sensor encoder"}
"""The sections of a preset file and what each configures."""

T = TypeVar("T")


@cache
def _preset_file(name: str) -> dict[str, Any]:
    text = (resources.files("bevtraj") / "configs" / "presets" / f"{name}.yaml").read_text()
    values = OmegaConf.to_container(OmegaConf.create(text))
    if not isinstance(values, dict) or set(values) - set(SECTIONS):
        raise ValueError(f"preset {name}: expected only the sections {', '.join(SECTIONS)}")
    return {str(key): value for key, value in values.items()}


def preset_config(name: str, section: str, default: T) -> T:
    """``default`` (a dataclass instance) with the preset file's ``section`` merged onto it.

    Args:
        name: Preset name (``PRESETS``).
        section: ``"model"`` or ``"sensor"``.
        default: The dataclass holding the defaults; unknown keys in the file are an error.

    Returns:
        A new instance of ``type(default)``.
    """
    if name not in PRESETS:
        known = ", ".join(PRESETS)
        raise ValueError(f"unknown {SECTIONS[section]} preset {name!r} (expected one of {known})")
    values = _preset_file(name).get(section, {})
    merged = OmegaConf.merge(OmegaConf.structured(default), values)
    out = OmegaConf.to_object(merged)
    assert isinstance(out, type(default))
    return out
