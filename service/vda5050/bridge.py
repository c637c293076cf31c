"""The VDA 5050 robots behind the fleet's `WorkerBackend`: the others go to the workers.

The fleet drives every robot through the same calls; for a vehicle a mission becomes an
`order` on its MQTT topic and a cancel a `cancelOrder`, and its messages come back to the
fleet as the same records a worker sends (`service.workers.protocol`), so that ingest,
history, streams, alerts and the dashboard are one code for both.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING

import msgspec

from service.clock import Clock
from service.errors import Conflict
from service.messages import AlertMsg
from service.schemas import AlertType
from service.schemas.robots import VehiclePublic
from service.vda5050.grants import extend, robot_state, wait_events
from service.vda5050.ids import VehicleId
from service.vda5050.inbound import Accepted, Inbox
from service.vda5050.messages import Connection, Factsheet, State, Visualization
from service.vda5050.outbox import Outbox
from service.vda5050.vehicle import RunningOrder, Vehicle
from service.workers.backend import FleetSink, WorkerBackend, WorkerStatus
from service.workers.protocol import (
    HISTORY,
    Checkpoint,
    ObstaclesChanged,
    Record,
    RobotStateRec,
    TelemetryRec,
    TrafficOrder,
)

if TYPE_CHECKING:
    from sim.planning import MissionPlan
    from sim.shared import RobotState
    from sim.types import MissionSpec, Pose

log = logging.getLogger(__name__)

VDA_WORKER = -1  # the `worker` of a VDA 5050 robot: no worker runs it
TICK_S = 0.1  # [s] world: a vehicle on a mission unheard for this long gets a sample
FACTSHEET_AGAIN_S = 5.0  # [s] world: a factsheet asked for and not come is asked again


class VdaBridge:
    """A `WorkerBackend` that keeps the VDA 5050 robots and passes the rest to `inner`."""

    def __init__(
        self,
        inner: WorkerBackend,
        clock: Clock,
        loop: asyncio.AbstractEventLoop,
        interface: str,
        map_id: str,
        history_hz: float,
    ) -> None:
        self.inner = inner
        self.clock = clock
        self.loop = loop
        self.interface = interface
        self.map_id = map_id
        self.history_period_s = 1.0 / history_hz  # [s] world, between two kept samples
        self.inbox = Inbox(interface)
        self.outbox = Outbox(interface, clock)  # what ontime says to the vehicles
        self._sink: FleetSink | None = None
        self._claimed: dict[str, VehicleId] = {}  # robot id -> vehicle, before it is added
        self.by_robot: dict[str, Vehicle] = {}
        self._by_vehicle: dict[VehicleId, Vehicle] = {}
        self._kept_world: dict[str, float] = {}  # robot id -> world time of its last kept sample
        self._sent_world: dict[str, float] = {}  # robot id -> world time of its last sample
        self.on_alerts: Callable[[list[AlertMsg]], None] | None = None  # the fleet's alerts
        self._silent: set[str] = set()  # robots whose vehicle is stale or offline, alerted
        self._asked_world: dict[str, float] = {}  # robot id -> when its factsheet was asked

    # --- which robots are vehicles ------------------------------------------------------

    def claim(self, robot_id: str, vehicle: VehicleId) -> None:
        """Make robot `robot_id` the vehicle `vehicle` (before the fleet adds it)."""
        for rid, v in [*self._claimed.items(), *((r, v.id) for r, v in self.by_robot.items())]:
            if v == vehicle and rid != robot_id:
                raise Conflict(
                    f"Robot {rid!r} is the VDA 5050 vehicle {vehicle} already: remove it "
                    "first, or name another vehicle."
                )
        self._claimed[robot_id] = vehicle

    def public(self, robot_id: str) -> VehiclePublic | None:
        v = self.by_robot.get(robot_id)
        if v is None:
            return None
        lim, source = v.limits
        o = v.order
        return VehiclePublic(
            manufacturer=v.id.manufacturer,
            serial_number=v.id.serial_number,
            connection=v.connection,  # type: ignore[arg-type]
            stale=v.stale(self.clock.now()),
            limits_source=source,
            speed_max_mps=lim.v_mps,
            acceleration_max_mps2=lim.a_mps2,
            deceleration_max_mps2=lim.d_mps2,
            order_id=o.order_id if o is not None else None,
            order_update_id=o.order_update_id if o is not None else None,
            order_header_id=v.order_header_id if o is not None else None,
        )

    # --- WorkerBackend --------------------------------------------------------------

    def start(self, sink: FleetSink) -> None:
        self._sink = sink
        self.inner.start(sink)

    def begin_stop(self) -> None:
        self.inner.begin_stop()

    def stop(self) -> None:
        self.inner.stop()

    def add_robot(self, robot_id: str, pose: Pose) -> int:
        vid = self._claimed.pop(robot_id, None)
        if vid is None:
            return self.inner.add_robot(robot_id, pose)
        v = Vehicle(robot_id, vid, self.map_id)
        self.by_robot[robot_id] = v
        self._by_vehicle[vid] = v
        self.inbox.vehicles.add(vid)
        for topic, payload in self.inbox.take_held(vid):  # heard before it was added
            self.loop.call_soon(self.on_message, topic, payload)
        self.outbox.instant(v, "factsheetRequest", "stateRequest")
        self._asked_world[robot_id] = self.clock.now()
        return VDA_WORKER

    def restore_robot(self, robot_id: str, checkpoint: Checkpoint, mission_id: str | None) -> None:
        if robot_id not in self.by_robot:
            self.inner.restore_robot(robot_id, checkpoint, mission_id)

    def reset_robot(self, robot_id: str, pose: Pose) -> None:
        if robot_id not in self.by_robot:
            self.inner.reset_robot(robot_id, pose)
        # a vehicle stands where it stands: ontime does not move it without an order

    def remove_robot(self, robot_id: str) -> None:
        v = self.by_robot.pop(robot_id, None)
        if v is None:
            self.inner.remove_robot(robot_id)
            return
        del self._by_vehicle[v.id]
        self._asked_world.pop(robot_id, None)
        self.inbox.forget(v.id)

    def start_mission(
        self,
        robot_id: str,
        mission_id: str,
        spec: MissionSpec,
        plan: MissionPlan,
        deadline_world_s: float,
        at_world_s: float,
        others: int = 0,
    ) -> None:
        v = self.by_robot.get(robot_id)
        if v is None:
            self.inner.start_mission(
                robot_id, mission_id, spec, plan, deadline_world_s, at_world_s, len(self.by_robot)
            )
            return
        lim, _ = v.limits
        now = self.clock.now()
        order = RunningOrder.of_plan(mission_id, plan, deadline_world_s, now, lim.v_mps)
        started = v.started(order, spec.start)
        # no grant, no entry: the start alone is released until the traffic rules have
        # seen the route (`share_world` releases the rest)
        records: list[Record] = [
            started,
            *self.outbox.order(v, 0, "the traffic rules have not seen it yet"),
        ]
        records += self._state(v, now)
        self.loop.call_soon(self._deliver, records)

    def _state(self, v: Vehicle, now: float) -> list[Record]:
        """The vehicle's state for the shared world (none before it said where it is)."""
        state = robot_state(v, now)
        return [] if state is None else [RobotStateRec(v.robot_id, v.k, state)]

    def _resend(self, v: Vehicle, now: float) -> list[Record]:
        """The rest of the route again, as a new order, to a vehicle that lost its own (its
        start alone released until the traffic rules have seen the new route)."""
        if v.order is None or v.pose is None or v.resend() is None:
            return []
        v.order.routed_world = now
        why = "the vehicle came back without its order: the rest of the route again"
        return self.outbox.order(v, 0, why)

    def cancel_mission(self, robot_id: str, mission_id: str | None) -> None:
        v = self.by_robot.get(robot_id)
        if v is None:
            self.inner.cancel_mission(robot_id, mission_id)
            return
        v.cancelled()
        self.outbox.instant(v, "cancelOrder")

    def change_obstacles(self, change: ObstaclesChanged) -> None:
        self.inner.change_obstacles(change)

    def share_world(
        self, states: tuple[RobotState, ...], orders: Mapping[str, TrafficOrder]
    ) -> None:
        mine = {rid: o for rid, o in orders.items() if rid not in self.by_robot}
        self.inner.share_world(states, mine)
        for rid, v in self.by_robot.items():
            order = orders.get(rid)
            if order is not None:
                self._obey(v, order)

    def _obey(self, v: Vehicle, traffic: TrafficOrder) -> None:
        """An order update that releases the base as far as the vehicle's traffic order
        lets it go, once the rules have seen its route; nothing when that is no further.
        And its waits for other robots, as events (`wait_events`)."""
        o, pose = v.order, v.pose
        if o is None or pose is None or traffic.seen_s < o.routed_world:
            return  # the rules have not seen its route yet
        waits = wait_events(v, traffic.order, self.clock.now())
        if waits:
            self._deliver(waits)
        i = min(o.legs_done, len(o.legs) - 1)
        stitch = extend(o, traffic.order, (i, o.legs[i].along(pose.x, pose.y)))
        if stitch is None:
            return
        o.order_update_id += 1
        y = traffic.order
        reason = "no stretch in its way held by another" if y is None else y.reason
        self._deliver(self.outbox.order(v, stitch, reason))

    def status(self) -> list[WorkerStatus]:
        return self.inner.status()

    # --- what the vehicles say ------------------------------------------------------

    def on_message(self, topic: str, payload: bytes) -> None:
        """An MQTT message (the link's callback): checked, then the vehicle's records."""
        checked = self.inbox.check(topic, payload)
        if not isinstance(checked, Accepted):
            return
        v = self._by_vehicle.get(checked.vehicle)
        if v is None:
            return
        now = self.clock.now()
        msg = checked.message
        records: list[Record] = []
        if v.robot_id in self._silent and not (
            isinstance(msg, Connection) and msg.connection_state != "ONLINE"
        ):
            self._silent.discard(v.robot_id)
            self._alert(v, now, "vehicle_resumed", f"Vehicle {v.id} speaks again.")
        if isinstance(msg, State):
            fatal_before = set(v.fatal)
            records = v.on_state(msg, now)
            if v.lost_order:
                records += self._resend(v, now)
            new = [e for e in v.fatal if e not in fatal_before]
            if new:
                self._alert(
                    v, now, "vehicle_error", f"Vehicle {v.id} reports FATAL {', '.join(new)}."
                )
        elif isinstance(msg, Visualization):
            records = v.on_visualization(msg, now)
        elif isinstance(msg, Factsheet):
            v.on_factsheet(msg, now)
        elif isinstance(msg, Connection):
            v.heard(msg.version, now)
            before, v.connection = v.connection, msg.connection_state
            if msg.connection_state != "ONLINE" and before != msg.connection_state:
                self._silent.add(v.robot_id)
                why = "went offline" if msg.connection_state == "OFFLINE" else "lost its broker"
                self._alert(
                    v,
                    now,
                    "vehicle_offline",
                    f"Vehicle {v.id} {why} ({msg.connection_state}): its position is no "
                    "longer known and its margin counts it as standing still.",
                )
                v.heard_world = -math.inf  # stale from now on: no more extrapolation
            if msg.connection_state == "ONLINE" and v.factsheet is None:
                self.outbox.instant(v, "factsheetRequest")
                self._asked_world[v.robot_id] = now
        self._deliver(self._rated(v, records, now) + self._state(v, now))

    def tick(self) -> None:
        """Telemetry of the vehicles on a mission that have not spoken for a telemetry
        period: extrapolated, or standing still once stale."""
        now = self.clock.now()
        for v in self.by_robot.values():
            asked = self._asked_world.get(v.robot_id, -math.inf)
            lost = v.factsheet is None and now - asked >= FACTSHEET_AGAIN_S
            if lost and v.robot_id not in self._silent:  # the request or its answer was lost
                self.outbox.instant(v, "factsheetRequest")
                self._asked_world[v.robot_id] = now
            if v.heard_world is not None and v.stale(now) and v.robot_id not in self._silent:
                self._silent.add(v.robot_id)
                self._alert(
                    v,
                    now,
                    "vehicle_stale",
                    f"Vehicle {v.id} has said nothing for more than {v.stale_after_s:g} s, its "
                    "own interval: its margin counts it as standing still.",
                )
            if v.order is not None and now - self._sent_world.get(v.robot_id, -math.inf) >= TICK_S:
                self._deliver(self._rated(v, v.telemetry(now), now) + self._state(v, now))

    def _alert(self, v: Vehicle, now: float, kind: AlertType, message: str) -> None:
        o = v.order
        found = v.margin(now)
        margin = found[0] if found is not None else None
        alert = AlertMsg(
            type=kind,
            robot_id=v.robot_id,
            mission_id=o.mission_id if o is not None else None,
            t_s=now - o.started_world if o is not None else None,
            time=self.clock.iso(now),
            margin_s=margin,
            predicted_lateness_s=None if margin is None else max(0.0, -margin),
            message=message,
        )
        log.warning("%s", message, extra={"robot_id": v.robot_id})
        if self.on_alerts is not None:
            self.on_alerts([alert])

    def _rated(self, v: Vehicle, records: list[Record], now: float) -> list[Record]:
        """`records`, each telemetry one kept in the history at `history_hz` only."""
        out: list[Record] = []
        for rec in records:
            if isinstance(rec, TelemetryRec):
                self._sent_world[v.robot_id] = now
                if now - self._kept_world.get(v.robot_id, -math.inf) >= self.history_period_s:
                    self._kept_world[v.robot_id] = now
                else:
                    rec = msgspec.structs.replace(rec, flags=rec.flags & ~HISTORY)
            out.append(rec)
        return out

    def _deliver(self, records: Sequence[Record]) -> None:
        if records and self._sink is not None:
            self._sink.on_records(VDA_WORKER, records)
