"""`ontime serve`: the fleet supervision service (REST, WebSockets, workers, dashboard)."""

from __future__ import annotations

import argparse
import logging
import sys
from typing import Any

# The demo's default speed: scenario 4's margin turns negative 120 s into the mission;
# at 4x a visitor sees it half a minute after the start.
DEMO_SPEED = 4.0


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "serve",
        help="run the fleet supervision service",
        description=(
            "Run the REST and WebSocket API, the robot workers and the dashboard. "
            "With ONTIME_TOKEN set in the environment, every write and every WebSocket "
            "needs 'Authorization: Bearer <token>'; a --host other than loopback is "
            "refused without it."
        ),
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="API port (default 8000)")
    p.add_argument(
        "--viser-port",
        type=int,
        default=8080,
        help="dashboard port (default 8080; the next free one if taken)",
    )
    p.add_argument("--db", default="ontime.db", help="SQLite history file (default ontime.db)")
    p.add_argument(
        "--speed",
        type=float,
        default=None,
        help=f"sim seconds per wall second (default 1; {DEMO_SPEED:g} with --demo)",
    )
    p.add_argument("--map", default="paper", help="fab map: a name or a JSON file (paper)")
    p.add_argument(
        "--demo",
        action="store_true",
        help="three robots running the paper's scenarios 2, 3 and 4, over and over",
    )
    p.add_argument(
        "--telemetry-hz",
        type=float,
        default=10.0,
        help="pose messages per robot per second (default 10)",
    )
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: CPUs)")
    p.add_argument("--no-dashboard", action="store_true", help="do not start the dashboard")
    p.add_argument("--bench-endpoint", action="store_true", help=argparse.SUPPRESS)
    p.add_argument(
        "--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"]
    )
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    import uvicorn

    from service.app import create_app
    from service.settings import SettingsError, build_settings

    try:
        settings = build_settings(
            host=args.host,
            port=args.port,
            viser_port=args.viser_port,
            db_path=args.db,
            speed=args.speed if args.speed is not None else DEMO_SPEED if args.demo else 1.0,
            map_name=args.map,
            demo=args.demo,
            telemetry_hz=args.telemetry_hz,
            dashboard=not args.no_dashboard,
            workers=args.workers,
            bench_endpoint=args.bench_endpoint,
        )
    except SettingsError as exc:
        print(f"ontime serve: {exc}", file=sys.stderr)
        return 2
    logging.basicConfig(
        level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    config = uvicorn.Config(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level=args.log_level,
        lifespan="on",
        timeout_graceful_shutdown=5,
        ws_ping_interval=20,
        # Compression is per connection: it would undo encoding each message once for all
        # clients (200 viewers of 100 robots: 80 MB/s through zlib, one core and more).
        ws_per_message_deflate=False,
    )
    server = uvicorn.Server(config)
    server.run()  # handles SIGINT and SIGTERM: the lifespan then stops everything
    return 0 if server.started else 1
