"""Where the fleet's news goes: the hub's streams, and the history's events and alerts."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from functools import partial

from service.hub import Hub
from service.messages import AlertMsg, EventMsg, PoseMsg, TelemetryMessage
from service.store import history
from service.store.deliveries import Target
from service.store.records import EventRecord
from service.store.writer import Store
from service.util import jsonable_fields

MARGIN_ALERTS = ("margin_negative", "margin_recovered")  # also kept as a mission's events
STUCK_ALERT = "robot_stuck"  # also kept as a mission's event, with what holds the robot
# a VDA 5050 vehicle's connection, silence, FATAL error and their end: a mission's events too
VEHICLE_ALERTS = ("vehicle_offline", "vehicle_stale", "vehicle_error", "vehicle_resumed")


class Publisher:
    def __init__(self, hub: Hub, store: Store, webhooks: Sequence[Target] = ()) -> None:
        self.hub = hub
        self.store = store
        self.webhooks = tuple(webhooks)  # each alert is kept with a delivery to each
        # Bumped by every telemetry message but a pose: a snapshot taken at the same
        # count differs from a fresh one only in what the next poses bring.
        self.changes = 0

    def telemetry(self, msg: TelemetryMessage) -> None:
        if not isinstance(msg, PoseMsg):
            self.changes += 1
        self.hub.publish("telemetry", msg)

    def event(
        self,
        robot_id: str,
        mission_id: str | None,
        t_s: float | None,
        time_iso: str,
        kind: str,
        data: dict[str, object],
        publish: bool = True,
    ) -> None:
        """Keep an event in the history and, unless `publish` is False, stream it."""
        clean: dict[str, object] = jsonable_fields(data)
        record = EventRecord(mission_id, robot_id, t_s, time_iso, kind, clean)
        self.store.submit(lambda conn: history.insert_event(conn, record))
        if publish:
            self.telemetry(
                EventMsg(
                    robot_id=robot_id,
                    mission_id=mission_id,
                    t_s=t_s,
                    time=time_iso,
                    kind=kind,
                    data=clean,
                )
            )

    def alerts(self, alerts: Iterable[AlertMsg]) -> None:
        for a in alerts:
            self.store.submit(partial(history.insert_alert, a=a, webhooks=self.webhooks))
            self.hub.publish("alerts", a)
            if a.type in MARGIN_ALERTS and a.mission_id:
                self.event(
                    a.robot_id, a.mission_id, a.t_s, a.time, a.type, {"margin_s": a.margin_s}
                )
            elif a.type == STUCK_ALERT and a.mission_id:
                stuck: dict[str, object] = {
                    "waiting_for": a.waiting_for,
                    "mode": a.mode,
                    "still_s": a.still_s,
                    "x": a.x,
                    "y": a.y,
                    "margin_s": a.margin_s,
                }
                self.event(a.robot_id, a.mission_id, a.t_s, a.time, a.type, stuck)
            elif a.type in VEHICLE_ALERTS and a.mission_id:
                said: dict[str, object] = {"message": a.message, "margin_s": a.margin_s}
                self.event(a.robot_id, a.mission_id, a.t_s, a.time, a.type, said)
