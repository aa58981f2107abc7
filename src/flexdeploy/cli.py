"""Command-line interface: ``flexdeploy COMMAND ...`` (see ``flexdeploy --help``).

Exit codes: 0 success; 1 the simulation failed (the message says where and why; nothing
is written); 2 bad input (one line naming the field, the value and what is allowed;
nothing is written).
"""

from __future__ import annotations

import argparse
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
