"""The service's settings: built once by a function from the CLI and the environment."""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from service.fleet.stuck import STUCK_AFTER_S, check_stuck_after
from service.hosts import host_name, is_loopback_name, normalize_origin
from service.store.location import Location, location_of
from service.vda5050.client import BrokerAddress
from service.webhooks.config import DeliveryPolicy, Webhook, WebhookConfigError, build_webhooks
from service.workers.stepping import MIN_BATCH

DEFAULT_MAX_BODY_BYTES = 1024 * 1024  # [B] 1 MiB, the largest request body accepted
# viser has no authentication of its own: it listens on this machine only, whatever --host
# says, and browsers reach it through the API's port at /dashboard/, behind the same door.
DASHBOARD_HOST = "127.0.0.1"
WILDCARD_HOSTS = frozenset({"0.0.0.0", "::"})  # bind addresses that name no host
MIN_HISTORY_DAYS = 1 / 24  # [days] an hour: the retention job runs once an hour
MAX_FORECAST_SAMPLES = 100_000  # a forecast's draws: 1000 take about 15 ms, this 1.5 s
DEFAULT_FORECAST_WORKERS = 2  # processes that forecast, off the event loop
MAX_FORECAST_WORKERS = 32
MAX_BATCH_MIN_ROBOTS = 100_000
DEFAULT_MQTT_INTERFACE = "uagv"  # the standard's example interface name
# an MQTT topic level: no wildcard, no separator, no NUL (VDA 5050 2.0, section 6.1)
TOPIC_LEVEL = re.compile(r"[^/#+\x00]{1,64}")


class SettingsError(ValueError):
    """Settings that the service refuses to start with; the message says what to change."""


