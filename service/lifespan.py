"""The lifespan's services: one AsyncExitStack starts them in order and stops them in reverse."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import time
from collections.abc import Callable
from contextlib import AsyncExitStack
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import httpx

from service.api.dashboard import DashboardActions, Tickets
from service.api.streams import EncodedSnapshot
from service.clock import Clock, WorldClock
from service.collector import FleetCollector
from service.door import DASHBOARD_PATH
from service.fleet.core import Fleet, sleep_ticks
from service.fleet.forecastpool import ForecastPool
from service.fleet.holdups import traffic_ticks
from service.fleet.retention import prune_periodically
from service.hub import Hub, MessageSubscription
from service.messages import StreamMessage
from service.metrics import Metrics
from service.settings import Settings
from service.sink import StreamSink
from service.store import Store
from service.webhooks.sender import AlertWebhooks
from service.workers.backend import SimBackend, WorkerBackend
from service.workers.process import WorkerConfig
from service.workers.sim import REAL_SIM
from sim.fabmap import FabMap

if TYPE_CHECKING:
    from service.vda5050.bridge import VdaBridge

log = logging.getLogger(__name__)

TICK_S = 0.1  # [s] wall, fleet housekeeping period
TRAFFIC_S = 0.1  # [s] world, traffic decision period
MIN_TRAFFIC_WALL_S = 0.01  # [s] wall, the shortest traffic decision period
VEHICLE_TICK_S = 0.1  # [s] wall, the VDA 5050 vehicles' margins between their messages


class DashboardFactory(Protocol):
    """Builds the dashboard (not started): the floor, its host and port (viser moves on when
    the port is taken), the operator's actions, and whether the demo's controls show."""

    def __call__(
        self, fab_map: FabMap, host: str, port: int, actions: DashboardActions, demo: bool, /
    ) -> StreamSink: ...


def worker_config(settings: Settings, clock: Clock, index: int) -> WorkerConfig:
    return WorkerConfig(
        index=index,
        map_name=settings.map_name,
        clock=clock,
        telemetry_hz=settings.telemetry_hz,
        history_hz=settings.history_hz,
        checkpoint_s=settings.checkpoint_s,
        margin_thresholds=(0.0, settings.margin_recover_s),
        batch_min_robots=settings.batch_min_robots,
    )


@dataclass
class Services:
    settings: Settings
    clock: Clock
    store: Store
    hub: Hub
    fleet: Fleet
    backend: WorkerBackend
    metrics: Metrics = field(default_factory=Metrics)
    webhooks: AlertWebhooks | None = None  # the alert webhooks' senders
    dashboard: StreamSink | None = None
    dashboard_port: int | None = None  # viser's own port, on loopback
    dashboard_tickets: Tickets = field(default_factory=Tickets)
    dashboard_http: httpx.AsyncClient | None = None  # the proxy's client to viser
    # the encoded /ws/telemetry snapshots, per robot filter (api/streams.py)
    snapshots: dict[str | None, EncodedSnapshot] = field(default_factory=dict)
    stopping: bool = False  # a stop signal came: /readyz says so until the lifespan ends
    vehicles: VdaBridge | None = None  # the VDA 5050 vehicles, with an MQTT broker


async def start_services(
    settings: Settings,
    stack: AsyncExitStack,
    sim: SimBackend = REAL_SIM,
    clock: Clock | None = None,
    backend: WorkerBackend | None = None,
    metrics: Metrics | None = None,
    forecast_pool: ForecastPool | None = None,
    dashboard_factory: DashboardFactory | None = None,
) -> Services:
    """Start the store, the workers, the fleet, the dashboard; `stack` stops them.

    By default the robots run in worker processes on the wall clock; a test may pass its
    own `clock` and `backend` (service.workers.inprocess), and its `forecast_pool` (by
    default one of `settings.forecast_workers` processes, or none). `metrics` is the app's own
    (/metrics); the fleet feeds it and it reads the services at every scrape.
    `dashboard_factory` builds the dashboard that `settings.dashboard` asks for."""
    if settings.dashboard and dashboard_factory is None:
        raise ValueError(
            "The settings ask for a dashboard but none was given: pass its factory "
            "(create_app(..., dashboard_factory=...)) or turn the dashboard off (--no-dashboard)."
        )
    metrics = metrics if metrics is not None else Metrics()
    loop = asyncio.get_running_loop()
    fab_map = sim.load_map(settings.map_name)
    # workers on other machines share the Unix time base (NTP), not this one's monotonic
    base = time.time if settings.workers_on == "ray" else time.monotonic
    world: Clock = clock if clock is not None else WorldClock.start(settings.speed, base)

    store = Store(settings.db)
    store.start()
    stack.callback(store.close)

    hub = Hub()
    stack.callback(hub.close)

    if backend is None:
        backend = _worker_backend(settings, world, loop, sim)
    vehicles = _vehicles(settings, backend, world, loop, fab_map)
    if vehicles is not None:  # VDA 5050 vehicles beside the workers' robots
        backend = vehicles
    forecast_pool = await _start_forecast_pool(settings, fab_map, forecast_pool, stack)
    fleet = Fleet(settings, world, store, hub, fab_map, backend, metrics, forecast_pool, vehicles)
    stack.callback(fleet.shutdown)  # runs before the store closes: its writes get flushed
    await asyncio.to_thread(backend.start, fleet)
    stack.callback(backend.stop)  # runs before the fleet's shutdown: no record comes after it
    await asyncio.to_thread(fleet.load)

    webhooks = await _start_webhooks(settings, store, hub, world, metrics, stack)

    if vehicles is not None:
        _link_vehicles(vehicles, fleet, stack)

    services = Services(
        settings, world, store, hub, fleet, backend, metrics, webhooks=webhooks, vehicles=vehicles
    )
    stack.callback(metrics.watch(FleetCollector(fleet, backend, store, vehicles)))
    if settings.dashboard and dashboard_factory is not None:
        _start_dashboard(services, stack, loop, dashboard_factory)

    _start_tasks(fleet, world, settings.demo, stack)
    return services


def _worker_backend(
    settings: Settings, world: Clock, loop: asyncio.AbstractEventLoop, sim: SimBackend
) -> WorkerBackend:
    """The workers `settings` ask for, not started: Ray actors (connected to the cluster
    here) or processes of this machine."""
    if settings.workers_on == "ray":
        from service.workers.rayactors import RayBackend

        backend = RayBackend(
            settings.workers,
            lambda i: worker_config(settings, world, i),
            loop,
            sim,
            settings.ray_address,
            settings.ray_node_ip,
        )
        backend.connect()  # here, on the main thread: see its docstring
        return backend
    from service.workers.pool import WorkerPool

    return WorkerPool(settings.workers, lambda i: worker_config(settings, world, i), loop, sim)


def _vehicles(
    settings: Settings,
    backend: WorkerBackend,
    world: Clock,
    loop: asyncio.AbstractEventLoop,
    fab_map: FabMap,
) -> VdaBridge | None:
    """The VDA 5050 vehicles in front of `backend`, with their MQTT link (not yet run), when
    `settings` name a broker."""
    if settings.mqtt is None:
        return None
    from service.vda5050.bridge import VdaBridge
    from service.vda5050.client import MqttLink

    vehicles = VdaBridge(
        backend, world, loop, settings.mqtt_interface, fab_map.name, settings.history_hz
    )
    vehicles.outbox.link = MqttLink(
        settings.mqtt, settings.mqtt_interface, vehicles.on_message, f"ontime-{os.getpid()}"
    )
    return vehicles


async def _start_forecast_pool(
    settings: Settings, fab_map: FabMap, given: ForecastPool | None, stack: AsyncExitStack
) -> ForecastPool | None:
    """The forecasts' processes (`given`, else `settings.forecast_workers` of them, or none),
    warmed up; `stack` closes them."""
    pool = given
    if pool is None and settings.forecast_workers > 0:
        pool = ForecastPool(fab_map, settings.forecast_workers)
    if pool is not None:
        stack.callback(pool.close)  # after the fleet's shutdown: nothing awaits it
        await asyncio.to_thread(pool.warm)
    return pool


async def _start_webhooks(
    settings: Settings,
    store: Store,
    hub: Hub,
    world: Clock,
    metrics: Metrics,
    stack: AsyncExitStack,
) -> AlertWebhooks:
    """The alert webhooks, started. They deliver from the history (every alert is kept with
    its pending deliveries): what a stop left pending goes now. `stack` stops them first,
    before the store closes."""
    webhooks = AlertWebhooks(
        settings.alert_webhooks,
        settings.webhook_policy,
        store,
        hub,
        world,
        metrics,
        settings.history_days,
    )
    await webhooks.start()
    stack.push_async_callback(webhooks.stop)
    return webhooks


def _link_vehicles(vehicles: VdaBridge, fleet: Fleet, stack: AsyncExitStack) -> None:
    """Run the vehicles' MQTT link and their ticks, their alerts raised by `fleet`."""
    if vehicles.outbox.link is None:
        return
    vehicles.on_alerts = fleet.raise_alerts
    link = asyncio.create_task(vehicles.outbox.link.run(), name="ontime-mqtt")
    stack.push_async_callback(_cancel, link)
    ticks = asyncio.create_task(_vehicle_ticks(vehicles), name="ontime-vehicle-ticks")
    stack.push_async_callback(_cancel, ticks)


