"""Lines Lightning prints that tell the user nothing about the run.

Both Trainer builders (:func:`bevtraj.train.trainer.build_trainer` for forecasting,
:func:`bevtraj.train.pretrain.pretrain` for the sensor encoder) call :func:`quiet_lightning`;
:func:`bevtraj.train.trainer.fit` calls :func:`expect_eval_modules` for a frozen sensor encoder.
"""

from __future__ import annotations

import logging
import warnings

_LIGHTNING_ADVERT = "\U0001f4a1 Tip:"
"""How Lightning's advertisement for its cloud logger starts (printed at every Trainer)."""


class _DropAdvert(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith(_LIGHTNING_ADVERT)


def quiet_lightning() -> None:
    """Silence two lines Lightning prints on every run that tell the user nothing about it.

    The "Tip" that advertises Lightning's cloud logger, and the deprecation warning that
    Lightning's own pytree helper triggers in PyTorch (``isinstance(treespec, LeafSpec)``). Every
    other Lightning message and warning is kept. Idempotent.
    """
    from lightning_utilities.core import rank_zero

    if not any(isinstance(f, _DropAdvert) for f in rank_zero.log.filters):
        rank_zero.log.addFilter(_DropAdvert())
    warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated")


def expect_eval_modules(count: int) -> None:
    """Silence Lightning's "Found N module(s) in eval mode at the start of training" for N = ``count``.

    A frozen sensor encoder (``train.freeze_sensor``) is kept in eval mode on purpose; its modules
    are the ``count``. Any other number of modules in eval mode still warns. Idempotent.
    """
    if count < 1:
        raise ValueError(f"expect_eval_modules needs a positive count, got {count}")
    message = rf"Found {count} module\(s\) in eval mode at the start of training"
    warnings.filterwarnings("ignore", message=message)