@dataclass(frozen=True, slots=True)
class Settings:
    """Everything the app needs to know, passed in; nothing is read at import time."""

    host: str = "127.0.0.1"
    port: int = 8000
    viser_port: int = 8080
    db_path: Path = Path("ontime.db")  # the SQLite history file, unless db_url is set
    db_url: str | None = field(
        default=None, repr=False
    )  # a PostgreSQL history (may carry a password)
    speed: float = 1.0  # sim seconds per wall second
    map_name: str = "paper"
    demo: bool = False
    telemetry_hz: float = 10.0  # [Hz] pose messages per robot, wall clock
    history_hz: float = 2.0  # [Hz] telemetry rows kept per robot, sim clock
    dashboard: bool = True
    token: str | None = field(default=None, repr=False)  # ONTIME_TOKEN: reads and writes
    read_token: str | None = field(default=None, repr=False)  # ONTIME_READ_TOKEN: reads only
    allow_origins: tuple[str, ...] = ()  # other sites' origins allowed to write and stream
    allow_hosts: tuple[str, ...] = ()  # names besides loopback and --host that it answers to
    workers: int = 2  # worker processes (or Ray actors)
    # what runs the workers: processes of this machine, or Ray actors (`ray_address`: a
    # cluster's host:port; None, a local Ray instance started with the service)
    workers_on: Literal["processes", "ray"] = "processes"
    ray_address: str | None = None
    # this machine's address in the Ray cluster (None: the one Ray finds), for a machine
    # with several, or several Ray nodes on one
    ray_node_ip: str | None = None
    checkpoint_s: float = 1.0  # [s] sim time between checkpoints of a robot
    max_body_bytes: int = DEFAULT_MAX_BODY_BYTES
    margin_recover_s: float = 0.5  # [s] hysteresis: margin that re-arms margin_negative
    stream_send_timeout_s: float = 10.0  # [s] a WebSocket client that takes no data is dropped
    history_days: float = 30.0  # [days] history kept; the retention job deletes what is older
    # the traffic decisions: in a process of their own, or (a clock moved by hand, tests)
    # in a thread of the API process
    traffic_decider: Literal["process", "thread"] = "process"
    history_full_hours: float = 1.0  # [h] traces kept at the full rate; older ones decimated
    # [days] traces kept (decimated past history_full_hours), and the events that restate
    # other rows; the missions, legs, forecasts, alerts and other events stay history_days
    history_detail_days: float = 2.0
    history_keep_every_s: float = 60.0  # [s] of mission time: a decimated trace's spacing
    forecast_samples: int = 1000  # draws of a mission's forecast (about 15 ms per 1000)
    forecast_workers: int = (
        DEFAULT_FORECAST_WORKERS  # processes that forecast (0: on the event loop, as tests do)
    )
    stuck_after_s: float = STUCK_AFTER_S  # [s] world: a robot standing longer is robot_stuck
    # robots due together from which a worker steps them as one batch (0: one by one)
    batch_min_robots: int = MIN_BATCH
    alert_webhooks: tuple[Webhook, ...] = ()  # receivers of every alert, signed (README)
    webhook_policy: DeliveryPolicy = field(default_factory=DeliveryPolicy)  # timeout, retries
    # the MQTT broker of the VDA 5050 vehicles (None: simulated robots only), and the
    # interface name, the first level of their topics
    mqtt: BrokerAddress | None = None
    mqtt_interface: str = DEFAULT_MQTT_INTERFACE

    @property
    def db(self) -> Location:
        """Where the history is: the PostgreSQL URL when set, else the SQLite file."""
        return self.db_url if self.db_url is not None else self.db_path

    @property
    def checks_host(self) -> bool:
        """Whether the door refuses a foreign Host. Without ONTIME_TOKEN it must: the service
        trusts whoever reaches it, and a page on another site reaches it through a name of its
        own rebound to 127.0.0.1. With the token, that page holds no credential; the Host is
        checked only when --allow-host names the hosts to pin."""
        return self.token is None or bool(self.allow_hosts)

    @property
    def served_hosts(self) -> frozenset[str]:
        """The names besides loopback that the service answers to: --host (unless it is a
        wildcard address) and --allow-host, as `service.hosts.host_name` spells them."""
        names = set(self.allow_hosts)
        if self.host not in WILDCARD_HOSTS:
            names.add(self.host.lower().strip("[]").removesuffix("."))
        return frozenset(names)

    @property
    def dashboard_host(self) -> str:
        """The address viser binds: loopback, never --host."""
        return DASHBOARD_HOST


@contextmanager
def _refused(*errors: type[Exception]) -> Iterator[None]:
    """Turn `errors` raised in the block into a SettingsError with the same message."""
    try:
        yield
    except errors as exc:
        raise SettingsError(str(exc)) from None


def is_loopback(host: str) -> bool:
    """Whether `host` names only this machine (localhost or a loopback address)."""
    return is_loopback_name(host)


def _bare_host(given: str) -> str | None:
    """An --allow-host value as `host_name` spells it, or None unless it is a name alone."""
    name = host_name(given)
    bare = given.strip().lower().removesuffix(".").strip("[]")
    return name if name is not None and bare == name else None


def _listed(
    given: Sequence[str], from_env: str, parse: Callable[[str], str | None], problem: str
) -> list[str]:
    """The values of a repeatable option and of its comma-separated variable, each as
    `parse` spells it, once each, in order; a SettingsError (`problem` with the value) for
    one `parse` refuses."""
    out: list[str] = []
    for value in [*given, *(v for v in from_env.split(",") if v.strip())]:
        parsed = parse(value)
        if parsed is None:
            raise SettingsError(problem.format(value))
        if parsed not in out:
            out.append(parsed)
    return out


