"""The alert webhooks' outbox in the history: deliveries kept with their alert, each robot's
next one, the attempts' transitions, the give-ups and the retention."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from service.clock import iso_from_unix
from service.messages import AlertMsg
from service.store import db, deliveries, history
from service.store.deliveries import Attempt
from service.webhooks.state import DeliveryState, TransitionError, check_transition

T0 = 1_750_000_000.0  # [s] Unix: when the first alert of these tests is raised


@dataclass(frozen=True)
class Hook:
    key: str
    host: str


A = Hook("a" * 16, "mes.fab.example")
B = Hook("b" * 16, "ops.fab.example:8443")


def alert(robot_id: str, at_unix: float, kind: str = "mission_completed") -> AlertMsg:
    return AlertMsg(
        type=kind,  # type: ignore[arg-type]
        robot_id=robot_id,
        mission_id="m-1",
        t_s=1.0,
        time=iso_from_unix(at_unix),
        margin_s=2.0,
        predicted_lateness_s=0.0,
        message="done",
    )


@pytest.fixture
def conn(tmp_path: Path) -> Iterator[sqlite3.Connection]:
    c = db.connect(tmp_path / "h.db")
    yield c
    c.close()


CUTOFF = iso_from_unix(T0 - 86400)  # the retention's cutoff: one day before T0


def heads(conn: sqlite3.Connection, hook: Hook) -> list[tuple[str, int]]:
    return [(h.delivery.robot_id, h.alert.id) for h in deliveries.heads(conn, hook.key)]


def test_an_alert_is_kept_with_a_pending_delivery_to_each_webhook(
    conn: sqlite3.Connection,
) -> None:
    first = history.insert_alert(conn, alert("r1", T0), [A, B])
    history.insert_alert(conn, alert("r1", T0 + 1))  # no webhook then: no delivery
    (a, b) = history.alerts(conn, history.AlertFilter(), limit=10)
    assert a.id == first
    assert [(d.webhook, d.host, d.state, d.attempts) for d in a.deliveries] == [
        (A.key, A.host, DeliveryState.PENDING, 0),
        (B.key, B.host, DeliveryState.PENDING, 0),
    ]
    assert len({d.id for d in a.deliveries}) == 2  # one id per delivery
    assert b.deliveries == ()


def test_each_robot_is_served_in_order_and_robots_apart(conn: sqlite3.Connection) -> None:
    ids = {
        (robot, i): history.insert_alert(conn, alert(robot, T0 + i), [A])
        for i in range(3)
        for robot in ("r1", "r2")
    }
    assert heads(conn, A) == [("r1", ids["r1", 0]), ("r2", ids["r2", 0])]
    assert deliveries.tidy(conn, A.key, CUTOFF, ()) == deliveries.Tidy(0, frozenset(), 6)
    found = deliveries.next_of(conn, A.key, ["r1", "r2", "r9"])
    assert sorted(found) == ["r1", "r2"]  # r9 has nothing pending
    assert found["r1"].alert.alert == alert("r1", T0)
    assert deliveries.heads(conn, B.key) == []

    r1 = found["r1"].delivery
    failed = Attempt(r1.id, iso_from_unix(T0 + 5), "No answer within 10 s.")
    assert deliveries.record_attempt(conn, failed) is DeliveryState.PENDING
    # a failed attempt holds the robot's later alerts back, and not the other robot's
    again = deliveries.next_of(conn, A.key, ["r1"])["r1"].delivery
    assert again.id == r1.id and again.attempts == 1
    assert again.last_error == "No answer within 10 s."
    assert heads(conn, A) == [("r1", ids["r1", 0]), ("r2", ids["r2", 0])]

    done = Attempt(r1.id, iso_from_unix(T0 + 9), None)
    assert deliveries.record_attempt(conn, done) is DeliveryState.DELIVERED
    assert deliveries.next_of(conn, A.key, ["r1"])["r1"].alert.id == ids["r1", 1]
    assert heads(conn, A) == [("r2", ids["r2", 0]), ("r1", ids["r1", 1])]
    assert deliveries.tidy(conn, A.key, CUTOFF, ()).pending == 5
    (kept,) = history.alerts(conn, history.AlertFilter(robot_id="r1"), limit=1)[0].deliveries
    assert kept.state is DeliveryState.DELIVERED and kept.attempts == 2
    assert kept.delivered_at == iso_from_unix(T0 + 9)
    assert kept.last_error == "No answer within 10 s."  # what the last failure said


def test_an_ended_delivery_does_not_change(conn: sqlite3.Connection) -> None:
    history.insert_alert(conn, alert("r1", T0), [A])
    (head,) = deliveries.heads(conn, A.key)
    d = head.delivery.id
    assert deliveries.record_attempt(conn, Attempt(d, "t1", None)) is DeliveryState.DELIVERED
    assert deliveries.record_attempt(conn, Attempt(d, "t2", "late")) is DeliveryState.DELIVERED
    (kept,) = history.alerts(conn, history.AlertFilter(), limit=1)[0].deliveries
    assert kept.attempts == 1 and kept.last_error is None and kept.delivered_at == "t1"
    assert deliveries.record_attempt(conn, Attempt("no-such-delivery", "t", None)) is None


def test_the_lifecycle_allows_only_the_ends_out_of_pending() -> None:
    for new in DeliveryState:
        check_transition(DeliveryState.PENDING, new)
    for old in (DeliveryState.DELIVERED, DeliveryState.GIVEN_UP):
        assert old.ended
        for new in DeliveryState:
            with pytest.raises(TransitionError):
                check_transition(old, new)


def test_deliveries_older_than_the_retention_are_given_up_but_one_under_way(
    conn: sqlite3.Connection,
) -> None:
    old = [history.insert_alert(conn, alert(r, T0 - 2 * 86400), [A]) for r in ("r1", "r2")]
    young = history.insert_alert(conn, alert("r1", T0), [A])
    given_up = deliveries.tidy(conn, A.key, CUTOFF, ())
    assert given_up == deliveries.Tidy(2, frozenset({"r1", "r2"}), pending=1)
    assert heads(conn, A) == [("r1", young)]
    assert deliveries.tidy(conn, A.key, CUTOFF, ()).given_up == 0  # once

    stored = {s.id: s for s in history.alerts(conn, history.AlertFilter(), limit=10)}
    for alert_id in old:
        (d,) = stored[alert_id].deliveries
        assert d.state is DeliveryState.GIVEN_UP
        assert d.given_up_reason == deliveries.RETENTION_REASON
        assert d.attempts == 0 and d.last_attempt_at is None  # a give-up is no attempt

    # an attempt under way is spared: its answer decides, and a failure then gives it up
    history.insert_alert(conn, alert("r3", T0 - 2 * 86400), [A])
    sending = deliveries.next_of(conn, A.key, ["r3"])["r3"].delivery.id
    assert deliveries.tidy(conn, A.key, CUTOFF, (sending,)).given_up == 0
    failed = Attempt(sending, iso_from_unix(T0), "HTTP 503 Service Unavailable.", expired=True)
    assert deliveries.record_attempt(conn, failed) is DeliveryState.GIVEN_UP


def test_deliveries_to_a_webhook_no_longer_configured_are_given_up(
    conn: sqlite3.Connection,
) -> None:
    history.insert_alert(conn, alert("r1", T0), [A, B])
    assert deliveries.give_up_unconfigured(conn, [A.key]) == 1
    (stored,) = history.alerts(conn, history.AlertFilter(), limit=1)
    states = {d.webhook: (d.state, d.given_up_reason) for d in stored.deliveries}
    assert states == {
        A.key: (DeliveryState.PENDING, None),
        B.key: (DeliveryState.GIVEN_UP, deliveries.UNCONFIGURED_REASON),
    }
    assert deliveries.give_up_unconfigured(conn, []) == 1  # no webhook at all: none is sent


def test_the_retention_deletes_an_alert_with_its_deliveries(conn: sqlite3.Connection) -> None:
    history.insert_alert(conn, alert("r1", T0 - 2 * 86400), [A, B])
    kept = history.insert_alert(conn, alert("r1", T0), [A, B])
    cutoff = history.retention_cutoff(T0, 1.0)
    history.prune(conn, cutoff, iso_from_unix(cutoff), limit=100)
    rows = conn.execute("SELECT DISTINCT alert_id FROM deliveries").fetchall()
    assert [r[0] for r in rows] == [kept]


def test_every_robot_of_a_large_backlog_has_its_next_delivery_read(
    conn: sqlite3.Connection,
) -> None:
    robots = [f"r{i:04d}" for i in range(1200)]  # more alerts than one query names
    first = {r: history.insert_alert(conn, alert(r, T0), [A]) for r in robots}
    for r in robots:
        history.insert_alert(conn, alert(r, T0 + 1), [A])
    assert heads(conn, A) == [(r, first[r]) for r in robots]
    found = deliveries.next_of(conn, A.key, robots)
    assert {r: h.alert.id for r, h in found.items()} == first
    assert deliveries.tidy(conn, A.key, CUTOFF, ()).pending == 2 * len(robots)


BEFORE_WEBHOOKS = 3  # the schema version before the deliveries table


def test_a_history_file_before_webhooks_migrates_and_shows_no_deliveries(
    tmp_path: Path,
) -> None:
    path = tmp_path / "old.db"
    raw = sqlite3.connect(path)
    for script in db.MIGRATIONS[:BEFORE_WEBHOOKS]:
        assert isinstance(script, str)
        raw.executescript(script)
    raw.execute(f"PRAGMA user_version = {BEFORE_WEBHOOKS}")
    raw.execute(
        "INSERT INTO alerts (type, robot_id, mission_id, t_s, time, margin_s, "
        "predicted_lateness_s, message) VALUES ('mission_completed', 'amr-1', 'm-1', 3.0, "
        "'2025-01-02T03:04:05.000Z', 1.5, 0.0, 'done')"
    )
    raw.commit()
    raw.close()
    conn = db.connect(path)
    try:
        (old,) = history.alerts(conn, history.AlertFilter(), limit=10)
        assert old.alert.message == "done" and old.deliveries == ()
        history.insert_alert(conn, alert("amr-1", T0), [A])
        assert len(history.alerts(conn, history.AlertFilter(), limit=10)[1].deliveries) == 1
    finally:
        conn.close()
