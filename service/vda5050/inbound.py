"""Every inbound VDA 5050 message checked once: topic, vehicle, schema, version and order.

A message that fails is counted by its reason and logged, never raised: a vehicle's bad
message must not stop the client, nor move a robot backwards in the history.
"""

from __future__ import annotations

import enum
import logging
import math
import re
from collections import Counter
from dataclasses import dataclass
from datetime import datetime

import msgspec

from service.vda5050.ids import VehicleId
from service.vda5050.messages import (
    INBOUND_TYPES,
    AgvPosition,
    Connection,
    Inbound,
    State,
    VehicleVelocity,
    Visualization,
)

log = logging.getLogger(__name__)

SUPPORTED_VERSION = re.compile(r"2\.[01]\.\d+")  # 2.0.x and 2.1.x
TOPIC_MAJOR = "v2"
MAX_PAYLOAD_BYTES = 1024 * 1024  # [B] a larger message is refused before it is parsed
MAX_HELD = 1000  # retained messages of vehicles not yet known, kept for when they are
HELD_TOPICS = ("connection", "factsheet")  # retained by the vehicles, sent once


class Reason(enum.StrEnum):
    """Why an inbound message was refused."""

    MALFORMED = "malformed"  # not the topic's schema, bad topic, non-finite numbers
    UNKNOWN_VEHICLE = "unknown_vehicle"  # no robot of ontime is this vehicle
    WRONG_VERSION = "wrong_version"  # a protocol version ontime does not speak
    OUT_OF_ORDER = "out_of_order"  # an older (or repeated) headerId or timestamp


@dataclass(frozen=True, slots=True)
class Accepted:
    vehicle: VehicleId
    topic: str
    message: Inbound


@dataclass(frozen=True, slots=True)
class Refused:
    reason: Reason
    detail: str


def _finite(*values: float | None) -> bool:
    return all(v is None or math.isfinite(v) for v in values)


def _motion_finite(pos: AgvPosition | None, vel: VehicleVelocity | None) -> bool:
    ok = pos is None or _finite(pos.x, pos.y, pos.theta, pos.deviation_range)
    return ok and (vel is None or _finite(vel.vx, vel.vy, vel.omega))


