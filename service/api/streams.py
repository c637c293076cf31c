"""The WebSocket streams: /ws/telemetry (snapshot, then updates) and /ws/alerts."""

from __future__ import annotations

import asyncio
import contextlib
import enum
from dataclasses import dataclass
from typing import Protocol

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from fastapi.responses import JSONResponse

from service.api.deps import websocket_authorized
from service.fleet.core import Fleet
from service.hub import Filter, Hub, Subscription
from service.messages import StreamMessage, Topic

router = APIRouter(tags=["streams"])

FRAME_INTERVAL_S = 0.05  # [s] at least this between two frames to one client (at 10 Hz poses)
CLOSE_TIMEOUT_S = 1.0  # [s] for the close frame; a client that takes nothing is let go
SNAPSHOT_MAX_AGE_S = 0.5  # [s] a snapshot's texts serve every client that connects meanwhile


@dataclass(frozen=True, slots=True)
class EncodedSnapshot:
    """The texts of one snapshot, with the fleet's state version and the time it was made."""

    state_version: int
    made_s: float  # [s] event loop time
    texts: list[str]


class SnapshotServices(Protocol):
    """What a snapshot is made of: the services' fleet and hub, and their snapshots made."""

    @property
    def fleet(self) -> Fleet: ...

    @property
    def hub(self) -> Hub: ...

    @property
    def snapshots(self) -> dict[str | None, EncodedSnapshot]: ...


def snapshot_texts(
    services: SnapshotServices, robot_id: str | None, max_age_s: float = SNAPSHOT_MAX_AGE_S
) -> list[str]:
    """The snapshot, encoded: the one already made if nothing but poses changed since and
    it is younger than `max_age_s`, so that 200 clients connecting together cost one
    snapshot, not 200 (each renders every running mission and the map).

    A reused snapshot is older only in what poses carry (positions, margins), which the
    client's next pose of each robot brings within a pose period.
    """
    fleet: Fleet = services.fleet
    now_s = asyncio.get_running_loop().time()
    cached: EncodedSnapshot | None = services.snapshots.get(robot_id)
    version = fleet.state_version
    if cached is not None and cached.state_version == version and now_s - cached.made_s < max_age_s:
        return cached.texts
    texts = [services.hub.encode(m) for m in fleet.snapshot(robot_id)]
    services.snapshots[robot_id] = EncodedSnapshot(version, now_s, texts)
    return texts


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


class Stalled(Exception):
    """The client took no data for longer than the send timeout."""


async def _send(ws: WebSocket, text: str, timeout_s: float) -> None:
    try:
        await asyncio.wait_for(ws.send_text(text), timeout_s)
    except TimeoutError:
        raise Stalled from None


async def _serve(
    ws: WebSocket,
    sub: Subscription,
    first: list[str],
    send_timeout_s: float,
    frame_interval_s: float = FRAME_INTERVAL_S,
) -> None:
    """Send `first` (the snapshot alone in the first frame), then whatever the subscription
    collects, until either side closes or the client stops taking data.

    A frame carries every message pending for the client, one per line; at most one frame
    leaves per `frame_interval_s`, so a burst of poses costs one send, not one per pose.
    """
    loop = asyncio.get_running_loop()

    async def pump() -> None:
        if first:
            await _send(ws, first[0], send_timeout_s)
        if first[1:]:
            await _send(ws, "\n".join(first[1:]), send_timeout_s)
        last_s = loop.time()
        while True:
            await sub.wait()
            if sub.closed:
                return
            wait_s = last_s + frame_interval_s - loop.time()
            if wait_s > 0:
                await asyncio.sleep(wait_s)
            batch = sub.drain()
            if not batch:
                continue
            last_s = loop.time()
            await _send(ws, "\n".join(batch), send_timeout_s)

    async def drain() -> None:
        with contextlib.suppress(WebSocketDisconnect):
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    return

    pumping = asyncio.create_task(pump())
    tasks = [pumping, asyncio.create_task(drain())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
    if pumping.done() and not pumping.cancelled() and isinstance(pumping.exception(), Stalled):
        raise Stalled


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
    clients = services.metrics.websocket_clients.labels(topic)
    clients.inc()
    # Subscribe before taking the snapshot, in the same loop turn: nothing falls between.
    sub = hub.subscribe(topic, _for_robot(robot_id) if robot_id else None)
    first = snapshot_texts(services, robot_id) if snapshot else []
    settings = services.settings
    # twice a robot's pose rate at least, so that a client that keeps up misses none (and
    # the hub keeps two poses per robot for when one frame is late)
    frame_interval_s = min(FRAME_INTERVAL_S, 0.5 / settings.telemetry_hz)
    stalled = False
    try:
        await _serve(ws, sub, first, settings.stream_send_timeout_s, frame_interval_s)
    except Stalled:
        stalled = True
    except (WebSocketDisconnect, RuntimeError, OSError):
        pass
    finally:
        clients.dec()
        hub.unsubscribe(topic, sub)
        if state is StreamState.OPEN:
            state = StreamState.CLOSED
            # a stalled client cannot take a close frame either: it gets the end of the
            # connection once it reads what was already sent
            with contextlib.suppress(RuntimeError, OSError, WebSocketDisconnect, TimeoutError):
                await asyncio.wait_for(
                    ws.close(code=1008 if stalled else 1001 if sub.closed else 1000),
                    CLOSE_TIMEOUT_S,
                )


@router.websocket("/ws/telemetry")
async def ws_telemetry(ws: WebSocket, robot_id: str | None = None) -> None:
    """A snapshot first, then pose (10 Hz per robot), profile, mission, obstacle, event."""
    await _stream(ws, "telemetry", robot_id, snapshot=True)


@router.websocket("/ws/alerts")
async def ws_alerts(ws: WebSocket, robot_id: str | None = None) -> None:
    """margin_negative, margin_recovered, mission_late, mission_completed, worker_failed,
    mission_predicted_late, robot_stuck."""
    await _stream(ws, "alerts", robot_id, snapshot=False)
