"""BEVTraj: map-free, sensor-based multimodal trajectory prediction in bird's-eye view.

``bevtraj.load(checkpoint)`` returns a predictor (see :mod:`bevtraj.api` and docs/api.md); it is
imported on first use, so ``import bevtraj`` (and the command-line tool) stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"
__all__ = ["__version__", "load"]

if TYPE_CHECKING:
    from bevtraj.api import load


def __getattr__(name: str) -> Any:
    if name == "load":
        from bevtraj.api import load

        return load
    raise AttributeError(f"module 'bevtraj' has no attribute {name!r}")
