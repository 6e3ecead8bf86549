"""Checkpoints that are never half-written, and the checks run before a checkpoint is used.

* :class:`AtomicCheckpointIO` writes every checkpoint to a temporary file in the same folder,
  flushes it to disk and renames it over the target (``os.replace`` is atomic on POSIX and
  Windows), so an interruption at any moment leaves the previous ``last.ckpt`` intact.
* :func:`read_checkpoint` turns a truncated or foreign file into one clear :class:`CheckpointError`.
* :func:`check_compatible` compares the model/sensor configuration stored in a checkpoint with the
  configuration of the run that wants to use it, and names the keys that differ.
"""

from __future__ import annotations

import io
import os
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO

from bevtraj.errors import InputError

if TYPE_CHECKING:
    from bevtraj.train.config import ExperimentConfig

CONFIG_KEY = "bevtraj_config"
"""Checkpoint entry holding the resolved experiment configuration (a plain dict)."""
FORMAT_KEY = "bevtraj_format"
FORMAT_VERSION = 1
COMPATIBILITY_SECTIONS: tuple[str, ...] = ("preset", "model", "sensor")
"""Config sections that must match for a checkpoint's weights to fit the run's model."""


class CheckpointError(InputError):
    """A checkpoint that cannot be used: missing, truncated, not ours, or from another config."""


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder + fsync + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        # Interrupted (KeyboardInterrupt included) before the rename: the target is untouched.
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def atomic_write_text(path: str | Path, text: str) -> None:
    """UTF-8 text version of :func:`atomic_write_bytes`."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _fsync_dir(folder: Path) -> None:
    # Makes the rename itself durable; not possible on every platform (e.g. Windows).
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning checkpoint IO whose writes are atomic (see the module docstring)."""

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: Any, storage_options: Any | None = None
    ) -> None:
        if storage_options is not None:
            raise TypeError(f"AtomicCheckpointIO takes no storage_options, got {storage_options!r}")
        buffer = io.BytesIO()
        torch.save(checkpoint, buffer)
        atomic_write_bytes(path, buffer.getvalue())

    def load_checkpoint(
        self, path: Any, map_location: Any | None = None, weights_only: bool | None = None
    ) -> Any:
        # Also reads Lightning's own files (e.g. ddp_spawn's weights hand-over), so no bevtraj checks.
        return load_file(path, map_location=map_location or "cpu")


def load_file(path: str | Path, map_location: Any = "cpu") -> Any:
    """``torch.load`` (weights-only unpickler) with one clear error for a missing or broken file.

    Raises:
        CheckpointError: When the file is missing, empty, truncated or corrupt.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: no such file")
    if path.stat().st_size == 0:
        raise CheckpointError(f"checkpoint {path}: the file is empty (truncated write?)")
    try:
        # Only tensors and plain containers are stored (the config is a plain dict), so the safe
        # weights-only unpickler is enough.
        return torch.load(path, map_location=map_location, weights_only=True)
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError) as err:
        raise CheckpointError(f"checkpoint {path}: truncated or corrupt file ({_first_line(err)})") from err
    except Exception as err:  # the weights-only unpickler raises UnpicklingError and friends
        raise CheckpointError(
            f"checkpoint {path}: truncated or corrupt file, or not a checkpoint ({_first_line(err)})"
        ) from err


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def read_checkpoint(path: str | Path, map_location: Any = "cpu") -> dict[str, Any]:
    """Load a checkpoint written by ``bevtraj train``.

    Args:
        path: The ``.ckpt`` file.
        map_location: Passed to ``torch.load``.

    Returns:
        The checkpoint dict (``state_dict``, loop states, ``bevtraj_config`` ...).

    Raises:
        CheckpointError: When the file is missing, truncated/corrupt or not a bevtraj checkpoint.
    """
    checkpoint = load_file(path, map_location)
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
        raise CheckpointError(f"checkpoint {path}: not a Lightning checkpoint (no 'state_dict')")
    if CONFIG_KEY not in checkpoint:
        raise CheckpointError(
            f"checkpoint {path}: written without a bevtraj config (not from `bevtraj train`)"
        )
    return checkpoint


def checkpoint_config(checkpoint: Mapping[str, Any], path: str | Path = "<checkpoint>") -> dict[str, Any]:
    """The resolved experiment configuration stored in a checkpoint (a plain dict)."""
    config = checkpoint.get(CONFIG_KEY)
    if not isinstance(config, dict):
        raise CheckpointError(f"checkpoint {path}: '{CONFIG_KEY}' is missing or not a mapping")
    return config


def config_differences(stored: Any, current: Any, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two nested plain configs, as ``key: a != b``."""
    if isinstance(stored, Mapping) and isinstance(current, Mapping):
        out: list[str] = []
        for key in sorted(set(stored) | set(current), key=str):
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in stored:
                out.append(f"{name}: absent in the checkpoint")
            elif key not in current:
                out.append(f"{name}: absent in this config")
            else:
                out.extend(config_differences(stored[key], current[key], name))
        return out
    if isinstance(stored, list | tuple) and isinstance(current, list | tuple):
        if len(stored) == len(current):
            pairs = enumerate(zip(stored, current, strict=True))
            return [d for i, (a, b) in pairs for d in config_differences(a, b, f"{prefix}[{i}]")]
    if stored != current:
        return [f"{prefix}: checkpoint {stored!r} != config {current!r}"]
    return []


def check_compatible(
    checkpoint: Mapping[str, Any],
    current: Mapping[str, Any],
    path: str | Path = "<checkpoint>",
    sections: tuple[str, ...] = COMPATIBILITY_SECTIONS,
) -> None:
    """Raise :class:`CheckpointError` when the checkpoint was trained with another model config.

    Args:
        checkpoint: The loaded checkpoint.
        current: The run's resolved configuration as a plain dict.
        path: Shown in the message.
        sections: Top-level config sections that must be equal.
    """
    stored = checkpoint_config(checkpoint, path)
    diffs: list[str] = []
    for section in sections:
        diffs.extend(config_differences(stored.get(section), current.get(section), section))
    if diffs:
        shown = "; ".join(diffs[:6]) + (f"; ... ({len(diffs)} in all)" if len(diffs) > 6 else "")
        raise CheckpointError(f"checkpoint {path} was trained with a different config: {shown}")


def write_model_checkpoint(
    config: ExperimentConfig, path: str | Path, model: torch.nn.Module | None = None, seed: int = 0
) -> Path:
    """Save a model in the ``bevtraj train`` checkpoint format (state dict + resolved config).

    For pipelines that need a checkpoint before (or without) training: export and latency
    benchmarks, tests. ``bevtraj.load`` reads it like any trained checkpoint.

    Args:
        config: The experiment configuration the model is built from (stored in the file).
        path: The ``.ckpt`` to write (atomically).
        model: The model (default: ``build_model(config)`` with weights seeded by ``seed``).
        seed: Seed of the fresh weights.

    Returns:
        The path.
    """
    from bevtraj.train.config import to_dict
    from bevtraj.train.module import build_model

    if model is None:
        torch.manual_seed(seed)
        model = build_model(config)
    state = {f"model.{k}": v for k, v in model.state_dict().items()}
    buffer = io.BytesIO()
    torch.save(
        {"state_dict": state, CONFIG_KEY: to_dict(config), FORMAT_KEY: FORMAT_VERSION, "global_step": 0},
        buffer,
    )
    atomic_write_bytes(path, buffer.getvalue())
    return Path(path)
