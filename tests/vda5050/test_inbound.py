"""Inbound VDA 5050 messages: what vda-5050-lib's vehicles send is read; the rest refused,
each refusal counted by its reason, none raised."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest

from service.vda5050.ids import VehicleId
from service.vda5050.inbound import Accepted, Inbox, Reason, Refused
from service.vda5050.messages import Connection, Factsheet, State, Visualization

# messages recorded from the peer (tests/vda5050/agents.js) through mosquitto
RECORDED: dict[str, dict[str, Any]] = json.loads(
    (Path(__file__).parent / "recorded.json").read_text()
)
VEHICLE = VehicleId("acme", "agv-1")
PREFIX = "uagv/v2/acme/agv-1"


def inbox() -> Inbox:
    box = Inbox("uagv")
    box.vehicles.add(VEHICLE)
    return box


def payload(msg: dict[str, Any], **changes: Any) -> bytes:
    out = copy.deepcopy(msg)
    out.update(changes)
    return json.dumps(out).encode()


@pytest.mark.parametrize(
    ("name", "topic", "kind"),
    [
        ("state_idle", "state", State),
        ("state_driving", "state", State),
        ("state_done", "state", State),
        ("visualization_driving", "visualization", Visualization),
        ("connection", "connection", Connection),
        ("factsheet", "factsheet", Factsheet),
    ],
)
def test_the_peers_messages_are_read(name: str, topic: str, kind: type) -> None:
    box = inbox()
    out = box.check(f"{PREFIX}/{topic}", payload(RECORDED[name]))
    assert isinstance(out, Accepted), out
    assert isinstance(out.message, kind)
    assert out.vehicle == VEHICLE
    assert not box.refused


def test_a_driving_state_gives_what_ontime_uses() -> None:
    out = inbox().check(f"{PREFIX}/state", payload(RECORDED["state_driving"]))
    assert isinstance(out, Accepted)
    msg = out.message
    assert isinstance(msg, State)
    assert msg.driving is True
    assert msg.order_id == "rec-1"
    assert msg.last_node_sequence_id == 0
    assert msg.agv_position is not None and msg.agv_position.map_id == "open"
    assert msg.velocity is not None and msg.velocity.vx == pytest.approx(1.8)
    assert [n.sequence_id for n in msg.node_states] == [2]


def test_the_factsheet_gives_the_limits_and_intervals() -> None:
    out = inbox().check(f"{PREFIX}/factsheet", payload(RECORDED["factsheet"]))
    assert isinstance(out, Accepted)
    msg = out.message
    assert isinstance(msg, Factsheet)
    pp = msg.physical_parameters
    assert pp is not None
    assert (pp.speed_max, pp.acceleration_max, pp.deceleration_max) == (1.8, 0.5, 0.5)
    timing = msg.protocol_limits.timing if msg.protocol_limits else None
    assert timing is not None and timing.default_state_interval == 1.0


STATE = RECORDED["state_idle"]


@pytest.mark.parametrize(
    ("topic", "body", "reason"),
    [
        (f"{PREFIX}/state", b"{not json", Reason.MALFORMED),
        (f"{PREFIX}/state", b"[]", Reason.MALFORMED),
        (f"{PREFIX}/state", payload(STATE, driving="yes"), Reason.MALFORMED),
        (f"{PREFIX}/state", payload(STATE, headerId=None), Reason.MALFORMED),
        (f"{PREFIX}/state", payload(STATE, timestamp="yesterday"), Reason.MALFORMED),
        (f"{PREFIX}/state", payload(STATE, timestamp="2026-12-24T12:00:00"), Reason.MALFORMED),
        (
            f"{PREFIX}/state",
            json.dumps(STATE).replace('"x": 5', '"x": 1e999').encode(),
            Reason.MALFORMED,
        ),
        (f"{PREFIX}/state", payload(STATE, serialNumber="agv-2"), Reason.MALFORMED),
        (f"{PREFIX}/state", b"{" + b" " * (2 * 1024 * 1024) + b"}", Reason.MALFORMED),
        ("uagv/v2/acme/agv-1/order", payload(STATE), Reason.MALFORMED),
        ("uagv/v2/acme/state", payload(STATE), Reason.MALFORMED),
        ("other/v2/acme/agv-1/state", payload(STATE), Reason.MALFORMED),
        ("uagv/v2/acme/agv-7/state", payload(STATE, serialNumber="agv-7"), Reason.UNKNOWN_VEHICLE),
        ("uagv/v1/acme/agv-1/state", payload(STATE), Reason.WRONG_VERSION),
        (f"{PREFIX}/state", payload(STATE, version="1.1.0"), Reason.WRONG_VERSION),
        (f"{PREFIX}/state", payload(STATE, version="3.0.0"), Reason.WRONG_VERSION),
        (f"{PREFIX}/state", payload(STATE, version="2.0"), Reason.WRONG_VERSION),
    ],
)
def test_a_bad_message_is_refused_with_its_reason(topic: str, body: bytes, reason: Reason) -> None:
    box = inbox()
    out = box.check(topic, body)
    assert isinstance(out, Refused)
    assert out.reason is reason, out.detail
    assert box.refused == {reason: 1}


def test_version_2_1_is_read() -> None:
    out = inbox().check(f"{PREFIX}/state", payload(STATE, version="2.1.0"))
    assert isinstance(out, Accepted)


def test_an_older_or_repeated_header_id_or_an_older_timestamp_is_out_of_order() -> None:
    box = inbox()
    first = payload(STATE, headerId=10, timestamp="2026-12-24T12:00:01.00Z")
    assert isinstance(box.check(f"{PREFIX}/state", first), Accepted)
    for body in (
        first,  # the same message again
        payload(STATE, headerId=9, timestamp="2026-12-24T12:00:02.00Z"),
        payload(STATE, headerId=11, timestamp="2026-12-24T12:00:00.50Z"),
    ):
        out = box.check(f"{PREFIX}/state", body)
        assert isinstance(out, Refused) and out.reason is Reason.OUT_OF_ORDER
    newer = payload(STATE, headerId=11, timestamp="2026-12-24T12:00:01.10Z")
    assert isinstance(box.check(f"{PREFIX}/state", newer), Accepted)
    # each topic counts on its own
    vis = payload(RECORDED["visualization_driving"], headerId=1)
    assert isinstance(box.check(f"{PREFIX}/visualization", vis), Accepted)
    assert box.refused == {Reason.OUT_OF_ORDER: 3}


def test_a_vehicle_that_connects_again_numbers_anew() -> None:
    box = inbox()
    conn = RECORDED["connection"]
    online = payload(conn, headerId=1, timestamp="2026-12-24T12:00:00.00Z")
    assert isinstance(box.check(f"{PREFIX}/connection", online), Accepted)
    late = payload(STATE, headerId=500, timestamp="2026-12-24T12:05:00.00Z")
    assert isinstance(box.check(f"{PREFIX}/state", late), Accepted)
    # its last will, written when it connected: old header, still news
    will = payload(
        conn, connectionState="CONNECTIONBROKEN", headerId=0, timestamp="2026-12-24T12:00:00.0Z"
    )
    out = box.check(f"{PREFIX}/connection", will)
    assert isinstance(out, Accepted)
    # it comes back: ONLINE with headerId 1 again, then its states from 0
    again = payload(conn, headerId=1, timestamp="2026-12-24T12:06:00.00Z")
    assert isinstance(box.check(f"{PREFIX}/connection", again), Accepted)
    fresh = payload(STATE, headerId=0, timestamp="2026-12-24T12:06:00.50Z")
    assert isinstance(box.check(f"{PREFIX}/state", fresh), Accepted)
    # a retained message of the earlier session is not news
    stale = payload(RECORDED["factsheet"], headerId=0, timestamp="2026-12-24T12:01:00.00Z")
    out = box.check(f"{PREFIX}/factsheet", stale)
    assert isinstance(out, Refused) and out.reason is Reason.OUT_OF_ORDER
    # nor an ONLINE older than the last one
    replay = payload(conn, headerId=1, timestamp="2026-12-24T12:00:00.00Z")
    out = box.check(f"{PREFIX}/connection", replay)
    assert isinstance(out, Refused) and out.reason is Reason.OUT_OF_ORDER


def test_the_retained_messages_of_a_vehicle_not_yet_added_are_held_for_it() -> None:
    box = Inbox("uagv")
    conn, fact = payload(RECORDED["connection"]), payload(RECORDED["factsheet"])
    assert isinstance(box.check(f"{PREFIX}/connection", conn), Refused)
    assert isinstance(box.check(f"{PREFIX}/factsheet", fact), Refused)
    assert isinstance(box.check(f"{PREFIX}/state", payload(STATE)), Refused)
    assert box.refused == {Reason.UNKNOWN_VEHICLE: 3}
    box.vehicles.add(VEHICLE)
    held = box.take_held(VEHICLE)
    assert held == [(f"{PREFIX}/connection", conn), (f"{PREFIX}/factsheet", fact)]
    assert all(isinstance(box.check(t, p), Accepted) for t, p in held)
    assert box.take_held(VEHICLE) == []


def test_a_fuzz_of_broken_messages_never_raises() -> None:
    import random

    rng = random.Random(5050)
    box = inbox()
    base = json.dumps(RECORDED["state_driving"]).encode()
    for _ in range(2000):
        body = bytearray(base)
        for _ in range(rng.randint(1, 8)):
            body[rng.randrange(len(body))] = rng.randrange(256)
        out = box.check(f"{PREFIX}/{rng.choice(['state', 'visualization', 'factsheet'])}", body)
        assert isinstance(out, Accepted | Refused)
    assert sum(box.refused.values()) > 1000
