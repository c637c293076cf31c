"""/dashboard/: the viser dashboard, on loopback, served through the API's port and its door."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import secrets
import threading
from collections.abc import Callable, Iterator, Mapping
from datetime import datetime

import httpx
import websockets
from fastapi import APIRouter, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import JSONResponse, RedirectResponse, Response, StreamingResponse
from pydantic import ValidationError
from starlette.applications import Starlette
from starlette.background import BackgroundTask
from websockets.asyncio.client import ClientConnection

from service import operator
from service.door import DASHBOARD_PATH, Access, request_access, token_access
from service.errors import ServiceError
from service.fleet.calibration import forecast_report
from service.fleet.core import Fleet
from service.jsontypes import JSONObject
from service.schemas import ObstacleCreate
from service.settings import Settings
from service.sink import ActionRefused

log = logging.getLogger(__name__)

router = APIRouter(include_in_schema=False)

TICKET_HEADER = "x-ontime-ticket"  # the proxy's hand-over of a browser's access to viser
ACTION_TIMEOUT_S = 10.0  # [s] wall, an action waits this long for the event loop
# Headers of viser's answers passed on to the browser; the rest is the proxy's own business.
PASSED_HEADERS = ("content-type", "content-length", "content-encoding", "cache-control")


class Tickets:
    """One random ticket per proxied dashboard connection, naming the access its browser
    showed at the door; the dashboard looks the ticket up when the browser connects. A
    ticket lives as long as its connection; one that viser is given without the proxy
    (a direct connection to the loopback port) names nothing."""

    def __init__(self) -> None:
        self._access: dict[str, Access] = {}
        self._lock = threading.Lock()

    @contextlib.contextmanager
    def issued(self, access: Access) -> Iterator[str]:
        ticket = secrets.token_urlsafe(24)
        with self._lock:
            self._access[ticket] = access
        try:
            yield ticket
        finally:
            with self._lock:
                self._access.pop(ticket, None)

    def access(self, ticket: str | None) -> Access | None:
        if ticket is None:
            return None
        with self._lock:
            return self._access.get(ticket)


class DashboardActions:
    """The dashboard's operator actions: each browser is the access it showed at the door,
    and each action runs, on the event loop, the function that the REST route runs
    (service.operator), with the same check. Called from viser's threads."""

    def __init__(
        self,
        fleet: Fleet,
        settings: Settings,
        tickets: Tickets,
        loop: asyncio.AbstractEventLoop,
    ) -> None:
        self._fleet = fleet
        self._settings = settings
        self._tickets = tickets
        self._loop = loop

    def identify(self, handshake: Mapping[str, str]) -> Access:
        access = self._tickets.access(handshake.get(TICKET_HEADER))
        # No ticket: a browser on viser's own loopback port, which showed nothing.
        return access if access is not None else token_access(self._settings, None)

    def _run(self, fn: Callable[[], object]) -> None:
        async def call() -> None:
            fn()

        future = asyncio.run_coroutine_threadsafe(call(), self._loop)
        try:
            future.result(timeout=ACTION_TIMEOUT_S)
        except ServiceError as exc:
            raise ActionRefused(exc.detail) from exc

    def lateness(self, since: datetime) -> JSONObject:
        """What GET /history/lateness?since=`since` answers, as JSON (the dashboard's header
        reads the last 24 h with it, from a thread of its own)."""
        future = asyncio.run_coroutine_threadsafe(
            self._fleet.history.lateness_report(None, since, None), self._loop
        )
        report = future.result(timeout=ACTION_TIMEOUT_S)
        out: JSONObject = report.model_dump(mode="json")
        return out

    def forecast_calibration(self, since: datetime) -> JSONObject:
        """What GET /history/forecast?since=`since` answers, as JSON (the dashboard's
        reliability diagram reads it, from a thread of its own)."""
        future = asyncio.run_coroutine_threadsafe(
            forecast_report(self._fleet.store, None, since, None), self._loop
        )
        out: JSONObject = future.result(timeout=ACTION_TIMEOUT_S).model_dump(mode="json")
        return out

    def obstacles(self) -> JSONObject:
        """What GET /history/obstacles answers, as JSON (the dashboard colours the zones
        by it, from a thread of its own)."""

        async def read() -> JSONObject:
            out: JSONObject = self._fleet.obstacle_model().model_dump(mode="json")
            return out

        return asyncio.run_coroutine_threadsafe(read(), self._loop).result(timeout=ACTION_TIMEOUT_S)

    def remove_obstacle(self, operator_: object, obstacle_id: str) -> None:
        access = _as_access(operator_)
        self._run(lambda: operator.remove_obstacle(self._fleet, access, obstacle_id))

    def drop_obstacle(self, operator_: object, robot_id: str, ahead_m: float) -> None:
        access = _as_access(operator_)
        try:
            body = ObstacleCreate.model_validate({"robot_id": robot_id, "ahead_m": ahead_m})
        except ValidationError as exc:
            raise ActionRefused("; ".join(str(e["msg"]) for e in exc.errors())) from exc
        self._run(lambda: operator.add_obstacle(self._fleet, access, body))


