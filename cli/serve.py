"""`ontime serve`: the fleet supervision service (REST, WebSockets, workers, dashboard)."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fastapi import FastAPI

    from service.lifespan import DashboardFactory

# The demo's default speed: scenario 4's margin turns negative 120 s into the mission;
# at 4x a visitor sees it half a minute after the start.
DEMO_SPEED = 4.0


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "serve",
        help="run the fleet supervision service",
        description=(
            "Run the REST and WebSocket API, the robot workers and the dashboard (at "
            "/dashboard/ on the API's port). With ONTIME_TOKEN set in the environment, every "
            "route but /healthz and /readyz needs 'Authorization: Bearer <token>' "
            "(ONTIME_READ_TOKEN, if set, opens the reads and the streams only); a browser opens "
            "/dashboard/?token=<token> once. A --host other than loopback is refused without "
            "ONTIME_TOKEN. Writes and WebSocket upgrades from another site's Origin get 403 "
            "unless that origin is given with --allow-origin (or ONTIME_ALLOW_ORIGIN, "
            "comma-separated). Without ONTIME_TOKEN, a request whose Host is not a loopback "
            "name, --host or one given with --allow-host (or ONTIME_ALLOW_HOST) gets 421: no "
            "page on another site reaches the service through DNS rebinding."
        ),
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="API port (default 8000)")
    p.add_argument(
        "--viser-port",
        type=int,
        default=8080,
        help="the dashboard's own port, on 127.0.0.1 only (default 8080; the next free one "
        "if taken); browsers reach it at /dashboard/ on --port",
    )
    p.add_argument(
        "--allow-origin",
        action="append",
        default=[],
        metavar="ORIGIN",
        help="another site allowed to write and open streams, as https://mes.example:8443 "
        "(repeatable)",
    )
    p.add_argument(
        "--allow-host",
        action="append",
        default=[],
        metavar="NAME",
        help="a name besides loopback and --host that the service answers to, as "
        "ontime.fab.example (repeatable; with ONTIME_TOKEN set, giving one pins the names)",
    )
    p.add_argument(
        "--db",
        default="ontime.db",
        help="the history: an SQLite file (default ontime.db) or a PostgreSQL URL, "
        "postgresql://user@host:port/dbname",
    )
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
    p.add_argument(
        "--history-days",
        type=float,
        default=30.0,
        help="days of history kept (missions, telemetry, events, alerts; default 30): a job "
        "deletes what is older at start and every hour",
    )
    p.add_argument(
        "--history-full-hours",
        type=float,
        default=1.0,
        help="hours of traces kept at the full rate (2 Hz of sim time, default 1); older "
        "traces keep their first and last samples, the first of each change of mode or "
        "leg, and one every --history-keep-every-s",
    )
    p.add_argument(
        "--history-detail-days",
        type=float,
        default=2.0,
        help="days of traces kept (default 2), and of the events that restate other rows "
        "(leg_completed, mission_completed, replanned, the margin alerts' events); the "
        "missions, their legs, forecasts, alerts and other events stay --history-days",
    )
    p.add_argument(
        "--history-keep-every-s",
        type=float,
        default=60.0,
        help="seconds of mission time between two samples of a decimated trace (default 60)",
    )
    p.add_argument(
        "--forecast-samples",
        type=int,
        default=1000,
        help="draws of a mission's forecast of lateness (default 1000, about 15 ms)",
    )
    p.add_argument(
        "--forecast-workers",
        type=int,
        default=None,
        help="processes that run the forecasts, off the event loop (default 2; 0: in the "
        "API's own process, on its event loop)",
    )
    p.add_argument(
        "--batch-min-robots",
        type=int,
        default=None,
        help="robots due together from which a worker steps them as one batch, their "
        "continuous part as arrays (default 8; 0: every robot on its own)",
    )
    p.add_argument(
        "--stuck-after-s",
        type=float,
        default=60.0,
        help="seconds of world time a robot on a mission may stand still, with no obstacle "
        "in its way, before a robot_stuck alert (default 60)",
    )
    p.add_argument(
        "--alert-webhook",
        action="append",
        default=[],
        metavar="URL",
        help="POST every alert as JSON to this http(s) URL, signed, retried until delivered "
        "(repeatable; the secret from ONTIME_ALERT_WEBHOOK_SECRET)",
    )
    p.add_argument(
        "--alert-webhook-secret",
        default=None,
        metavar="SECRET",
        help="the secret that signs the webhooks' deliveries (HMAC-SHA256); other users of "
        "this machine can read a command line: prefer ONTIME_ALERT_WEBHOOK_SECRET",
    )
    p.add_argument(
        "--alert-webhook-config",
        default=None,
        metavar="FILE",
        help="a YAML or JSON file of alert webhooks: {secret, webhooks: [URL or {url, "
        "secret}], timeout_s, retry_initial_s, retry_max_s}",
    )
    p.add_argument(
        "--workers", type=int, default=None, help="worker processes or actors (default: CPUs)"
    )
    p.add_argument(
        "--workers-on",
        default="processes",
        choices=["processes", "ray"],
        help="what runs the robots' workers: processes of this machine (default), or Ray "
        "actors (needs ontime[ray]), one per worker, spread over a cluster's nodes",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        metavar="HOST:PORT",
        help="with --workers-on ray, the Ray cluster to run on (the address 'ray start "
        "--head' prints); without it a local Ray instance on 127.0.0.1 starts and stops "
        "with the service",
    )
    p.add_argument(
        "--ray-node-ip",
        default=None,
        metavar="IP",
        help="with --ray-address, this machine's address in the cluster, where Ray would "
        "pick another (a machine with several addresses, or several Ray nodes on one); the "
        "service attaches to the Ray node of that address",
    )
    p.add_argument("--no-dashboard", action="store_true", help="do not start the dashboard")
    p.add_argument(
        "--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"]
    )
    p.add_argument(
        "--log-format",
        default="text",
        choices=["text", "json"],
        help="text: readable lines (default); json: one JSON object per line (time, level, "
        "logger, message, and robot_id, mission_id, request_id where they apply), uvicorn's "
        "access log included",
    )
    p.add_argument(
        "--mqtt-url",
        default=None,
        metavar="URL",
        help="the MQTT broker of the VDA 5050 vehicles, as mqtt://127.0.0.1:1883 (default: "
        "none, simulated robots only); needs --speed 1",
    )
    p.add_argument(
        "--mqtt-interface",
        default="uagv",
        metavar="NAME",
        help="the VDA 5050 interface name, the first level of the vehicles' topics (default uagv)",
    )
    p.set_defaults(handler=run)


def web_dashboard() -> DashboardFactory:
    """The dashboard the service feeds (web.dashboard; viser is imported only when it is on)."""
    from web.dashboard import Dashboard

    return Dashboard


def run(args: argparse.Namespace, extend_app: Callable[[FastAPI], None] | None = None) -> int:
    """Serve until SIGINT or SIGTERM; `extend_app` may add routes (the benchmark's baseline)."""
    import uvicorn

    from service.app import begin_shutdown, create_app
    from service.logs import TEXT_FORMAT, configure_json_logging
    from service.server import Server, stop_signals_end_cleanly
    from service.settings import SettingsError, build_settings
    from service.store import DatabaseUnusable, check_database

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
            workers_on=args.workers_on,
            ray_address=args.ray_address,
            ray_node_ip=args.ray_node_ip,
            allow_origins=args.allow_origin,
            allow_hosts=args.allow_host,
            history_days=args.history_days,
            history_full_hours=args.history_full_hours,
            history_keep_every_s=args.history_keep_every_s,
            history_detail_days=args.history_detail_days,
            forecast_samples=args.forecast_samples,
            forecast_workers=args.forecast_workers,
            stuck_after_s=args.stuck_after_s,
            batch_min_robots=args.batch_min_robots,
            alert_webhooks=args.alert_webhook,
            alert_webhook_secret=args.alert_webhook_secret,
            alert_webhook_config=args.alert_webhook_config,
            mqtt_url=args.mqtt_url,
            mqtt_interface=args.mqtt_interface,
        )
        check_database(settings.db)
    except (SettingsError, DatabaseUnusable) as exc:
        print(f"ontime serve: {exc}", file=sys.stderr)
        return 2
    if settings.workers_on == "ray":
        from service.workers.rayactors import RayUnavailable, check_ray

        try:
            check_ray(settings.ray_address)
        except RayUnavailable as exc:
            print(f"ontime serve: {exc}", file=sys.stderr)
            return 2
    log_config: dict[str, Any] | None = uvicorn.config.LOGGING_CONFIG
    if args.log_format == "json":
        configure_json_logging(args.log_level)
        log_config = None  # uvicorn's loggers go through the root's JSON handler
    else:
        logging.basicConfig(level=args.log_level.upper(), format=TEXT_FORMAT)
    app = create_app(settings, dashboard_factory=web_dashboard() if settings.dashboard else None)
    if extend_app is not None:
        extend_app(app)
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level=args.log_level,
        log_config=log_config,
        lifespan="on",
        timeout_graceful_shutdown=5,
        ws_ping_interval=20,
        # Compression is per connection: it would undo encoding each message once for all
        # clients (200 viewers of 100 robots: 80 MB/s through zlib, one core and more).
        ws_per_message_deflate=False,
    )
    server = Server(config, on_stop_signal=lambda: begin_shutdown(app))
    with stop_signals_end_cleanly():
        server.run()  # SIGINT and SIGTERM stop it gracefully: the lifespan ends everything
    return 0 if server.started else 1