def _workers_on(
    workers_on: str, ray_address: str | None, ray_node_ip: str | None
) -> Literal["processes", "ray"]:
    """--workers-on checked, with --ray-address and --ray-node-ip (a SettingsError saying
    what to change)."""
    if workers_on == "processes":
        for name, value in (("--ray-address", ray_address), ("--ray-node-ip", ray_node_ip)):
            if value is not None:
                raise SettingsError(
                    f"{name} is given but the workers run as processes: add "
                    f"--workers-on ray, or leave {name} out."
                )
        return "processes"
    if workers_on != "ray":
        raise SettingsError(f"--workers-on must be processes or ray, got {workers_on!r}.")
    import importlib.util

    if importlib.util.find_spec("ray") is None:
        raise SettingsError(
            "--workers-on ray needs Ray, which is not installed: pip install 'ontime[ray]'."
        )
    if ray_node_ip is not None:
        import ipaddress

        try:
            ipaddress.ip_address(ray_node_ip)
        except ValueError:
            raise SettingsError(
                f"--ray-node-ip {ray_node_ip!r} must be an IP address of this machine, as 10.0.0.5."
            ) from None
        if ray_address is None:
            raise SettingsError(
                "--ray-node-ip is for joining a cluster: give its --ray-address too (a local "
                "instance is on 127.0.0.1)."
            )
    if ray_address is not None:
        from service.workers.rayactors import split_address

        with _refused(ValueError):
            split_address(ray_address)
    return "ray"


@dataclass(frozen=True, slots=True)
class _Access:
    """Who may reach the service: the two tokens, the other sites and the host names."""

    token: str | None
    read_token: str | None
    origins: tuple[str, ...]
    hosts: tuple[str, ...]


def _access(
    env: Mapping[str, str], host: str, allow_origins: Sequence[str], allow_hosts: Sequence[str]
) -> _Access:
    """The tokens from `env`, the allowed origins and hosts (options and variables), checked
    together with --host, which needs ONTIME_TOKEN beyond this machine."""
    token = env.get("ONTIME_TOKEN") or None
    read_token = env.get("ONTIME_READ_TOKEN") or None
    if read_token is not None and token is None:
        raise SettingsError(
            "ONTIME_READ_TOKEN is set without ONTIME_TOKEN: the writes would stay open. "
            "Set ONTIME_TOKEN as well, or unset ONTIME_READ_TOKEN."
        )
    if read_token is not None and read_token == token:
        raise SettingsError(
            "ONTIME_READ_TOKEN equals ONTIME_TOKEN: a reader could write. Give it its own value."
        )
    origins = _listed(
        allow_origins,
        env.get("ONTIME_ALLOW_ORIGIN", ""),
        normalize_origin,
        "--allow-origin {!r} is not an origin: give a scheme, a host and an optional port, "
        "nothing else, as in https://mes.fab.example:8443.",
    )
    hosts = _listed(
        allow_hosts,
        env.get("ONTIME_ALLOW_HOST", ""),
        _bare_host,
        "--allow-host {!r} is not a host name: give the name alone, without a scheme, a port "
        "or a path, as in ontime.fab.example.",
    )
    if not is_loopback(host) and token is None:
        raise SettingsError(
            f"--host {host} would expose the service beyond this machine without "
            "authentication: set ONTIME_TOKEN in the environment, or bind 127.0.0.1."
        )
    return _Access(token, read_token, tuple(origins), tuple(hosts))


def _check_clock_and_ports(speed: float, telemetry_hz: float, port: int, viser_port: int) -> None:
    """--speed and --telemetry-hz in their ranges, and the two ports TCP ports."""
    if not (speed > 0 and speed <= 1000):
        raise SettingsError(f"--speed must be in (0, 1000], got {speed}.")
    if not (telemetry_hz > 0 and telemetry_hz <= 100):
        raise SettingsError(f"--telemetry-hz must be in (0, 100], got {telemetry_hz}.")
    for name, value in (("--port", port), ("--viser-port", viser_port)):
        if not 0 <= value <= 65535:
            raise SettingsError(f"{name} must be a TCP port (0 to 65535), got {value}.")


