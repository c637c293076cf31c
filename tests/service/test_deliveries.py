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


def scan(conn: sqlite3.Connection, hook: Hook, busy: tuple[str, ...] = ()) -> deliveries.Scan:
    return deliveries.scan(conn, hook.key, iso_from_unix(T0 - 86400), busy)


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
    found = scan(conn, A)
    assert [(h.delivery.robot_id, h.alert.id) for h in found.heads] == [
        ("r1", ids["r1", 0]),
        ("r2", ids["r2", 0]),
    ]
    assert found.pending == 6 and found.given_up == 0
    assert found.heads[0].alert.alert == alert("r1", T0)

    r1 = found.heads[0].delivery
    failed = Attempt(r1.id, iso_from_unix(T0 + 5), "No answer within 10 s.")
    assert deliveries.record_attempt(conn, failed) is DeliveryState.PENDING
    # a failed attempt holds the robot's later alerts back, and not the other robot's
    again = scan(conn, A)
    assert [h.alert.id for h in again.heads] == [ids["r1", 0], ids["r2", 0]]
    assert again.heads[0].delivery.attempts == 1
    assert again.heads[0].delivery.last_error == "No answer within 10 s."

    done = Attempt(r1.id, iso_from_unix(T0 + 9), None)
    assert deliveries.record_attempt(conn, done) is DeliveryState.DELIVERED
    later = scan(conn, A)
    assert [h.alert.id for h in later.heads] == [ids["r2", 0], ids["r1", 1]]
    assert later.pending == 5
    (kept,) = history.alerts(conn, history.AlertFilter(robot_id="r1"), limit=1)[0].deliveries
    assert kept.state is DeliveryState.DELIVERED and kept.attempts == 2
    assert kept.delivered_at == iso_from_unix(T0 + 9)
    assert kept.last_error == "No answer within 10 s."  # what the last failure said


def test_an_ended_delivery_does_not_change(conn: sqlite3.Connection) -> None:
    history.insert_alert(conn, alert("r1", T0), [A])
    (head,) = scan(conn, A).heads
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
    found = scan(conn, A)
    assert found.given_up == 2
    assert [h.alert.id for h in found.heads] == [young]
    assert found.pending == 1
    assert scan(conn, A).given_up == 0  # once

    stored = {s.id: s for s in history.alerts(conn, history.AlertFilter(), limit=10)}
    for alert_id in old:
        (d,) = stored[alert_id].deliveries
        assert d.state is DeliveryState.GIVEN_UP
        assert d.given_up_reason == deliveries.RETENTION_REASON
        assert d.attempts == 0 and d.last_attempt_at is None  # a give-up is no attempt

    # an attempt under way is spared: its answer decides, and a failure then gives it up
    late = history.insert_alert(conn, alert("r3", T0 - 2 * 86400), [A])
    sending = next(
        h.delivery.id
        for h in deliveries.scan(conn, A.key, iso_from_unix(0), ()).heads
        if h.alert.id == late
    )
    assert scan(conn, A, busy=(sending,)).given_up == 0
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


def test_a_history_file_before_webhooks_migrates_and_shows_no_deliveries(
    tmp_path: Path,
) -> None:
    path = tmp_path / "old.db"
    raw = sqlite3.connect(path)
    for script in db.MIGRATIONS[:-1]:
        raw.executescript(script)
    raw.execute(f"PRAGMA user_version = {db.SCHEMA_VERSION - 1}")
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