class Inbox:
    """Checks the messages of the vehicles it knows, and counts what it refuses.

    Order per vehicle and topic: a message is refused when its timestamp is older than the
    last one accepted, or its headerId is not higher. A vehicle that connects again numbers
    its messages from the start: its ONLINE forgets what it sent before. The last will
    (CONNECTIONBROKEN) is exempt: the broker sends the header the vehicle wrote when it
    connected."""

    def __init__(self, interface: str) -> None:
        self.interface = interface
        self.vehicles: set[VehicleId] = set()
        self.refused: Counter[Reason] = Counter()
        self._last: dict[tuple[VehicleId, str], tuple[int, datetime]] = {}
        self._logged: Counter[tuple[Reason, str]] = Counter()
        self._online: dict[VehicleId, datetime] = {}  # when each vehicle last came online
        # the last connection and factsheet of each vehicle not (yet) known: they come once,
        # retained, when ontime subscribes, maybe before the robot is added
        self._held: dict[str, bytes] = {}

    def take_held(self, vehicle: VehicleId) -> list[tuple[str, bytes]]:
        """The held messages of `vehicle` (connection first), now to be checked again."""
        out = []
        for topic in HELD_TOPICS:
            where = f"{vehicle.manufacturer}/{vehicle.serial_number}"
            name = f"{self.interface}/{TOPIC_MAJOR}/{where}/{topic}"
            payload = self._held.pop(name, None)
            if payload is not None:
                out.append((name, payload))
        return out

    def forget(self, vehicle: VehicleId) -> None:
        self.vehicles.discard(vehicle)
        self._online.pop(vehicle, None)
        for key in [k for k in self._last if k[0] == vehicle]:
            del self._last[key]

    def check(self, mqtt_topic: str, payload: bytes) -> Accepted | Refused:
        out = self._check(mqtt_topic, payload)
        if isinstance(out, Refused):
            self.refused[out.reason] += 1
            held = out.reason is Reason.UNKNOWN_VEHICLE and mqtt_topic.endswith(HELD_TOPICS)
            if held and (mqtt_topic in self._held or len(self._held) < MAX_HELD):
                self._held[mqtt_topic] = payload
            # the 1st, 10th, 100th... refusal of a reason on a vehicle's topics: a vehicle
            # that sends nothing but bad messages does not flood the log
            source = mqtt_topic.rsplit("/", 1)[0][:200]
            n = self._logged[(out.reason, source)] = self._logged[(out.reason, source)] + 1
            if n == 10 ** int(math.log10(n)):
                log.warning(
                    "Refused a VDA 5050 message on %s (%s, %d so far): %s",
                    mqtt_topic[:200],
                    out.reason.value,
                    n,
                    out.detail,
                    extra={"reason": out.reason.value},
                )
        return out

    def _check(self, mqtt_topic: str, payload: bytes) -> Accepted | Refused:
        levels = mqtt_topic.split("/")
        if len(levels) != 5 or levels[0] != self.interface or levels[4] not in INBOUND_TYPES:
            return Refused(Reason.MALFORMED, "not a topic interface/v2/manufacturer/serial/topic")
        _, major, manufacturer, serial, topic = levels
        vehicle = VehicleId(manufacturer, serial)
        if vehicle not in self.vehicles:
            return Refused(Reason.UNKNOWN_VEHICLE, f"no robot is the vehicle {vehicle}")
        if major != TOPIC_MAJOR:
            return Refused(Reason.WRONG_VERSION, f"topic version {major}, ontime reads v2")
        if len(payload) > MAX_PAYLOAD_BYTES:
            return Refused(Reason.MALFORMED, f"{len(payload)} bytes, more than ontime reads")
        try:
            msg = msgspec.json.decode(payload, type=INBOUND_TYPES[topic])
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            return Refused(Reason.MALFORMED, str(exc)[:300])
        if (msg.manufacturer, msg.serial_number) != (manufacturer, serial):
            return Refused(Reason.MALFORMED, "the header names another vehicle than the topic")
        if SUPPORTED_VERSION.fullmatch(msg.version) is None:
            return Refused(Reason.WRONG_VERSION, f"version {msg.version!r}, ontime reads 2.0, 2.1")
        if isinstance(msg, State | Visualization) and not _motion_finite(
            msg.agv_position, msg.velocity
        ):
            return Refused(Reason.MALFORMED, "a position or velocity that is not finite")
        if not self._in_order(vehicle, topic, msg):
            return Refused(
                Reason.OUT_OF_ORDER,
                f"headerId {msg.header_id} at {msg.timestamp.isoformat()} is not after the "
                "last one accepted",
            )
        return Accepted(vehicle, topic, msg)

    def _in_order(self, vehicle: VehicleId, topic: str, msg: Inbound) -> bool:
        key = (vehicle, topic)
        if isinstance(msg, Connection):
            if msg.connection_state == "CONNECTIONBROKEN":
                return True
            if msg.connection_state == "ONLINE":  # a new connection: it numbers anew
                last = self._last.get(key)
                if last is not None and msg.timestamp < last[1]:
                    return False
                for k in [k for k in self._last if k[0] == vehicle]:
                    del self._last[k]
                self._online[vehicle] = msg.timestamp
        elif msg.timestamp < self._online.get(vehicle, msg.timestamp):
            return False  # retained from before its connection: an earlier session's
        last = self._last.get(key)
        if last is not None and (msg.header_id <= last[0] or msg.timestamp < last[1]):
            return False
        self._last[key] = (msg.header_id, msg.timestamp)
        return True