def _check_history(days: float, full_hours: float, detail_days: float, keep_every_s: float) -> None:
    """The history's retention (--history-days, --history-full-hours, --history-detail-days
    and --history-keep-every-s) in its ranges, the detail kept at least as long as the
    full rate."""
    if not (days >= MIN_HISTORY_DAYS and days <= 36500):
        raise SettingsError(
            f"--history-days must be from {MIN_HISTORY_DAYS:.4f} (an hour, the retention "
            f"job's period) to 36500, got {days:g}."
        )
    if not (full_hours >= 1 and full_hours <= 36500 * 24):
        raise SettingsError(
            f"--history-full-hours must be from 1 (the retention job's period) to "
            f"{36500 * 24}, got {full_hours:g}."
        )
    if not (detail_days * 24 >= full_hours and detail_days <= 36500):
        raise SettingsError(
            f"--history-detail-days must be from --history-full-hours / 24 "
            f"({full_hours / 24:g}, the traces' full-rate window) to 36500, got "
            f"{detail_days:g}: raise it, or lower --history-full-hours."
        )
    if not (keep_every_s >= 1 and keep_every_s <= 3600):
        raise SettingsError(f"--history-keep-every-s must be from 1 to 3600, got {keep_every_s:g}.")


def _forecast_workers(samples: int, workers: int | None) -> int:
    """--forecast-samples checked, and --forecast-workers (its default when None)."""
    if not 1 <= samples <= MAX_FORECAST_SAMPLES:
        raise SettingsError(
            f"--forecast-samples must be from 1 to {MAX_FORECAST_SAMPLES}, got {samples}."
        )
    n_forecast = workers if workers is not None else DEFAULT_FORECAST_WORKERS
    if not 0 <= n_forecast <= MAX_FORECAST_WORKERS:
        raise SettingsError(
            f"--forecast-workers must be from 0 (forecasts on the event loop) to "
            f"{MAX_FORECAST_WORKERS}, got {n_forecast}."
        )
    return n_forecast


def _batch_min_robots(given: int | None) -> int:
    """--batch-min-robots (its default when None), checked."""
    batch_min_robots = MIN_BATCH if given is None else given
    if not 0 <= batch_min_robots <= MAX_BATCH_MIN_ROBOTS:
        raise SettingsError(
            f"--batch-min-robots must be from 0 (every robot stepped on its own) to "
            f"{MAX_BATCH_MIN_ROBOTS}, got {batch_min_robots}."
        )
    return batch_min_robots


def _webhooks(
    urls: Sequence[str], secret: str | None, config: str | Path | None, env: Mapping[str, str]
) -> tuple[tuple[Webhook, ...], DeliveryPolicy]:
    """The alert webhooks and their delivery policy, from the options, `env` and the file."""
    with _refused(WebhookConfigError):
        return build_webhooks(urls, secret, None if config is None else Path(config), env)


def _mqtt(url: str | None, interface: str, speed: float) -> BrokerAddress | None:
    """The VDA 5050 vehicles' broker (None without --mqtt-url), which needs the wall clock,
    and --mqtt-interface checked."""
    mqtt = None
    if url is not None:
        with _refused(ValueError):
            mqtt = BrokerAddress.parse(url)
        if speed != 1.0:
            raise SettingsError(
                f"--speed {speed:g} with --mqtt-url: a VDA 5050 vehicle moves on the wall "
                "clock, so the world must too. Leave --speed at 1."
            )
    if TOPIC_LEVEL.fullmatch(interface) is None:
        raise SettingsError(
            f"--mqtt-interface {interface!r} must be 1 to 64 characters without '/', "
            "'#' or '+', as in uagv."
        )
    return mqtt


@dataclass(frozen=True, slots=True)
class _Workers:
    """What runs the robots: how many workers, and on what."""

    count: int
    on: Literal["processes", "ray"]
    ray_address: str | None  # --ray-address without the spaces around it


