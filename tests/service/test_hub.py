"""The hub: a slow client keeps the latest message per key, never an unbounded queue."""

from __future__ import annotations

import asyncio

from service.hub import MAX_UNKEYED, Hub


def pose(robot: str, t: float) -> dict[str, object]:
    return {"type": "pose", "robot_id": robot, "t_s": t}


def test_a_slow_client_gets_the_latest_pose_per_robot() -> None:
    hub = Hub()
    sub = hub.subscribe("telemetry")
    for i in range(10_000):
        hub.publish("telemetry", pose("a", i))
        hub.publish("telemetry", pose("b", i))
    assert len(sub) == 2
    batch = sub.drain()
    assert [(m["robot_id"], m["t_s"]) for m in batch] == [("a", 9999), ("b", 9999)]


def test_one_off_messages_are_bounded_and_the_oldest_dropped() -> None:
    hub = Hub()
    sub = hub.subscribe("alerts")
    for i in range(MAX_UNKEYED + 50):
        hub.publish("alerts", {"type": "margin_negative", "robot_id": "a", "n": i})
    assert len(sub) == MAX_UNKEYED
    assert sub.dropped == 50
    assert sub.drain()[0]["n"] == 50


def test_a_filter_sees_only_its_robot_and_topics_are_separate() -> None:
    hub = Hub()
    only_a = hub.subscribe("telemetry", lambda m: m.get("robot_id") == "a")
    alerts = hub.subscribe("alerts")
    hub.publish("telemetry", pose("a", 1))
    hub.publish("telemetry", pose("b", 1))
    assert [m["robot_id"] for m in only_a.drain()] == ["a"]
    assert len(alerts) == 0


def test_next_batch_wakes_on_publish_and_on_close() -> None:
    async def scenario() -> None:
        hub = Hub()
        sub = hub.subscribe("telemetry")
        waiter = asyncio.create_task(sub.next_batch())
        await asyncio.sleep(0)
        hub.publish("telemetry", pose("a", 1))
        assert (await waiter)[0]["t_s"] == 1
        waiter = asyncio.create_task(sub.next_batch())
        await asyncio.sleep(0)
        hub.close()
        assert await waiter == []
        assert sub.closed

    asyncio.run(scenario())