def _start_tasks(fleet: Fleet, world: Clock, demo: bool, stack: AsyncExitStack) -> None:
    """The fleet's periodic tasks (housekeeping, traffic, retention), the forecasts at start
    and the demo's missions when `demo`; `stack` cancels them."""
    ticker = asyncio.create_task(sleep_ticks(fleet, TICK_S), name="ontime-ticker")
    stack.push_async_callback(_cancel, ticker)
    # The traffic rules decide every 0.1 s of world time, at the laser rate (every 10 ms of
    # wall time at most, however fast the world runs).
    period = max(TRAFFIC_S / world.speed, MIN_TRAFFIC_WALL_S)
    traffic = asyncio.create_task(traffic_ticks(fleet.holdups, period), name="ontime-traffic")
    stack.push_async_callback(_cancel, traffic)
    retention = asyncio.create_task(prune_periodically(fleet.retention), name="ontime-retention")
    stack.push_async_callback(_cancel, retention)
    # the forecasts at start, kept for GET /history/forecast (in the pool, awaited)
    at_start = asyncio.create_task(fleet.missions.forecast_log.run(), name="ontime-start-forecasts")
    stack.push_async_callback(_cancel, at_start)
    if demo:
        from service.demo import run_demo

        task = asyncio.create_task(run_demo(fleet), name="ontime-demo")
        stack.push_async_callback(_cancel, task)


