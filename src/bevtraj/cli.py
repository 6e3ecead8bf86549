"""The ``bevtraj`` command-line tool, and its one error-handling boundary.

Each subcommand lives in its own module under :mod:`bevtraj.commands` and exposes
``add_parser(subparsers) -> argparse.ArgumentParser`` whose parser sets ``func=run``; the modules
are discovered here, so adding a command never touches this file. The global ``--quiet`` (before
the command) turns off every progress bar (:mod:`bevtraj.progress`) and sets the command's own
``--no-progress`` when it has one.

Errors: every expected failure (an :class:`~bevtraj.errors.InputError` such as bad data, config,
checkpoint, device, output path or argument, or a missing / unreadable file) is one line on stderr,
``bevtraj COMMAND: error: ...``, and exit code 2. Warnings are one line each
(``bevtraj COMMAND: warning: ...``). Anything else is a bug: its traceback is shown, followed by a
line asking for a report, and the exit code is 1.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import traceback
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, NoReturn

from bevtraj import commands
from bevtraj.errors import InputError
from bevtraj.progress import set_quiet

EXPECTED_ERRORS: tuple[type[BaseException], ...] = (
    InputError,
    FileNotFoundError,
    NotADirectoryError,
    IsADirectoryError,
    PermissionError,
)
"""Exceptions reported as one line with exit code 2 (they name the file or value at fault)."""
BUG_REPORT = (
    "this is a bug in bevtraj, not in your input: please report it with the command line and the "
    "traceback above"
)


class UsageError(InputError):
    """A command line that argparse refuses (unknown flag, bad value, missing argument)."""

    def __init__(self, prog: str, message: str) -> None:
        super().__init__(message)
        self.prog = prog


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (raised as :class:`UsageError`, not exit 2).

    Every parser also records its own ``prog`` (e.g. ``bevtraj sim preview``) as ``args.command_prog``,
    the prefix of the error lines.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.set_defaults(command_prog=self.prog)

    def error(self, message: str) -> NoReturn:
        # argparse says "argument --x: problem"; the flag alone reads better on one line.
        raise UsageError(self.prog, message.removeprefix("argument "))


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="bevtraj",
        description="Map-free, sensor-based multimodal trajectory prediction in bird's-eye view.",
    )
    parser.add_argument(
        "-q", "--quiet", action="store_true", help="no progress bars (put it before the command)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns the exit code (0 done, 1 bug, 2 bad input, 130 interrupted)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as err:
        print(f"{err.prog}: error: {one_line(err)} (see {err.prog} --help)", file=sys.stderr)
        return 2
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    prog = str(args.command_prog)
    set_quiet(args.quiet)
    if args.quiet and hasattr(args, "no_progress"):
        args.no_progress = True
    with warnings_as_lines(prog):
        try:
            return int(func(args) or 0)
        except EXPECTED_ERRORS as err:
            print(f"{prog}: error: {one_line(err)}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print(f"{prog}: interrupted", file=sys.stderr)
            return 130
        except Exception:
            traceback.print_exc()
            print(f"{prog}: internal error: {BUG_REPORT}", file=sys.stderr)
            return 1
        finally:
            set_quiet(False)


def one_line(err: object) -> str:
    """The message of an exception or warning on one line (its type name when it has no message)."""
    text = " ".join(str(err).split())
    return text or type(err).__name__


@contextmanager
def warnings_as_lines(prog: str) -> Iterator[None]:
    """Show every warning raised inside as one ``PROG: warning: ...`` line on stderr."""

    def show(message: Warning | str, *args: Any, **kwargs: Any) -> None:
        print(f"{prog}: warning: {one_line(message)}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield
