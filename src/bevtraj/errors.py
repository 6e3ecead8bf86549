"""The one base class of the failures a user's input causes (see the error boundary in :mod:`bevtraj.cli`).

Every expected failure (bad data, config, checkpoint, device, output path or argument) raises an
:class:`InputError` subclass whose message names the culprit (file, key, tensor or value) and what
is wrong with it; the command line prints that message as one line and exits with code 2. Any other
exception is a bug: the command line shows its traceback and asks for a report.
"""

from __future__ import annotations


class InputError(ValueError):
    """A failure caused by what the user gave; the message names the culprit and what is wrong."""


__all__ = ["InputError"]
