"""The WebSocket streams: /ws/telemetry (snapshot, then updates) and /ws/alerts."""

from __future__ import annotations

import asyncio
import contextlib
import enum
from collections.abc import Sequence

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from fastapi.responses import JSONResponse

from service.api.deps import websocket_authorized
from service.fleet.core import Fleet
from service.hub import Filter, Hub, Subscription
from service.messages import StreamMessage, Topic, encode

router = APIRouter(tags=["streams"])


class StreamState(enum.Enum):
    CONNECTING = "connecting"
    OPEN = "open"
    CLOSED = "closed"


def _for_robot(robot_id: str) -> Filter:
    def accept(msg: StreamMessage) -> bool:
        about = msg.robot()
        return about is None or about == robot_id

    return accept


async def _refuse(ws: WebSocket) -> None:
    response = JSONResponse(
        {"detail": "This stream needs the header 'Authorization: Bearer <ONTIME_TOKEN>'."},
        status_code=401,
        headers={"WWW-Authenticate": "Bearer"},
    )
    try:
        await ws.send_denial_response(response)
    except RuntimeError:  # the server cannot send an HTTP answer: close instead
        await ws.close(code=1008, reason="unauthorized")


async def _serve(ws: WebSocket, sub: Subscription, first: Sequence[StreamMessage]) -> None:
    """Send `first`, then whatever the subscription collects, until either side closes."""

    async def pump() -> None:
        for msg in first:
            await ws.send_text(encode(msg))
        while True:
            batch = await sub.next_batch()
            if sub.closed:
                return
            for msg in batch:
                await ws.send_text(encode(msg))

    async def drain() -> None:
        with contextlib.suppress(WebSocketDisconnect):
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    return

    tasks = [asyncio.create_task(pump()), asyncio.create_task(drain())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t


async def _stream(ws: WebSocket, topic: Topic, robot_id: str | None, snapshot: bool) -> None:
    state = StreamState.CONNECTING
    if not websocket_authorized(ws):
        await _refuse(ws)
        return
    services = ws.app.state.services
    fleet: Fleet = services.fleet
    hub: Hub = services.hub
    if robot_id is not None and robot_id not in fleet.robots:
        await ws.accept()
        await ws.close(code=1008, reason=f"There is no robot {robot_id!r}.")
        return
    await ws.accept()
    state = StreamState.OPEN
    # Subscribe before taking the snapshot, in the same loop turn: nothing falls between.
    sub = hub.subscribe(topic, _for_robot(robot_id) if robot_id else None)
    first = fleet.snapshot(robot_id) if snapshot else []
    try:
        await _serve(ws, sub, first)
    except (WebSocketDisconnect, RuntimeError, OSError):
        pass
    finally:
        hub.unsubscribe(topic, sub)
        if state is StreamState.OPEN:
            state = StreamState.CLOSED
            with contextlib.suppress(RuntimeError, OSError, WebSocketDisconnect):
                await ws.close(code=1001 if sub.closed else 1000)


@router.websocket("/ws/telemetry")
async def ws_telemetry(ws: WebSocket, robot_id: str | None = None) -> None:
    """A snapshot first, then pose (10 Hz per robot), profile, mission, obstacle, event."""
    await _stream(ws, "telemetry", robot_id, snapshot=True)


@router.websocket("/ws/alerts")
async def ws_alerts(ws: WebSocket, robot_id: str | None = None) -> None:
    """margin_negative, margin_recovered, mission_late, mission_completed, worker_failed."""
    await _stream(ws, "alerts", robot_id, snapshot=False)
