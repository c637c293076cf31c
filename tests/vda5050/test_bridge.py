"""The bridge without a broker: what it publishes, on a clock moved by hand."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Sequence
from typing import Any

from service.clock import ManualClock
from service.vda5050.bridge import FACTSHEET_AGAIN_S, VDA_WORKER, VdaBridge
from service.vda5050.ids import VehicleId
from service.workers.protocol import Record
from sim.types import Pose


class Link:
    """Stands in for the MQTT link: keeps what is published."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, dict[str, Any]]] = []

    def publish(self, topic: str, payload: bytes, qos: int = 0, retain: bool = False) -> None:
        self.sent.append((topic, json.loads(payload)))


class Inner:
    """The workers' backend, which must not hear of the vehicle."""

    def __init__(self) -> None:
        self.added: list[str] = []

    def start(self, sink: object) -> None:
        pass

    def add_robot(self, robot_id: str, pose: Pose) -> int:
        self.added.append(robot_id)
        return 0


class Sink:
    def __init__(self) -> None:
        self.records: list[Record] = []

    def on_records(self, worker: int, records: Sequence[Record]) -> None:
        self.records += records

    def on_worker_restarted(self, restart: object) -> None:
        pass


def test_a_factsheet_that_does_not_come_is_asked_for_again() -> None:
    clock = ManualClock()
    loop = asyncio.new_event_loop()
    try:
        inner, link = Inner(), Link()
        bridge = VdaBridge(inner, clock, loop, "uagv", "open", 2.0)  # type: ignore[arg-type]
        bridge.outbox.link = link  # type: ignore[assignment]
        bridge.start(Sink())
        bridge.claim("agv-1", VehicleId("acme", "agv-1"))
        assert bridge.add_robot("agv-1", Pose(0, 0)) == VDA_WORKER
        assert bridge.add_robot("amr-1", Pose(5, 5)) == 0
        assert inner.added == ["amr-1"]

        def asked() -> int:
            return sum(
                a["actionType"] == "factsheetRequest" for _, m in link.sent for a in m["actions"]
            )

        assert asked() == 1
        assert link.sent[0][0] == "uagv/v2/acme/agv-1/instantActions"
        clock.advance(FACTSHEET_AGAIN_S / 2)
        bridge.tick()
        assert asked() == 1
        clock.advance(FACTSHEET_AGAIN_S / 2)
        bridge.tick()
        assert asked() == 2
        ids = [m["headerId"] for _, m in link.sent]
        assert ids == sorted(ids) and len(set(ids)) == len(ids)  # headerId counts up per topic
    finally:
        loop.close()