def _workers(
    workers: int | None, workers_on: str, ray_address: str | None, ray_node_ip: str | None
) -> _Workers:
    """--workers (by default this machine's cores, up to 8) and --workers-on checked."""
    n_workers = workers if workers is not None else max(1, min(os.cpu_count() or 1, 8))
    if n_workers < 1:
        raise SettingsError(f"--workers must be at least 1, got {n_workers}.")
    on = _workers_on(workers_on, ray_address, ray_node_ip)
    return _Workers(n_workers, on, None if ray_address is None else ray_address.strip())


def build_settings(
    *,
    host: str = "127.0.0.1",
    port: int = 8000,
    viser_port: int = 8080,
    db_path: str | Path = "ontime.db",
    speed: float = 1.0,
    map_name: str = "paper",
    demo: bool = False,
    telemetry_hz: float = 10.0,
    dashboard: bool = True,
    workers: int | None = None,
    workers_on: str = "processes",
    ray_address: str | None = None,
    ray_node_ip: str | None = None,
    allow_origins: Sequence[str] = (),
    allow_hosts: Sequence[str] = (),
    history_days: float = 30.0,
    history_full_hours: float = 1.0,
    history_keep_every_s: float = 60.0,
    history_detail_days: float = 2.0,
    forecast_samples: int = 1000,
    forecast_workers: int | None = None,
    stuck_after_s: float = STUCK_AFTER_S,
    batch_min_robots: int | None = None,
    alert_webhooks: Sequence[str] = (),
    alert_webhook_secret: str | None = None,
    alert_webhook_config: str | Path | None = None,
    mqtt_url: str | None = None,
    mqtt_interface: str = DEFAULT_MQTT_INTERFACE,
    environ: Mapping[str, str] | None = None,
) -> Settings:
    """Check the options and read `ONTIME_TOKEN`, `ONTIME_READ_TOKEN`, `ONTIME_ALLOW_ORIGIN`
    and `ONTIME_ALLOW_HOST` (both comma-separated) and `ONTIME_ALERT_WEBHOOK_SECRET` from
    `environ` (the process's by default); the webhooks' file, if one is given."""
    env = os.environ if environ is None else environ
    access = _access(env, host, allow_origins, allow_hosts)
    _check_clock_and_ports(speed, telemetry_hz, port, viser_port)
    _check_history(history_days, history_full_hours, history_detail_days, history_keep_every_s)
    n_forecast = _forecast_workers(forecast_samples, forecast_workers)
    batch_min_robots = _batch_min_robots(batch_min_robots)
    with _refused(ValueError):
        check_stuck_after(stuck_after_s, "--stuck-after-s")
    hooks, policy = _webhooks(alert_webhooks, alert_webhook_secret, alert_webhook_config, env)
    mqtt = _mqtt(mqtt_url, mqtt_interface, speed)
    db = location_of(db_path)
    run_on = _workers(workers, workers_on, ray_address, ray_node_ip)
    return Settings(
        host=host,
        port=port,
        viser_port=viser_port,
        db_path=Path("ontime.db") if isinstance(db, str) else db,
        db_url=db if isinstance(db, str) else None,
        speed=speed,
        map_name=map_name,
        demo=demo,
        telemetry_hz=telemetry_hz,
        dashboard=dashboard,
        token=access.token,
        read_token=access.read_token,
        allow_origins=access.origins,
        allow_hosts=access.hosts,
        workers=run_on.count,
        workers_on=run_on.on,
        ray_address=run_on.ray_address,
        ray_node_ip=ray_node_ip,
        history_days=history_days,
        history_full_hours=history_full_hours,
        history_keep_every_s=history_keep_every_s,
        history_detail_days=history_detail_days,
        forecast_samples=forecast_samples,
        forecast_workers=n_forecast,
        stuck_after_s=stuck_after_s,
        batch_min_robots=batch_min_robots,
        alert_webhooks=hooks,
        webhook_policy=policy,
        mqtt=mqtt,
        mqtt_interface=mqtt_interface,
    )
