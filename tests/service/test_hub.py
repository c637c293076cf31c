"""The hub: a slow client keeps the latest messages per key, never an unbounded queue; a
message is encoded once, however many clients take it."""

from __future__ import annotations

import asyncio
import json
from typing import Any

from service.hub import MAX_UNKEYED, Hub, Message, encode_message
from service.messages import AlertMsg, EventMsg, PoseMsg, Velocity


def decoded(texts: list[str]) -> list[dict[str, Any]]:
    return [json.loads(t) for t in texts]


def pose(robot: str, t: float) -> PoseMsg:
    return PoseMsg(
        robot_id=robot,
        mission_id=None,
        t_s=t,
        time="2025-01-02T03:04:05.000Z",
        x=0.0,
        y=0.0,
        theta=0.0,
        velocity=Velocity(0.0, 0.0, 0.0),
        speed_mps=0.0,
        v_ref_mps=None,
        mode="idle",
        leg=None,
        margin_s=None,
        lateness_s=None,
    )


def alert(n: int) -> AlertMsg:
    return AlertMsg(
        type="margin_negative",
        robot_id="a",
        mission_id=None,
        t_s=None,
        time="2025-01-02T03:04:05.000Z",
        margin_s=None,
        predicted_lateness_s=None,
        message=str(n),
    )


def test_a_slow_client_gets_the_latest_two_poses_per_robot() -> None:
    hub = Hub()
    sub = hub.subscribe("telemetry")
    for i in range(10_000):
        hub.publish("telemetry", pose("a", i))
        hub.publish("telemetry", pose("b", i))
    assert len(sub) == 4  # two slots per robot, however many poses came
    batch = decoded(sub.drain())
    assert [(m["robot_id"], m["t_s"]) for m in batch] == [
        ("a", 9998),
        ("b", 9998),
        ("a", 9999),
        ("b", 9999),
    ]


def test_one_off_messages_are_bounded_and_the_oldest_dropped() -> None:
    hub = Hub()
    sub = hub.subscribe("alerts")
    for i in range(MAX_UNKEYED + 50):
        hub.publish("alerts", alert(i))
    assert len(sub) == MAX_UNKEYED
    assert sub.dropped == 50
    assert decoded(sub.drain())[0]["message"] == "50"


def test_a_filter_sees_only_its_robot_and_topics_are_separate() -> None:
    hub = Hub()
    only_a = hub.subscribe("telemetry", lambda m: m.robot() == "a")
    alerts = hub.subscribe("alerts")
    hub.publish("telemetry", pose("a", 1))
    hub.publish("telemetry", pose("b", 1))
    assert [m["robot_id"] for m in decoded(only_a.drain())] == ["a"]
    assert len(alerts) == 0


def test_next_batch_wakes_on_publish_and_on_close() -> None:
    async def scenario() -> None:
        hub = Hub()
        sub = hub.subscribe("telemetry")
        waiter = asyncio.create_task(sub.next_batch())
        await asyncio.sleep(0)
        hub.publish("telemetry", pose("a", 1))
        assert decoded(await waiter)[0]["t_s"] == 1
        waiter = asyncio.create_task(sub.next_batch())
        await asyncio.sleep(0)
        hub.close()
        assert await waiter == []
        assert sub.closed

    asyncio.run(scenario())


def counting_hub() -> tuple[Hub, list[Message]]:
    """A hub, and the messages it encoded, in order."""
    encoded: list[Message] = []

    def counting(msg: Message) -> str:
        encoded.append(msg)
        return encode_message(msg)

    return Hub(encode=counting), encoded


def test_a_message_is_encoded_once_for_all_its_subscribers() -> None:
    hub, encoded = counting_hub()
    subs = [hub.subscribe("telemetry") for _ in range(50)]
    only_b = hub.subscribe("telemetry", lambda m: m.robot() == "b")
    hub.publish("telemetry", pose("a", 1))
    event = EventMsg(robot_id="a", mission_id=None, t_s=None, time="t", kind="replanned", data={})
    hub.publish("telemetry", event)
    assert len(encoded) == 2  # not 2 x 50
    texts = [s.drain() for s in subs]
    assert all(t == texts[0] for t in texts) and len(texts[0]) == 2
    assert all(a is b for t in texts for a, b in zip(t, texts[0], strict=True))  # one copy
    assert len(only_b) == 0
    hub.publish("alerts", pose("a", 2))  # a topic nobody reads costs no encoding
    assert len(encoded) == 2


def test_two_poses_of_one_robot_between_two_frames_both_arrive_in_order() -> None:
    hub = Hub()
    sub = hub.subscribe("telemetry")
    hub.publish("telemetry", pose("a", 1))
    hub.publish("telemetry", pose("b", 1))
    hub.publish("telemetry", pose("a", 2))
    batch = decoded(sub.drain())
    assert [(m["robot_id"], m["t_s"]) for m in batch] == [("a", 1), ("b", 1), ("a", 2)]
    for t in (3, 4, 5):  # a third pose pushes out the oldest; the two latest stay in order
        hub.publish("telemetry", pose("a", t))
    assert [m["t_s"] for m in decoded(sub.drain())] == [4, 5]


def test_an_in_process_reader_gets_the_messages_themselves_and_costs_no_encoding() -> None:
    hub, encoded = counting_hub()
    reader = hub.subscribe_messages("telemetry")
    first, second = pose("a", 1), pose("b", 1)
    hub.publish("telemetry", first)
    hub.publish("telemetry", second)
    assert encoded == []  # nobody reads text: nothing is encoded
    client = hub.subscribe("telemetry")
    third = pose("a", 2)
    hub.publish("telemetry", third)
    assert encoded == [third]  # once, for the client; the reader takes the object
    assert [m is o for m, o in zip(reader.drain(), (first, second, third), strict=True)] == [
        True,
        True,
        True,
    ]
    assert decoded(client.drain())[0]["t_s"] == 2


def test_an_in_process_reader_keeps_the_latest_per_key_and_is_closed_with_the_hub() -> None:
    hub = Hub()
    reader = hub.subscribe_messages("telemetry", lambda m: m.robot() == "a")
    for t in (1, 2, 3):
        hub.publish("telemetry", pose("a", t))
    hub.publish("telemetry", pose("b", 9))  # filtered out
    assert [m.t_s for m in reader.drain() if isinstance(m, PoseMsg)] == [2, 3]
    hub.unsubscribe("telemetry", reader)
    assert reader.closed
    hub.publish("telemetry", pose("a", 4))
    assert len(reader) == 0
    again = hub.subscribe_messages("alerts")
    hub.close()
    assert again.closed
