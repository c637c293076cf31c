"""Alert webhooks against a real HTTP receiver on 127.0.0.1: every alert arrives once, in
order per robot, signed; what a hanging receiver missed follows when it answers again, and
the robots' control periods keep their time meanwhile; what was pending when the service
stopped is delivered after its restart; what stays undelivered past the retention is given
up."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from service.webhooks.config import DeliveryPolicy, Webhook
from tests.service.conftest import Server, free_port
from tests.service.receiver import Receiver, Taken
from tests.service.test_e2e import ServeProcess

SECRET = "test-secret-0123456789abcdef"
BOUND_S = 120.0  # [s] a bound that stops a broken test, never a measurement
SPEED = 4.0  # world seconds per wall second: the workers keep their periods on two cores
HANG_S = 30.0  # [s] wall: the receiver's outage, as the issue has it
# A hanging receiver is given up on after 1 s, and retried after 0.25 s doubled up to 2 s
POLICY = DeliveryPolicy(timeout_s=1.0, retry_initial_s=0.25, retry_max_s=2.0)
ROBOTS = (("r1", 0.0), ("r2", -8.0))  # on the paper map's open floor, 5 m legs east
# How far the share of control periods on time may fall while the receiver hangs, against
# the share while it answered: the machine's other work moves it by a point or so; an event
# loop held 1 s per attempt (a blocking client) took 12 to 17 points off it
ON_TIME_SLACK = 0.05
UP_WORLD_S = 40.0  # [s] world time measured with the receiver answering, before it hangs


def until(done: Callable[[], bool], what: str, bound_s: float = BOUND_S) -> None:
    deadline = time.monotonic() + bound_s
    while not done():
        assert time.monotonic() < deadline, f"{what}: not within {bound_s:g} s"
        time.sleep(0.1)  # a server in another thread or process: there is no clock to drive


def queue_late_missions(http: httpx.Client, robot_id: str, y: float, n: int) -> None:
    """The robot and `n` short missions, each due when it is posted: each raises
    mission_predicted_late at once, then margin_negative, mission_late and
    mission_completed as it runs (the robot goes east and back)."""
    made = http.post("/robots", json={"id": robot_id, "pose": {"x": 0.0, "y": y}})
    assert made.status_code == 201, made.text
    for i in range(n):
        body = {
            "robot_id": robot_id,
            "due_at": datetime.now(UTC).isoformat(),
            "waypoints": [
                {"x": 5.0 if i % 2 == 0 else 0.0, "y": y, "theta": 0.0, "duration_s": 10.0}
            ],
        }
        made = http.post("/missions", json=body)
        assert made.status_code == 201, made.text


def all_alerts(http: httpx.Client) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    after: int | None = None
    while True:
        params: dict[str, Any] = {"limit": 1000}
        if after is not None:
            params["after_id"] = after
        page = http.get("/alerts", params=params).json()
        out += page["alerts"]
        after = page["next_after_id"]
        if after is None:
            return out


def samples(http: httpx.Client) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    text = http.get("/metrics").text
    return {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for family in text_string_to_metric_families(text)
        for s in family.samples
    }


def periods(http: httpx.Client) -> tuple[float, float]:
    """Control periods stepped and those stepped late, over every worker."""
    found = samples(http)
    total = sum(
        v for (name, _), v in found.items() if name == "ontime_worker_control_periods_total"
    )
    late = sum(
        v for (name, _), v in found.items() if name == "ontime_worker_control_periods_late_total"
    )
    return total, late


def on_time(before: tuple[float, float], after: tuple[float, float]) -> float:
    steps = after[0] - before[0]
    assert steps > 0
    return 1.0 - (after[1] - before[1]) / steps


def deliveries(http: httpx.Client, host: str, result: str) -> float:
    key = ("ontime_alert_deliveries_total", (("host", host), ("result", result), ("webhook", "0")))
    return samples(http)[key]


def delivered_through(http: httpx.Client, last_id: int) -> bool:
    return all(
        a["deliveries"][0]["state"] == "delivered" for a in all_alerts(http) if a["id"] <= last_id
    )


def check_arrived_once_in_order_signed(shown: list[dict[str, Any]], taken: list[Taken]) -> None:
    """Every alert `shown` by GET /alerts (and delivered) came to the receiver exactly once,
    as GET /alerts shows it, signed, under its delivery's id, and each robot's in order."""
    assert taken and all(t.signed for t in taken)
    ids = [t.alert["id"] for t in taken]
    assert len(ids) == len(set(ids)), "an alert came twice"
    assert len({t.delivery_id for t in taken}) == len(taken)
    by_id = {t.alert["id"]: t for t in taken}
    for a in shown:
        (d,) = a["deliveries"]
        assert d["state"] == "delivered" and d["delivered_at"] is not None, a
        t = by_id[a["id"]]
        assert t.delivery_id == d["id"] and t.attempt == d["attempts"]
        assert t.alert == {k: v for k, v in a.items() if k != "deliveries"}
        assert t.body["delivery_id"] == d["id"] and t.body["attempt"] == t.attempt
        assert datetime.fromisoformat(t.body["sent_at"]).timestamp() == t.timestamp
    for robot in {a["robot_id"] for a in shown}:
        came = [t.alert["id"] for t in taken if t.alert["robot_id"] == robot]
        assert came == sorted(came), f"robot {robot}'s alerts came out of order"


@pytest.mark.alone
def test_every_alert_arrives_once_in_order_and_what_a_hanging_receiver_missed_follows(
    make_server: Callable[..., Server],
) -> None:
    with Receiver(SECRET) as receiver:
        hook = Webhook(0, receiver.url, SECRET)
        srv = make_server(speed=SPEED, alert_webhooks=(hook,), webhook_policy=POLICY)
        for robot_id, y in ROBOTS:
            queue_late_missions(srv.http, robot_id, y, n=20)  # about 200 s of world time

        # The receiver answers: the alerts come as they are raised.
        until(lambda: len(receiver.deliveries()) >= 12, "the first deliveries")
        start = periods(srv.http)
        world = srv.http.get("/healthz").json()["world_t_s"]
        until(
            lambda: srv.http.get("/healthz").json()["world_t_s"] > world + UP_WORLD_S,
            "world time with the receiver up",
        )
        up = periods(srv.http)

        # It hangs: it takes each connection and its request, and never answers.
        receiver.hang()
        until(lambda: receiver.held >= 1, "an attempt held")  # none answered since
        taken_before = len(receiver.deliveries())
        hang_ends = time.monotonic() + HANG_S
        while time.monotonic() < hang_ends:
            assert srv.http.get("/healthz").status_code == 200  # the loop serves throughout
            time.sleep(1.0)
        hung = periods(srv.http)
        during = all_alerts(srv.http)
        missed = [a for a in during if a["deliveries"][0]["state"] == "pending"]
        assert len(missed) >= 10, "alerts are raised while the receiver hangs"
        tried = [a["deliveries"][0] for a in missed if a["deliveries"][0]["attempts"]]
        assert tried and all(d["last_error"] == "No answer within 1 s." for d in tried)
        assert len(tried) <= len(ROBOTS)  # a robot's next waits for the one before
        assert receiver.held >= 2 and len(receiver.deliveries()) == taken_before
        assert deliveries(srv.http, hook.host, "failed") >= receiver.held - len(ROBOTS)
        assert on_time(up, hung) >= on_time(start, up) - ON_TIME_SLACK, (start, up, hung)

        # It answers again: what it missed comes, in order, once.
        receiver.answer()
        last = during[-1]["id"]
        until(lambda: delivered_through(srv.http, last), "the missed alerts")
        shown = [a for a in all_alerts(srv.http) if a["id"] <= last]
        check_arrived_once_in_order_signed(shown, receiver.deliveries())
        assert {a["id"] for a in missed} <= {t.alert["id"] for t in receiver.deliveries()}
        assert max(t.attempt for t in receiver.deliveries()) >= 2  # a hung one, again
        assert deliveries(srv.http, hook.host, "delivered") >= len(shown)
        assert deliveries(srv.http, hook.host, "given_up") == 0


@pytest.mark.e2e
def test_alerts_pending_when_the_service_stops_are_delivered_after_its_restart(
    tmp_path: Path,
) -> None:
    """`ontime serve --alert-webhook URL`, the secret in the environment: the receiver is
    down for the whole first run; the second run on the same database delivers it all."""
    receiver = Receiver(SECRET, port=free_port())  # nobody listens there yet
    db = tmp_path / "ontime.db"
    env = {**os.environ, "ONTIME_ALERT_WEBHOOK_SECRET": SECRET}
    flags = ("--alert-webhook", receiver.url)
    first = ServeProcess(db, speed=20.0, extra=flags, env=env)
    try:
        queue_late_missions(first.http, "r1", 0.0, n=3)
        until(
            lambda: (
                len(first.http.get("/missions", params={"status": "completed"}).json()["missions"])
                == 3
            ),
            "three missions completed",
        )
        kept = all_alerts(first.http)
        assert len(kept) >= 9 and {a["deliveries"][0]["state"] for a in kept} == {"pending"}
        until(lambda: all_alerts(first.http)[0]["deliveries"][0]["attempts"] >= 1, "a try")
        head = all_alerts(first.http)[0]["deliveries"][0]
        assert head["last_error"].startswith("ConnectError")  # refused: nobody listens
        assert all(a["deliveries"][0]["attempts"] == 0 for a in all_alerts(first.http)[1:])
    finally:
        assert first.stop() == 0

    with receiver:
        again = ServeProcess(db, speed=20.0, extra=flags, env=env)
        try:
            last = kept[-1]["id"]
            until(lambda: delivered_through(again.http, last), "the alerts of the first run")
            shown = [a for a in all_alerts(again.http) if a["id"] <= last]
            taken = [t for t in receiver.deliveries() if t.alert["id"] <= last]
            assert [t.alert["id"] for t in taken] == [a["id"] for a in kept]
            check_arrived_once_in_order_signed(shown, taken)
            assert taken[0].attempt >= 2  # tried in the first run, delivered in the second
            host = Webhook(0, receiver.url, SECRET).host
            assert deliveries(again.http, host, "delivered") == len(kept)
        finally:
            assert again.stop() == 0


def test_a_delivery_not_made_within_the_retention_is_given_up(
    make_server: Callable[..., Server],
) -> None:
    url = f"http://127.0.0.1:{free_port()}/ontime/alerts"  # nobody ever listens there
    hook = Webhook(0, url, SECRET)
    retention_days = 2.0 / 86400  # 2 s: the alerts outlive it within the test
    srv = make_server(
        speed=20.0, alert_webhooks=(hook,), webhook_policy=POLICY, history_days=retention_days
    )
    queue_late_missions(srv.http, "r1", 0.0, n=1)

    def given_up() -> bool:
        shown = all_alerts(srv.http)
        return len(shown) >= 3 and all(a["deliveries"][0]["state"] == "given_up" for a in shown)

    until(given_up, "the alerts given up")
    shown = all_alerts(srv.http)
    assert all("retention" in a["deliveries"][0]["given_up_reason"] for a in shown)
    assert shown[0]["deliveries"][0]["attempts"] >= 1
    assert deliveries(srv.http, hook.host, "given_up") == len(shown)
    assert deliveries(srv.http, hook.host, "delivered") == 0
    pending = ("ontime_alert_deliveries_pending", (("host", hook.host), ("webhook", "0")))
    until(lambda: samples(srv.http)[pending] == 0, "nothing pending")
