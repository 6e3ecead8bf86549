"""The ``bevtraj`` command-line tool.

Each subcommand lives in its own module under :mod:`bevtraj.commands` and exposes
``add_parser(subparsers) -> argparse.ArgumentParser`` whose parser sets ``func=run``; the modules
are discovered here, so adding a command never touches this file. The global ``--quiet`` (before
the command) turns off every progress bar (:mod:`bevtraj.progress`) and sets the command's own
``--no-progress`` when it has one.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from bevtraj import commands
from bevtraj.data.schema import DataError
from bevtraj.progress import set_quiet


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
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
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    set_quiet(args.quiet)
    if args.quiet and hasattr(args, "no_progress"):
        args.no_progress = True
    try:
        return int(args.func(args) or 0)
    except (DataError, FileNotFoundError, NotADirectoryError) as err:
        # Bad input is reported as one line, never a traceback from deep inside numpy.
        print(f"bevtraj {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"bevtraj {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        set_quiet(False)
