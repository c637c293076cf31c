"""The FastAPI app: `create_app(settings)`; one lifespan owns everything it starts."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import AsyncExitStack, asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from service import __doc__ as service_doc
from service.api import (
    dashboard,
    health,
    history,
    metrics,
    missions,
    obstacles,
    robots,
    streams,
)
from service.clock import Clock
from service.door import Door, document_access
from service.errors import Invalid, Refused, ServiceError
from service.fleet.forecastpool import ForecastPool
from service.fleet.onmap import document_bounds
from service.lifespan import DashboardFactory, Services, start_services
from service.limits import BodySizeLimit
from service.logs import RequestId
from service.metrics import HttpMetrics, Metrics
from service.settings import Settings
from service.util import jsonable
from service.version import package_version
from service.workers.backend import SimBackend, WorkerBackend
from service.workers.sim import REAL_SIM

log = logging.getLogger(__name__)

DESCRIPTION = (  # the service as the OpenAPI document describes it
    "Fleet supervision for four-mecanum-wheel fab transport robots: checks each "
    "mission's plan against the motion limits, runs the robots, predicts lateness "
    "from the compensable-delay margin and re-plans to recover it. Times are sim "
    "seconds since a mission's start (`*_s`) and ISO 8601 UTC (`*_at`, `time`). "
    "WebSocket streams: /ws/telemetry and /ws/alerts (see docs/streams.md)."
)


def begin_shutdown(app: FastAPI) -> None:
    """The server was told to stop (a signal came; the lifespan ends later): from now on a
    worker that dies went with the stop and is not restarted. Safe in a signal handler."""
    services: Services | None = getattr(app.state, "services", None)
    if services is not None:
        services.stopping = True
        services.backend.begin_stop()


def _text_of_bytes(raw: bytes) -> str:
    return raw.decode("utf-8", errors="replace")


def create_app(
    settings: Settings,
    sim: SimBackend = REAL_SIM,
    clock: Clock | None = None,
    backend: WorkerBackend | None = None,
    forecast_pool: ForecastPool | None = None,
    dashboard_factory: DashboardFactory | None = None,
) -> FastAPI:
    """The app; `sim`, `clock`, `backend` and `forecast_pool` are for tests (see
    `start_services`); `dashboard_factory` builds the dashboard when `settings.dashboard` is on
    (the CLI passes web.dashboard's)."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        async with AsyncExitStack() as stack:
            app.state.services = await start_services(
                settings,
                stack,
                sim,
                clock,
                backend,
                app.state.metrics,
                forecast_pool,
                dashboard_factory,
            )
            yield

    app = FastAPI(
        title="ontime",
        version=package_version(),
        summary=service_doc,
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.metrics = Metrics()  # this app's own registry: never the process's global one
    modules = (robots, missions, obstacles, history, health, metrics, streams, dashboard)
    routes = [route for module in modules for route in module.router.routes]
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    # before all else but the request's count; it answers 405 from the routes' methods
    app.add_middleware(Door, settings=settings, routes=routes)
    app.add_middleware(HttpMetrics, metrics=app.state.metrics, routes=routes)
    app.add_middleware(RequestId)  # the outermost: every answer and log line has its id

    _answer_errors(app)
    for module in modules:
        app.include_router(module.router)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = document_access(FastAPI.openapi(app), settings)
            app.openapi_schema = document_bounds(schema, sim.load_map(settings.map_name))
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app


def _answer_errors(app: FastAPI) -> None:
    """The answers to the service's errors and to FastAPI's and Starlette's own: a JSON
    object with the detail, as the routes document it."""

    @app.exception_handler(ServiceError)
    async def _service_error(request: Request, exc: ServiceError) -> JSONResponse:
        headers = exc.headers if isinstance(exc, Refused) else None
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _request_invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's own shape, but an input of NaN or inf is echoed as null: JSON has no
        # such numbers, and the echo must not turn a 422 into a 500. A body that is not
        # UTF-8 is echoed with its bad bytes replaced.
        detail = jsonable_encoder(exc.errors(), custom_encoder={bytes: _text_of_bytes})
        return JSONResponse({"detail": jsonable(detail)}, 422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail
        if exc.status_code == 400 and detail == "There was an error parsing the body":
            # FastAPI's words for a body it could not decode at all (not UTF-8, say).
            detail = "The body is not JSON text in UTF-8: send a JSON object."
        return JSONResponse({"detail": detail}, exc.status_code, headers=exc.headers)

    @app.exception_handler(Invalid)
    async def _invalid(request: Request, exc: Invalid) -> JSONResponse:
        return JSONResponse({"detail": jsonable(exc.errors)}, status_code=422)
