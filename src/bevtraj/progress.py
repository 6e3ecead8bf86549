"""The one progress bar of every long-running command, with an ETA, and the global ``--quiet``.

Every loop that can run longer than a few seconds (scoring, predicting, pre-training, generating the
embedded world, indexing a split) wraps its iterable in :func:`progress`. With a known total the bar
shows ``done/total [elapsed<remaining, rate]``, the remaining time being the ETA. ``bevtraj --quiet``
calls :func:`set_quiet` before the command runs, which turns every bar off, whatever the command's
own ``--no-progress`` flag says. Bars go to stderr, so the results printed on stdout stay clean.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, TypeVar

from tqdm import tqdm

T = TypeVar("T")

BAR_FORMAT = (
    "{desc}: {percentage:3.0f}%|{bar:20}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}{postfix}]"
)
"""Bar layout: the ``<remaining`` part is the ETA (tqdm's estimate from the mean rate so far)."""

_state = {"quiet": False}


def set_quiet(quiet: bool) -> None:
    """Silence (True) or allow (False) every progress bar of the process."""
    _state["quiet"] = bool(quiet)


def is_quiet() -> bool:
    """Whether :func:`set_quiet` silenced the bars."""
    return _state["quiet"]


def progress(
    iterable: Iterable[T] | None = None,
    *,
    desc: str,
    total: int | float | None = None,
    unit: str = "it",
    enabled: bool = True,
    leave: bool = True,
    **kwargs: Any,
) -> tqdm[T]:
    """A tqdm bar with an ETA, off when ``enabled`` is False or the process is quiet.

    Args:
        iterable: What to iterate over (None: update the bar by hand with ``bar.update(n)``).
        desc: What is being done (``"evaluating"``).
        total: Number of units (default ``len(iterable)`` when it has one); without a total the bar
            shows a count and a rate but no ETA.
        unit: Name of one unit (``"window"``, ``"batch"``, ``"scene"``).
        enabled: The caller's own switch (e.g. ``not args.no_progress``).
        leave: Keep the finished bar on screen.
        **kwargs: Passed to ``tqdm``.

    Returns:
        The bar (iterate over it, or call ``update`` / ``set_postfix`` / ``close``).
    """
    if total is None and iterable is not None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    return tqdm(
        iterable,
        desc=desc,
        total=total,
        unit=unit,
        leave=leave,
        disable=not enabled or is_quiet(),
        bar_format=BAR_FORMAT if total else None,
        dynamic_ncols=True,
        **kwargs,
    )
