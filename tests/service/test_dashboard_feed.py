"""The dashboard's feed in the service's process: the hub's message objects, as they are,
from the snapshot at start on, into the dashboard's reducer (web.state, without viser)."""

from __future__ import annotations

import asyncio
from contextlib import AsyncExitStack
from pathlib import Path
from typing import Any, ClassVar

import pytest

from service.api.dashboard import DashboardActions
from service.lifespan import start_services
from service.messages import MissionMsg, PoseMsg, SnapshotMsg, StreamMessage
from service.settings import Settings
from sim.fabmap import FabMap
from tests.service.inprocess import InProcessService
from web.mapview import MapView
from web.state import FleetState

ONE_LEG = [{"x": 50, "y": 50, "theta": 0, "duration_s": 60}]


class RecordingSink:
    """A dashboard without its viser server: the reducer, and every message it was given."""

    built: ClassVar[list[RecordingSink]] = []

    def __init__(
        self, fab_map: FabMap, host: str, port: int, actions: DashboardActions, demo: bool
    ) -> None:
        self.state = FleetState(MapView.from_map(fab_map))
        self.messages: list[Any] = []
        self.started = self.stopped = False
        self.actions = actions
        RecordingSink.built.append(self)

    @property
    def port(self) -> int:
        return 1  # never served: nothing connects to it

    def start(self) -> None:
        self.started = True

    def stop(self) -> None:
        self.stopped = True

    def publish(self, msg: StreamMessage) -> None:
        self.messages.append(msg)
        self.state.apply(msg)


def test_the_dashboard_gets_the_hubs_messages_themselves_from_the_snapshot_on(
    tmp_path: Path,
) -> None:
    RecordingSink.built.clear()
    svc = InProcessService(tmp_path, dashboard=True, dashboard_factory=RecordingSink)
    try:
        (sink,) = RecordingSink.built
        assert sink.started and svc.services.dashboard is sink
        assert isinstance(sink.messages[0], SnapshotMsg)
        assert svc.http.post("/robots", json={"id": "r1", "pose": {"x": 0, "y": 0}}).status_code
        created = svc.http.post("/missions", json={"robot_id": "r1", "waypoints": ONE_LEG})
        assert created.status_code == 201, created.text
        for _ in range(10):
            svc.advance(0.5)
            svc.run(asyncio.sleep(0.01))  # the feed's tasks take what the hub holds
        assert not any(isinstance(m, str | bytes | dict) for m in sink.messages)
        poses = [m for m in sink.messages if isinstance(m, PoseMsg) and m.robot_id == "r1"]
        assert poses and poses[-1].mission_id == created.json()["id"]
        assert any(isinstance(m, MissionMsg) for m in sink.messages)
        track = sink.state.robots["r1"]
        assert track.has_pose and track.mission_id == created.json()["id"]
        assert track.x == poses[-1].x and track.x > 0.0
        assert track.path_xy.tolist() == [[0.0, 0.0], [50.0, 50.0]]
        assert [m.id for m in sink.state.live_missions()["r1"]] == [created.json()["id"]]
    finally:
        svc.close()
    assert sink.stopped


def test_a_dashboard_asked_for_without_one_given_is_refused_with_what_to_do(
    tmp_path: Path,
) -> None:
    async def start() -> None:
        async with AsyncExitStack() as stack:
            await start_services(Settings(db_path=tmp_path / "t.db", dashboard=True), stack)

    with pytest.raises(ValueError, match=r"pass its factory .* or turn the dashboard off"):
        asyncio.run(start())
    assert not (tmp_path / "t.db").exists()  # refused before anything started
