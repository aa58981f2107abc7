"""Command-line interface: ``flexdeploy COMMAND ...`` (see ``flexdeploy --help``).

Exit codes: 0 success; 1 the simulation failed (the message says where and why; nothing
is written); 2 bad input (one line naming the field, the value and what is allowed;
nothing is written).
"""

from __future__ import annotations

import argparse
import gc
import importlib
import sys

from .commands import COMMANDS
from .model import ConfigError


class _OneLineParser(argparse.ArgumentParser):
    """Bad command-line usage exits 2 with one line (no usage block), like bad input."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = _OneLineParser(prog="flexdeploy", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"flexdeploy {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(f".commands.{name}", __package__).register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"flexdeploy: error: {exc}", file=sys.stderr)
        return 2


def entry() -> None:
    """The ``flexdeploy`` console script: :func:`main`, then exit with its code.

    ``gc.freeze()`` before the exit: the interpreter's last garbage collections walk every
    object that numba's type system and compiler left in the process, 0.4-0.5 s of a cold
    ``flexdeploy run`` of 2.2-2.8 s on the development machine (measured with and
    without ``os._exit`` after ``main``). Objects freed by reference counting are freed as usual and atexit
    handlers run; only garbage in reference cycles is no longer finalized at the exit
    (flexdeploy closes its files and removes its temporary directories before ``main``
    returns). ``main`` itself leaves the caller's collector alone."""
    code = main()
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    entry()
