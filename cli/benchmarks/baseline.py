"""`ontime serve` plus the benchmark's baseline route, POST /bench/parse, in the bench only."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from fastapi import FastAPI

from cli import serve
from cli.main import build_parser
from service.schemas import MissionCreate

PARSE_PATH = "/bench/parse"


def add_parse_route(app: FastAPI) -> None:
    """The baseline of POST /missions: the same body through the same app, parsed, no more."""

    @app.post(PARSE_PATH, include_in_schema=False)
    async def _bench_parse(body: MissionCreate) -> dict[str, int]:
        return {"waypoints": len(body.waypoints)}


def main(argv: Sequence[str]) -> int:
    """Run `ontime serve ARGV...` with the baseline route mounted on its app."""
    args = build_parser().parse_args(["serve", *argv])
    return serve.run(args, extend_app=add_parse_route)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
