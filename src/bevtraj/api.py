"""The Python entry point: ``bevtraj.load(checkpoint)`` -> a predictor (docs/api.md).

    >>> import bevtraj
    >>> predictor = bevtraj.load("runs/tiny/checkpoints/best.ckpt")
    >>> pred = predictor.predict(batch)                    # a Batch of windows
    >>> pred = predictor.predict_scene(scene, time_index)  # every agent of one scene step

Both return a :class:`bevtraj.prediction.WorldPrediction`: trajectories, probabilities and goals
in each target's frame, plus the trajectories and goals in the world and ego frames.
"""

from __future__ import annotations

from pathlib import Path

import torch

from bevtraj.train.predictor import CheckpointPredictor


def load(
    checkpoint: str | Path, device: str | torch.device = "cpu", top_mode: str | None = None
) -> CheckpointPredictor:
    """Load a ``bevtraj train`` checkpoint as a predictor.

    The model is rebuilt from the configuration stored in the checkpoint, so nothing else is needed.

    Args:
        checkpoint: The ``.ckpt`` file (e.g. ``runs/tiny/checkpoints/best.ckpt``).
        device: Where the model runs (``"cpu"``, ``"cuda"``, ``"cuda:1"``); outputs come back on the CPU.
        top_mode: ``"probability"`` or ``"expected_fde"``: which mode carries the highest probability
            (``model.top_mode``, docs/training.md); None keeps the checkpoint's.

    Returns:
        A :class:`~bevtraj.train.predictor.CheckpointPredictor` with ``predict(batch)``,
        ``predict_scene(scene, time_index, agents=None)`` and ``bev(batch)``.

    Raises:
        bevtraj.train.checkpoint.CheckpointError: Missing, truncated or foreign file, or weights that
            do not fit the model of its configuration (a ``ValueError``; the message names the file).
    """
    return CheckpointPredictor(checkpoint, device, top_mode)
