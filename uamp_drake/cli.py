"""The ``uamp`` command line: one sub-command per module in :mod:`uamp_drake.commands`.

User errors (a :class:`uamp_drake.errors.UampError`, a missing or unreadable file, a bad argument) end with one
line ``uamp: error: …`` on stderr and exit status 2; ``--debug`` (anywhere on the command line) shows the
traceback instead. Any other exception is an internal error: its traceback is printed and the status is 1.
"""

from __future__ import annotations

import argparse
import sys

from uamp_drake import commands
from uamp_drake._discovery import register_submodules, submodule_names
from uamp_drake.errors import UampError

#: file-system errors that are the user's to fix (a path that does not exist, is not readable, ...)
USER_OS_ERRORS = (FileNotFoundError, PermissionError, IsADirectoryError, NotADirectoryError)


class UampArgumentParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line ``uamp: error: …`` (exit status 2), like every user error."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"uamp: error: {message} (see `{self.prog} --help`)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``uamp`` parser; ``only`` registers just that sub-command (faster start, same parsing)."""
    parser = UampArgumentParser(
        prog="uamp",
        description="Uncertainty-aware manipulation planning on Drake (von Drigalski et al., RA-L 2022).",
    )
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of a user error (the option may also follow the command)")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    register_submodules(commands, subparsers, only)
    return parser


def user_error_message(err: BaseException) -> str | None:
    """The one-line message of a user error, or ``None`` if ``err`` is an internal error."""
    if isinstance(err, UampError):
        text = str(err)
    elif isinstance(err, USER_OS_ERRORS):
        where = f": {err.filename}" if err.filename else ""
        text = f"{err.strerror or err}{where}; check the path"
    else:
        return None
    return " ".join(text.split()) or type(err).__name__


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    first = argv[0] if argv else None  # the sub-command, when it comes first (it must precede its options)
    parser = build_parser(first if first in submodule_names(commands) else None)
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:  # --help, or a bad argument (already printed as one line)
        return done.code if isinstance(done.code, int) else 2
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except Exception as err:
        message = user_error_message(err)
        if message is None or debug:
            raise
        print(f"uamp: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
