"""The sender against a real HTTP receiver, the history's writer and the hub, without the
fleet: a backlog of many robots found at start is delivered once, each robot's in order,
with alerts raised meanwhile; an alert raised while its robot's attempt is under way
follows that attempt; the pending gauge comes down to nothing."""

from __future__ import annotations

import asyncio
import sqlite3
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import pytest

from service.clock import WorldClock, iso_from_unix
from service.fleet.publish import Publisher
from service.hub import Hub
from service.messages import AlertMsg
from service.metrics import Metrics
from service.store import history
from service.store.writer import Store
from service.webhooks import sender
from service.webhooks.config import DeliveryPolicy, Webhook
from service.webhooks.sender import AlertWebhooks
from service.webhooks.state import DeliveryState
from tests.service.conftest import free_port
from tests.service.receiver import Receiver, Taken

SECRET = "test-secret-0123456789abcdef"
BOUND_S = 60.0  # [s] a bound that stops a broken test, never a measurement
POLICY = DeliveryPolicy(timeout_s=0.5, retry_initial_s=0.05, retry_max_s=0.2)
HISTORY_DAYS = 30.0


def alert(robot_id: str, n: int) -> AlertMsg:
    return AlertMsg(
        type="mission_completed",
        robot_id=robot_id,
        mission_id=f"m-{n}",
        t_s=float(n),
        time=iso_from_unix(time.time()),
        margin_s=1.0,
        predicted_lateness_s=0.0,
        message=f"alert {n} of {robot_id}",
    )


@pytest.fixture(autouse=True)
def quick_tidy(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sender, "TIDY_EVERY_S", 0.2)  # the pending gauge follows sooner


def webhooks(hook: Webhook, store: Store, hub: Hub, metrics: Metrics) -> AlertWebhooks:
    return AlertWebhooks((hook,), POLICY, store, hub, WorldClock.start(1.0), metrics, HISTORY_DAYS)


async def until(done: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + BOUND_S
    while not done():
        assert time.monotonic() < deadline, f"{what}: not within {BOUND_S:g} s"
        await asyncio.sleep(0.02)


def pending_gauge(metrics: Metrics, hook: Webhook) -> float | None:
    return metrics.registry.get_sample_value(
        "ontime_alert_deliveries_pending", {"webhook": "0", "host": hook.host}
    )


def raised_by_robot(conn: sqlite3.Connection) -> dict[str, list[int]]:
    """Each robot's alert ids in the order they were raised (the order of their ids)."""
    out: dict[str, list[int]] = {}
    for alert_id, robot_id in conn.execute("SELECT id, robot_id FROM alerts ORDER BY id"):
        out.setdefault(robot_id, []).append(alert_id)
    return out


def tried(conn: sqlite3.Connection) -> list[tuple[str, int]]:
    """The robot and alert of each delivery tried so far."""
    rows = conn.execute(
        "SELECT robot_id, alert_id FROM deliveries WHERE attempts > 0 ORDER BY alert_id"
    )
    return [(row[0], row[1]) for row in rows]


def check_once_in_order(taken: list[Taken], raised: dict[str, list[int]]) -> None:
    """Every alert `raised` came exactly once, signed, and each robot's in order."""
    came: dict[str, list[int]] = {}
    for t in taken:
        assert t.signed
        came.setdefault(t.alert["robot_id"], []).append(t.alert["id"])
    assert came == raised


def test_a_backlog_of_many_robots_is_delivered_after_a_restart_in_order_per_robot(
    tmp_path: Path,
) -> None:
    robots = [f"amr-{i:02d}" for i in range(40)]  # five times the attempts under way at once
    receiver = Receiver(SECRET, port=free_port())  # nobody listens there yet
    hook = Webhook(0, receiver.url, SECRET)
    store = Store(tmp_path / "ontime.db")
    store.start()

    async def first_run() -> None:
        """The receiver is down: attempts fail, then the service stops."""
        for n in range(3):
            for r in robots:
                await store.call(partial(history.insert_alert, a=alert(r, n), webhooks=[hook]))
        sending = webhooks(hook, store, Hub(), Metrics())
        await sending.start()
        deadline = time.monotonic() + BOUND_S
        while len(await store.call(tried)) < 2 * sender.MAX_IN_FLIGHT:
            assert time.monotonic() < deadline, "failed attempts: not within the bound"
            await asyncio.sleep(0.02)
        await sending.stop()

    async def second_run() -> None:
        """The receiver answers: the backlog goes, while bursts of alerts are raised (some
        of them while their robot's attempt is under way)."""
        hub = Hub()
        metrics = Metrics()
        publish = Publisher(hub, store, (hook,))
        sending = webhooks(hook, store, hub, metrics)
        await sending.start()
        for n in range(3, 8):
            await asyncio.sleep(0.03)
            publish.alerts([alert(r, n) for r in robots[n % 4 :: 2]])
        total = await store.call(
            lambda c: c.execute("SELECT COUNT(*) FROM deliveries").fetchone()[0]
        )
        await until(lambda: len(receiver.deliveries()) >= total, "the backlog and the bursts")
        await until(lambda: pending_gauge(metrics, hook) == 0, "the pending gauge at 0")
        await asyncio.sleep(0.3)  # nothing more comes
        await sending.stop()

    try:
        asyncio.run(first_run())
        first = store.call_blocking(raised_by_robot)
        # what was tried is each robot's first alert only: its next waits for it
        assert {a for _, a in store.call_blocking(tried)} <= {ids[0] for ids in first.values()}
        receiver.delay_s = 0.03  # attempts under way across the sender's turns
        with receiver:
            asyncio.run(second_run())
        check_once_in_order(receiver.deliveries(), store.call_blocking(raised_by_robot))
        states = store.call_blocking(
            lambda c: {row[0] for row in c.execute("SELECT state FROM deliveries")}
        )
        assert states == {DeliveryState.DELIVERED.value}
        assert max(t.attempt for t in receiver.deliveries()) >= 2  # tried in the first run
    finally:
        store.close()


def test_an_alert_raised_while_its_robots_attempt_is_under_way_follows_it(
    tmp_path: Path,
) -> None:
    store = Store(tmp_path / "ontime.db")
    store.start()

    async def scenario(receiver: Receiver) -> None:
        hook = Webhook(0, receiver.url, SECRET)
        hub = Hub()
        publish = Publisher(hub, store, (hook,))
        sending = webhooks(hook, store, hub, Metrics())
        await sending.start()
        receiver.hang()  # takes the first attempt in, and does not answer it
        publish.alerts([alert("amr-1", 0)])
        await until(lambda: receiver.held >= 1, "the first attempt under way")
        publish.alerts([alert("amr-1", 1)])  # while it is
        await asyncio.sleep(0.1)
        receiver.answer()  # the held attempt fails; its retry, then the next alert, get in
        await until(lambda: len(receiver.deliveries()) >= 2, "both alerts")
        await asyncio.sleep(0.3)  # nothing more comes
        await sending.stop()

    try:
        with Receiver(SECRET) as receiver:
            asyncio.run(scenario(receiver))
        check_once_in_order(receiver.deliveries(), store.call_blocking(raised_by_robot))
        first, second = receiver.deliveries()
        assert first.attempt >= 2 and second.attempt == 1
    finally:
        store.close()
