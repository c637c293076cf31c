"""The `ontime` command line: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import PackageNotFoundError, version


def _version() -> str:
    try:
        return version("ontime")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "0+unknown"


Handler = Callable[[argparse.Namespace], int]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ontime",
        description=(
            "Fleet supervision for four-mecanum-wheel fab transport robots: "
            "predicts each robot's lateness from its motion limits and re-plans to recover it."
        ),
    )
    parser.add_argument("--version", action="version", version=f"ontime {_version()}")
    parser.add_subparsers(dest="command", metavar="COMMAND")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 0
    return handler(args)


if __name__ == "__main__":
    sys.exit(main())
