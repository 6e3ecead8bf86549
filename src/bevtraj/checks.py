"""Checks of what a user gives, run before any work: argument ranges, devices, output paths.

The argparse ``type=`` functions (:func:`int_at_least`, :func:`positive_float`, :func:`device`) refuse
a bad value while the command line is parsed; :func:`check_output_file` and
:func:`check_output_dir` refuse an output path that could not be written, so that no command
computes for minutes and then fails on its last line. None of them creates anything.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

from bevtraj.errors import InputError

DEVICE_TYPES: tuple[str, ...] = ("cpu", "cuda", "mps")


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def add_top_mode_argument(parser: argparse.ArgumentParser) -> None:
    """``--top-mode`` of the commands that load a checkpoint (default: its ``model.top_mode``)."""
    from bevtraj.nn.top_mode import TOP_MODES

    parser.add_argument(
        "--top-mode",
        choices=TOP_MODES,
        default=None,
        help="which mode of a checkpoint carries the highest probability: the classifier's argmax "
        "(probability) or the mode of least expected final displacement (expected_fde); default: "
        "the checkpoint's model.top_mode",
    )


def device(text: str) -> str:
    """An argparse type: a torch device this machine has (``cpu``, ``cuda``, ``cuda:1``, ``mps``)."""
    try:
        check_device(text)
    except InputError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def check_device(text: str) -> None:
    """Raise :class:`InputError` unless ``text`` names a torch device this machine has."""
    import torch

    try:
        dev = torch.device(text)
    except (RuntimeError, TypeError, ValueError):
        raise InputError(f"{text!r} is not a device; use {', '.join(DEVICE_TYPES)} or cuda:N") from None
    if dev.type not in DEVICE_TYPES:
        raise InputError(
            f"{text!r}: device type {dev.type!r} is not supported; use {', '.join(DEVICE_TYPES)}"
        )
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise InputError(f"{text}: CUDA is not available on this machine")
        count = torch.cuda.device_count()
        if dev.index is not None and dev.index >= count:
            raise InputError(f"{text}: this machine has {count} CUDA device(s) (cuda:0 .. cuda:{count - 1})")
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise InputError(f"{text}: MPS is not available on this machine")


def check_output_file(path: Path, what: str, suffixes: Sequence[str] = ()) -> Path:
    """Refuse an output file that could not be written (checked before the work starts).

    Args:
        path: The file to be written.
        what: How the user gave it (e.g. ``--out``), for the message.
        suffixes: Accepted file name endings (e.g. ``(".png",)``); empty = any.

    Returns:
        ``path``.

    Raises:
        InputError: A wrong suffix, an existing folder at ``path``, a file where a parent folder
            must be, or a parent folder without write permission.
    """
    path = Path(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise InputError(f"{what} {path}: the file name must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise InputError(f"{what} {path}: is a folder; give a file name inside it")
    _check_parents(path.parent, what, path)
    return path


def check_output_dir(folder: Path, what: str) -> Path:
    """Refuse an output folder that could not be created or written (see :func:`check_output_file`)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{what} {folder}: is a file, not a folder")
    _check_parents(folder, what, folder)
    return folder


def _check_parents(folder: Path, what: str, target: Path) -> None:
    """The nearest existing ancestor of ``folder`` must be a writable folder."""
    existing = folder
    while not existing.exists() and existing.parent != existing:
        existing = existing.parent
    if not existing.is_dir():
        raise InputError(f"{what} {target}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(f"{what} {target}: no permission to write in {existing}")
