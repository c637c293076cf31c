"""The hub: a slow client keeps the latest message per key, never an unbounded queue."""

from __future__ import annotations

import asyncio
import json
from typing import Any

from service.hub import MAX_UNKEYED, Hub, Message, encode_message


def pose(robot: str, t: float) -> dict[str, object]:
    return {"type": "pose", "robot_id": robot, "t_s": t}


def decoded(texts: list[str]) -> list[dict[str, Any]]:
    return [json.loads(t) for t in texts]


def test_a_slow_client_gets_the_latest_pose_per_robot() -> None:
    hub = Hub()
    sub = hub.subscribe("telemetry")
    for i in range(10_000):
        hub.publish("telemetry", pose("a", i))
        hub.publish("telemetry", pose("b", i))
    assert len(sub) == 2
    batch = decoded(sub.drain())
    assert [(m["robot_id"], m["t_s"]) for m in batch] == [("a", 9999), ("b", 9999)]


def test_one_off_messages_are_bounded_and_the_oldest_dropped() -> None:
    hub = Hub()
    sub = hub.subscribe("alerts")
    for i in range(MAX_UNKEYED + 50):
        hub.publish("alerts", {"type": "margin_negative", "robot_id": "a", "n": i})
    assert len(sub) == MAX_UNKEYED
    assert sub.dropped == 50
    assert decoded(sub.drain())[0]["n"] == 50


def test_a_filter_sees_only_its_robot_and_topics_are_separate() -> None:
    hub = Hub()
    only_a = hub.subscribe("telemetry", lambda m: m.get("robot_id") == "a")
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


def test_a_message_is_encoded_once_for_all_its_subscribers() -> None:
    encoded: list[Message] = []

    def counting(msg: Message) -> str:
        encoded.append(msg)
        return encode_message(msg)

    hub = Hub(encode=counting)
    subs = [hub.subscribe("telemetry") for _ in range(50)]
    only_b = hub.subscribe("telemetry", lambda m: m.get("robot_id") == "b")
    hub.publish("telemetry", pose("a", 1))
    hub.publish("telemetry", {"type": "event", "robot_id": "a", "kind": "replanned"})
    assert len(encoded) == 2  # not 2 x 50
    texts = [s.drain() for s in subs]
    assert all(t == texts[0] for t in texts) and len(texts[0]) == 2
    assert all(a is b for t in texts for a, b in zip(t, texts[0], strict=True))  # one copy
    assert len(only_b) == 0
    hub.publish("alerts", pose("a", 2))  # a topic nobody reads costs no encoding
    assert len(encoded) == 2
