"""What ontime says to its VDA 5050 vehicles: each message's header (a headerId of its own
per vehicle and topic), the topic it goes to, the instant actions, and the order or order
update that releases a vehicle's running order as far as its traffic grant reaches."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import msgspec

from service.clock import Clock, iso_from_unix
from service.vda5050.ids import VehicleId
from service.vda5050.messages import Outbound
from service.vda5050.orders import build_order, instant_actions
from service.vda5050.vehicle import Vehicle
from service.workers.protocol import Record

if TYPE_CHECKING:
    from service.vda5050.client import MqttLink

log = logging.getLogger(__name__)

ORDER_TOPIC = "order"
INSTANT_TOPIC = "instantActions"


class Outbox:
    """The vehicles' outbound messages, published on `link` (None: logged, not sent)."""

    def __init__(self, interface: str, clock: Clock) -> None:
        self.interface = interface
        self.clock = clock
        self.link: MqttLink | None = None
        self._header_ids: dict[tuple[VehicleId, str], int] = {}

    def header(self, v: Vehicle, topic: str) -> dict[str, object]:
        """The header of the next message to `v` on `topic`: headerId, timestamp, version
        (the vehicle's own), manufacturer and serialNumber."""
        key = (v.id, topic)
        n = self._header_ids.get(key, 0) + 1
        self._header_ids[key] = n
        return {
            "header_id": n,
            "timestamp": iso_from_unix(self.clock.unix_now()),
            "version": v.version,
            "manufacturer": v.id.manufacturer,
            "serial_number": v.id.serial_number,
        }

    def topic(self, v: Vehicle, name: str) -> str:
        """The MQTT topic `name` of vehicle `v`, in the major version it speaks."""
        major = v.version.split(".", 1)[0]
        return f"{self.interface}/v{major}/{v.id.manufacturer}/{v.id.serial_number}/{name}"

    def publish(self, v: Vehicle, name: str, msg: Outbound) -> None:
        if self.link is None:
            log.warning("No MQTT link: the %s for %s was not sent.", name, v.id)
            return
        self.link.publish(self.topic(v, name), msgspec.json.encode(msg))

    def instant(self, v: Vehicle, *types: str) -> None:
        """Instant actions of `types` (e.g. cancelOrder, factsheetRequest) to `v`."""
        header = self.header(v, INSTANT_TOPIC)
        self.publish(
            v, INSTANT_TOPIC, instant_actions(header, f"ontime-{header['header_id']}", *types)
        )

    def order(self, v: Vehicle, stitch: int, reason: str) -> list[Record]:
        """Publish the running order's base from its point `stitch` on and its horizon (a
        new order when `stitch` is 0 and the update id 0, else an update); its event."""
        o = v.order
        if o is None:
            return []
        points = [*o.base[stitch:], *o.horizon()]
        msg = build_order(
            self.header(v, ORDER_TOPIC),
            o.order_id,
            points,
            len(o.base) - stitch,
            v.map_id,
            o.max_speed_mps,
            o.order_update_id,
            2 * stitch,
        )
        self.publish(v, ORDER_TOPIC, msg)
        v.order_header_id = msg.header_id
        end = o.base[-1]
        data: dict[str, object] = {
            "order_id": msg.order_id,
            "order_update_id": msg.order_update_id,
            "header_id": msg.header_id,
            "nodes": len(msg.nodes),
            "released_to": [round(end.x, 3), round(end.y, 3)],
            "max_speed_mps": o.max_speed_mps,
            "reason": reason,
        }
        return [v.event(o, self.clock.now() - o.started_world, "order_sent", data)]
