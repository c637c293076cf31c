"""The `ontime` command line: one entry point, one module per subcommand."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from service.version import package_version

# Each module defines `add_parser(subparsers)`, which registers its parser and sets
# `handler` (a function of the parsed arguments returning the exit status). Modules
# import their heavy dependencies inside the handler so that `ontime --help` stays fast.
COMMAND_MODULES = (
    "cli.serve",
    "cli.simulate",
    "cli.paper",
    "cli.bench",
    "cli.openapi",
    "cli.db",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ontime",
        description=(
            "Fleet supervision for four-mecanum-wheel fab transport robots: predicts each "
            "robot's lateness from its motion limits and re-plans to recover it."
        ),
    )
    parser.add_argument("--version", action="version", version=f"ontime {package_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 0
    status: int = handler(args)
    return status


if __name__ == "__main__":
    sys.exit(main())