def _as_access(operator_: object) -> Access:
    return operator_ if isinstance(operator_, Access) else Access.NONE


def _viser_port(app: Starlette) -> int | None:
    services = getattr(app.state, "services", None)
    port = getattr(services, "dashboard_port", None)
    return int(port) if port is not None else None


OFF = JSONResponse(
    {"detail": "The dashboard is off: the service was started with --no-dashboard."}, 404
)


@router.get(DASHBOARD_PATH)
async def dashboard_slash(request: Request) -> Response:
    # viser's page derives its websocket from its own URL: it must be opened at the folder.
    query = request.url.query
    return RedirectResponse(DASHBOARD_PATH + "/" + (f"?{query}" if query else ""), 307)


@router.get(DASHBOARD_PATH + "/{path:path}")
async def dashboard_http(path: str, request: Request) -> Response:
    """viser's page and files, fetched from its loopback port."""
    port = _viser_port(request.app)
    if port is None:
        return OFF
    client: httpx.AsyncClient = request.app.state.services.dashboard_http
    upstream = client.build_request(
        "GET",
        f"http://127.0.0.1:{port}/{path}",
        headers={"accept-encoding": request.headers.get("accept-encoding", "identity")},
    )
    try:
        answer = await client.send(upstream, stream=True)
    except httpx.TransportError as exc:
        return JSONResponse({"detail": f"The dashboard does not answer ({exc})."}, 502)
    headers = {k: v for k, v in answer.headers.items() if k.lower() in PASSED_HEADERS}
    return StreamingResponse(
        answer.aiter_raw(),
        status_code=answer.status_code,
        headers=headers,
        background=BackgroundTask(answer.aclose),
    )


@router.websocket(DASHBOARD_PATH)
@router.websocket(DASHBOARD_PATH + "/")
async def dashboard_ws(ws: WebSocket) -> None:
    """viser's websocket, relayed both ways; viser learns the browser's access by ticket."""
    port = _viser_port(ws.app)
    if port is None:
        await ws.close(code=1008, reason="The dashboard is off.")
        return
    settings: Settings = ws.app.state.settings
    tickets: Tickets = ws.app.state.services.dashboard_tickets
    access = request_access(settings, ws.headers, write=False)  # the door let it in
    with tickets.issued(access) as ticket:
        try:
            upstream = await websockets.connect(
                f"ws://127.0.0.1:{port}/",
                subprotocols=[websockets.Subprotocol(p) for p in ws.scope.get("subprotocols", [])],
                additional_headers={TICKET_HEADER: ticket},
                max_size=None,
                compression=None,
                ping_interval=None,  # the browser's side keeps uvicorn's pings
                open_timeout=10,
            )
        except (OSError, TimeoutError, websockets.InvalidHandshake) as exc:
            log.warning("The dashboard's websocket did not open: %s", exc)
            await ws.close(code=1011, reason="The dashboard does not answer.")
            return
        async with upstream:
            await ws.accept(subprotocol=upstream.subprotocol)
            await _relay(ws, upstream)


async def _relay(ws: WebSocket, upstream: ClientConnection) -> None:
    async def down() -> None:  # viser -> browser
        async for message in upstream:
            if isinstance(message, bytes):
                await ws.send_bytes(message)
            else:
                await ws.send_text(message)

    async def up() -> None:  # browser -> viser
        while True:
            message = await ws.receive()
            if message["type"] == "websocket.disconnect":
                return
            if message.get("bytes") is not None:
                await upstream.send(message["bytes"])
            elif message.get("text") is not None:
                await upstream.send(message["text"])

    tasks = [asyncio.create_task(down()), asyncio.create_task(up())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(
                asyncio.CancelledError,
                WebSocketDisconnect,
                websockets.ConnectionClosed,
                RuntimeError,
                OSError,
            ):
                await t
    code = upstream.close_code or 1000
    with contextlib.suppress(RuntimeError, OSError, WebSocketDisconnect):
        await ws.close(code=code if code != 1006 else 1011)
