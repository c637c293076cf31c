"""The FastAPI app: `create_app(settings)`; one lifespan owns everything it starts."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import AsyncIterator
from contextlib import AsyncExitStack, asynccontextmanager
from dataclasses import dataclass, field
from typing import Any

import httpx
from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from service import __doc__ as service_doc
from service.api import dashboard, history, missions, obstacles, robots, streams
from service.api.dashboard import DashboardActions, Tickets
from service.clock import WorldClock
from service.door import DASHBOARD_PATH, Door, document_access
from service.errors import Invalid, Refused, ServiceError
from service.fleet import Fleet, sleep_ticks
from service.hub import Hub
from service.limits import BodySizeLimit
from service.settings import Settings
from service.store import Store
from service.version import package_version
from service.worker import WorkerConfig

log = logging.getLogger(__name__)

TICK_S = 0.1  # [s] wall, fleet housekeeping period


@dataclass
class Services:
    settings: Settings
    clock: WorldClock
    store: Store
    hub: Hub
    fleet: Fleet
    pool: Any
    dashboard: Any = None
    dashboard_port: int | None = None  # viser's own port, on loopback
    dashboard_tickets: Tickets = field(default_factory=Tickets)
    dashboard_http: httpx.AsyncClient | None = None  # the proxy's client to viser


async def start_services(
    settings: Settings, stack: AsyncExitStack, sim_spec: str = "service.worker:default_sim"
) -> Services:
    """Start the store, the workers, the fleet, the dashboard; `stack` stops them."""
    from service.pool import WorkerPool

    loop = asyncio.get_running_loop()
    module_name, _, attr = sim_spec.partition(":")
    import importlib

    _, _, load_map = getattr(importlib.import_module(module_name), attr)()
    fab_map = load_map(settings.map_name)
    clock = WorldClock.start(settings.speed)

    store = Store(settings.db_path)
    store.start()
    stack.callback(store.close)

    hub = Hub()
    stack.callback(hub.close)
    fleet = Fleet(settings, clock, store, hub, fab_map)
    stack.callback(fleet.shutdown)  # runs before the store closes: its writes get flushed

    def make_config(index: int) -> WorkerConfig:
        return WorkerConfig(
            index=index,
            map_name=settings.map_name,
            clock=clock,
            telemetry_hz=settings.telemetry_hz,
            history_hz=settings.history_hz,
            checkpoint_s=settings.checkpoint_s,
            margin_thresholds=(0.0, settings.margin_recover_s),
        )

    pool = WorkerPool(settings.workers, make_config, loop, fleet.on_batch, fleet.on_death, sim_spec)
    fleet.attach_pool(pool)
    await asyncio.to_thread(pool.start)
    stack.callback(pool.stop)
    await asyncio.to_thread(fleet.load)

    services = Services(settings, clock, store, hub, fleet, pool)
    if settings.dashboard:
        _start_dashboard(services, stack, loop)

    ticker = asyncio.create_task(sleep_ticks(fleet, TICK_S), name="ontime-ticker")
    stack.push_async_callback(_cancel, ticker)
    if settings.demo:
        from service.demo import run_demo

        demo = asyncio.create_task(run_demo(fleet), name="ontime-demo")
        stack.push_async_callback(_cancel, demo)
    return services


def _start_dashboard(
    services: Services, stack: AsyncExitStack, loop: asyncio.AbstractEventLoop
) -> None:
    from web.dashboard import Dashboard

    s = services.settings
    dash = Dashboard(
        services.fleet.fab_map,
        s.dashboard_host,
        s.viser_port,
        DashboardActions(services.fleet, s, services.dashboard_tickets, loop),
        demo=s.demo,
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
    services.fleet.sinks.append(dash.publish)
    for msg in services.fleet.snapshot():
        dash.publish(msg)


def begin_shutdown(app: FastAPI) -> None:
    """The server was told to stop (a signal came; the lifespan ends later): from now on a
    worker that dies went with the stop and is not restarted. Safe in a signal handler."""
    services: Services | None = getattr(app.state, "services", None)
    if services is not None:
        services.pool.begin_stop()


async def _cancel(task: asyncio.Task[Any]) -> None:
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def _text_of_bytes(raw: bytes) -> str:
    return raw.decode("utf-8", errors="replace")


def create_app(settings: Settings, sim_spec: str = "service.worker:default_sim") -> FastAPI:
    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        async with AsyncExitStack() as stack:
            app.state.services = await start_services(settings, stack, sim_spec)
            yield

    app = FastAPI(
        title="ontime",
        version=package_version(),
        summary=service_doc,
        description=(
            "Fleet supervision for four-mecanum-wheel fab transport robots: checks each "
            "mission's plan against the motion limits, runs the robots, predicts lateness "
            "from the compensable-delay margin and re-plans to recover it. Times are sim "
            "seconds since a mission's start (`*_s`) and ISO 8601 UTC (`*_at`, `time`). "
            "WebSocket streams: /ws/telemetry and /ws/alerts (see docs/streams.md)."
        ),
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(Door, settings=settings)  # added last: the outermost, before all else

    @app.exception_handler(ServiceError)
    async def _service_error(request: Request, exc: ServiceError) -> JSONResponse:
        headers = exc.headers if isinstance(exc, Refused) else None
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _request_invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's own shape, but an input of NaN or inf is echoed as a string: JSON has
        # no such numbers, and the echo must not turn a 422 into a 500.
        # A body that is not UTF-8 is echoed with its bad bytes replaced.
        detail = jsonable_encoder(exc.errors(), custom_encoder={bytes: _text_of_bytes})
        return JSONResponse({"detail": _json_safe(detail)}, 422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail
        if exc.status_code == 400 and detail == "There was an error parsing the body":
            # FastAPI's words for a body it could not decode at all (not UTF-8, say).
            detail = "The body is not JSON text in UTF-8: send a JSON object."
        return JSONResponse({"detail": detail}, exc.status_code, headers=exc.headers)

    @app.exception_handler(Invalid)
    async def _invalid(request: Request, exc: Invalid) -> JSONResponse:
        return JSONResponse({"detail": _json_safe(exc.errors)}, status_code=422)

    for module in (robots, missions, obstacles, history, streams, dashboard):
        app.include_router(module.router)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = document_access(FastAPI.openapi(app))
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app