def _start_dashboard(
    services: Services,
    stack: AsyncExitStack,
    loop: asyncio.AbstractEventLoop,
    factory: DashboardFactory,
) -> None:
    s = services.settings
    dash = factory(
        services.fleet.fab_map,
        s.dashboard_host,
        s.viser_port,
        DashboardActions(services.fleet, s, services.dashboard_tickets, loop),
        s.demo,
    )
    dash.start()
    stack.callback(dash.stop)
    services.dashboard = dash
    services.dashboard_port = int(dash.port)
    services.dashboard_http = httpx.AsyncClient(timeout=httpx.Timeout(30.0, connect=5.0))
    stack.push_async_callback(services.dashboard_http.aclose)
    shown = "127.0.0.1" if s.host in ("0.0.0.0", "::") else s.host
    log.info(
        "dashboard at http://%s:%d%s/%s",
        f"[{shown}]" if ":" in shown else shown,
        s.port,
        DASHBOARD_PATH,
        " (open it once as /dashboard/?token=<token>)" if s.token is not None else "",
    )
    # The dashboard is one more subscriber of the hub, in this process: it gets the message
    # objects (nothing encoded for it, nothing decoded), subscribed before the snapshot is
    # taken, in the same loop turn, so that nothing falls between.
    hub = services.hub
    subs = [hub.subscribe_messages("telemetry"), hub.subscribe_messages("alerts")]
    for msg in services.fleet.snapshot():
        dash.publish(msg)
    for sub in subs:
        task = asyncio.create_task(_feed(sub, dash.publish), name="ontime-dashboard-feed")
        stack.push_async_callback(_cancel, task)


async def _feed(sub: MessageSubscription, publish: Callable[[StreamMessage], None]) -> None:
    while not sub.closed:
        for msg in await sub.next_batch():
            try:
                publish(msg)
            except Exception:  # the dashboard's bug must not stop its feed
                log.exception("The dashboard failed on a %s message.", type(msg).__name__)


async def _vehicle_ticks(vehicles: VdaBridge) -> None:
    """The VDA 5050 vehicles' margins between their messages, every TICK_S of wall time."""
    while True:
        await asyncio.sleep(VEHICLE_TICK_S)
        try:
            vehicles.tick()
        except Exception:
            log.exception("The VDA 5050 vehicles' tick failed.")


async def _cancel(task: asyncio.Task[object]) -> None:
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task
