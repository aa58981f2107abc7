"""Command-line interface: ``flexdeploy COMMAND ...`` (see ``flexdeploy --help``).

Exit codes: 0 success; 1 the simulation failed (the message says where and why: a time
integration that could not continue writes nothing, a finished run whose verdict is
``failed`` writes its files to look at); 2 bad input (one line naming the field, the value
and what is allowed; nothing is written).
"""

from __future__ import annotations

import argparse
import gc
import importlib
import sys

from .commands import COMMANDS
from .model import ConfigError

DESCRIPTION = ("Simulate the deployment of planar multi-link flexible structures with latching hinges, "
               "and plot, animate and analyse the results. Run 'flexdeploy COMMAND --help' for a command's "
               "options.")
EPILOG = ("exit codes: 0 success; 1 the simulation failed (the message says where and why); "
          "2 bad input (one line naming the field, the value and what is allowed; nothing is written).")


class _PlainTextFormatter(argparse.HelpFormatter):
    """Help in plain text: the reStructuredText literal marks of docstrings (````x````) dropped."""

    def _format_text(self, text: str) -> str:
        return super()._format_text(text.replace("``", ""))

    def _expand_help(self, action) -> str:
        return super()._expand_help(action).replace("``", "")


class _OneLineParser(argparse.ArgumentParser):
    """Bad command-line usage exits 2 with one line (no usage block), like bad input; help in
    plain text (the sub-command parsers are of this class too)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _PlainTextFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(commands: tuple[str, ...] = COMMANDS) -> argparse.ArgumentParser:
    """The parser of ``flexdeploy`` with the sub-commands ``commands`` (default: all)."""
    from . import __version__

    p = _OneLineParser(prog="flexdeploy", description=DESCRIPTION, epilog=EPILOG)
    p.add_argument("--version", action="version", version=f"flexdeploy {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for name in commands:
        importlib.import_module(f".commands.{name}", __package__).register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``), run the command, return its exit code.

    A command line that starts with a sub-command's name is parsed by a parser of that
    sub-command alone, which parses it as the whole parser would: the other sub-commands'
    modules are not imported (``sweep``'s imports the sweep file's reader)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser((argv[0],) if argv and argv[0] in COMMANDS else COMMANDS)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"flexdeploy: error: {exc}", file=sys.stderr)
        return 2


def entry() -> None:
    """The ``flexdeploy`` console script: :func:`main`, then exit with its code.

    ``gc.freeze()`` before the exit: the interpreter's last garbage collections walk every
    object that numba's type system and compiler left in the process, a sizeable part of a
    cold ``flexdeploy run`` (docs/performance.md, "Measurements behind the code"). Objects
    freed by reference counting are freed as usual and atexit
    handlers run; only garbage in reference cycles is no longer finalized at the exit
    (flexdeploy closes its files and removes its temporary directories before ``main``
    returns). ``main`` itself leaves the caller's collector alone."""
    code = main()
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    entry()
