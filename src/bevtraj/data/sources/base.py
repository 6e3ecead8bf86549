"""The one interface every dataset adapter implements, and the registry that builds them by name."""

from __future__ import annotations

import importlib
import inspect
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ClassVar

from bevtraj.data.schema import DataError, Scene, Window


class Source(ABC):
    """A dataset adapter: lists scenes of a split, loads them, and selects prediction windows.

    Subclasses set ``name`` and ``splits`` and register themselves with :func:`register_source`.

    Two capabilities decide which scene-level protocols (:mod:`bevtraj.eval.scene_eval`) a source
    can serve; both default to "no", so a new source must claim them:

    * ``all_agents``: its scenes hold every agent observed around the ego (not only the targets),
      which the multi-agent (``scene``) and occupancy protocols need;
    * ``bev_extent_m``: half side (metres) of the square around the ego that its sensors and
      annotations cover (the BEV), or None for a trajectory-only source; the ``occupancy``
      protocol needs it to be at least its grid's half extent.
    """

    name: ClassVar[str]
    splits: ClassVar[tuple[str, ...]]
    all_agents: ClassVar[bool] = False
    bev_extent_m: float | None = None

    def check_split(self, split: str) -> None:
        """Raise a clear error for an unknown split name."""
        if split not in self.splits:
            raise DataError(
                f"source {self.name!r} has no split {split!r}; known splits: {', '.join(self.splits)}"
            )

    def prepare(self, split: str) -> None:
        """Make ``split``'s scenes available before use (the embedded world generates its cache);
        a no-op for recorded data."""
        self.check_split(split)

    @abstractmethod
    def scene_names(self, split: str) -> list[str]:
        """Names of the scenes in ``split`` (sorted, deterministic)."""

    @abstractmethod
    def load_scene(self, name: str) -> Scene:
        """Load one scene; raise :class:`DataError` naming the file on bad input."""

    @abstractmethod
    def windows(self, scene: Scene, split: str) -> list[Window]:
        """This source's target selection: the (time, target) windows of ``scene`` in ``split``."""


_REGISTRY: dict[str, str] = {
    "scenarionet": "bevtraj.data.sources.scenarionet",
    "nuscenes": "bevtraj.data.sources.nuscenes",
    "av2": "bevtraj.data.sources.av2",
    "sim": "bevtraj.data.sources.sim",
}
_CLASSES: dict[str, type[Source]] = {}


def register_source(cls: type[Source]) -> type[Source]:
    """Class decorator: make ``cls`` buildable by :func:`make_source` under ``cls.name``."""
    _CLASSES[cls.name] = cls
    return cls


def parse_source_options(items: Sequence[str]) -> dict[str, Any]:
    """Command-line ``KEY=VALUE`` source options (dotted keys nest) -> constructor keyword arguments.

    Values are parsed as YAML scalars by OmegaConf (``6`` -> int, ``true`` -> bool, ``tiny`` -> str).
    """
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    for item in items:
        if "=" not in item:
            raise DataError(f"a source option wants KEY=VALUE, got {item!r}")
        if item.partition("=")[0].strip() == "root":
            raise DataError(f"--source-option {item}: give the dataset folder with --root")
    try:
        options = OmegaConf.to_container(OmegaConf.from_dotlist(list(items)))
    except OmegaConfBaseException as err:
        raise DataError(f"bad source option: {str(err).splitlines()[0]}") from err
    assert isinstance(options, dict)
    return {str(k): v for k, v in options.items()}


def source_names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def _factory(name: str) -> Callable[..., Source]:
    if name not in _REGISTRY:
        raise DataError(f"unknown source {name!r}; known sources: {', '.join(_REGISTRY)}")
    if name not in _CLASSES:
        importlib.import_module(_REGISTRY[name])
    return _CLASSES[name]


def source_options(name: str) -> tuple[str, ...]:
    """The options (constructor keywords besides ``root``) that source ``name`` takes.

    Raises:
        DataError: An unknown source.
    """
    return tuple(p for p in inspect.signature(_factory(name)).parameters if p != "root")


def make_source(name: str, /, root: str | Path | None = None, **options: Any) -> Source:
    """Build the adapter ``name`` (its module is imported on demand, so devkits stay optional).

    Raises:
        DataError: An unknown source, an option the source does not have, a missing root for a
            source that needs one, or (from the constructor) a bad option value.
    """
    factory = _factory(name)
    parameters = inspect.signature(factory).parameters
    known = source_options(name)
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise DataError(
            f"source {name!r} has no option {', '.join(map(repr, unknown))}; its options: {', '.join(known)}"
        )
    if root is None and "root" in parameters and parameters["root"].default is inspect.Parameter.empty:
        raise DataError(f"source {name!r} needs --root DIR (data.root in a training config)")
    return factory(root=root, **options) if root is not None else factory(**options)
