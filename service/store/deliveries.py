"""The deliveries table, the alert webhooks' outbox: typed reads and writes, its only SQL.

A delivery is written pending in the job that stores its alert, so that an alert kept is
an alert to deliver, whatever happens to the process after; `record_attempt` and the two
give-ups are the only writers of its state.
"""

from __future__ import annotations

import uuid
from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

from service.store.db import Connection, one
from service.store.records import (
    ALERT_COLUMNS,
    DELIVERY_COLUMNS,
    DeliveryRecord,
    DueDelivery,
    StoredAlert,
)
from service.webhooks.state import DeliveryState, check_transition

Conn = Connection


class Target(Protocol):
    """A webhook as the history names it."""

    @property
    def key(self) -> str: ...

    @property
    def host(self) -> str: ...


def insert_pending(conn: Conn, alert_id: int, robot_id: str, targets: Iterable[Target]) -> None:
    """One pending delivery of alert `alert_id` to each webhook, each with its own id."""
    conn.executemany(
        "INSERT INTO deliveries (id, alert_id, webhook, host, robot_id, state) "
        "VALUES (?, ?, ?, ?, ?, ?)",
        [
            (str(uuid.uuid4()), alert_id, t.key, t.host, robot_id, DeliveryState.PENDING.value)
            for t in targets
        ],
    )


_D_COLUMNS = ", ".join(f"d.{c.strip()}" for c in DELIVERY_COLUMNS.split(","))


def heads(conn: Conn, webhook: str) -> list[DueDelivery]:
    """Each robot's next delivery to the webhook (its oldest pending one), the oldest alert
    first. It reads every pending delivery of the webhook: at start and seldom after;
    `next_of` is the cheap read."""
    rows = conn.execute(
        f"SELECT {_D_COLUMNS} FROM (SELECT MIN(alert_id) AS alert_id FROM deliveries "
        "WHERE webhook = ? AND state = ? GROUP BY robot_id) AS h "
        "JOIN deliveries AS d ON d.alert_id = h.alert_id AND d.webhook = ? "
        "ORDER BY d.alert_id",
        (webhook, DeliveryState.PENDING.value, webhook),
    ).fetchall()
    return _with_alerts(conn, [DeliveryRecord.from_row(r) for r in rows])


def next_of(conn: Conn, webhook: str, robots: Iterable[str]) -> dict[str, DueDelivery]:
    """The next delivery to the webhook of each of `robots` that has one pending; a lookup
    in the index per robot, whatever the backlog."""
    found = []
    for robot_id in robots:
        row = conn.execute(
            f"SELECT {DELIVERY_COLUMNS} FROM deliveries "
            "WHERE webhook = ? AND state = ? AND robot_id = ? ORDER BY alert_id LIMIT 1",
            (webhook, DeliveryState.PENDING.value, robot_id),
        ).fetchone()
        if row is not None:
            found.append(DeliveryRecord.from_row(row))
    return {due.delivery.robot_id: due for due in _with_alerts(conn, found)}


@dataclass(frozen=True, slots=True)
class Tidy:
    """What one tidy of a webhook's outbox did and found."""

    given_up: int  # deliveries given up just now: their alert is older than the retention
    robots: frozenset[str]  # the robots of those deliveries (their next one has changed)
    pending: int  # deliveries pending after that


def tidy(conn: Conn, webhook: str, before_iso: str, busy: Collection[str]) -> Tidy:
    """Give up the webhook's pending deliveries of alerts sent before `before_iso` (the
    retention's cutoff), but those in `busy` (an attempt is under way: its answer decides);
    and count those left pending."""
    robots = give_up_expired(conn, webhook, before_iso, busy)
    (pending,) = one(
        conn.execute(
            "SELECT COUNT(*) FROM deliveries WHERE webhook = ? AND state = ?",
            (webhook, DeliveryState.PENDING.value),
        )
    )
    return Tidy(len(robots), frozenset(robots), int(pending))


@dataclass(frozen=True, slots=True)
class Attempt:
    """How one attempt to deliver went."""

    delivery_id: str
    at_iso: str  # when its answer came (or its time ran out)
    error: str | None  # None: the receiver answered 2xx
    expired: bool = False  # its alert is older than the retention: a failure gives it up


RETENTION_REASON = "Not delivered within the history's retention (--history-days)."
UNCONFIGURED_REASON = "Its webhook is no longer configured."


def record_attempt(conn: Conn, attempt: Attempt) -> DeliveryState | None:
    """The delivery's state after the attempt; None if it is gone (the retention deleted
    its alert). An attempt on a delivery that has ended changes nothing."""
    row = conn.execute(
        "SELECT state FROM deliveries WHERE id = ?", (attempt.delivery_id,)
    ).fetchone()
    if row is None:
        return None
    old = DeliveryState(row["state"])
    if old.ended:
        return old
    if attempt.error is None:
        new = DeliveryState.DELIVERED
    else:
        new = DeliveryState.GIVEN_UP if attempt.expired else DeliveryState.PENDING
    check_transition(old, new)
    conn.execute(
        "UPDATE deliveries SET state = ?, attempts = attempts + 1, last_attempt_at = ?, "
        "last_error = COALESCE(?, last_error), delivered_at = ?, given_up_reason = ? "
        "WHERE id = ?",
        (
            new.value,
            attempt.at_iso,
            attempt.error,
            attempt.at_iso if new is DeliveryState.DELIVERED else None,
            RETENTION_REASON if new is DeliveryState.GIVEN_UP else None,
            attempt.delivery_id,
        ),
    )
    return new


def give_up_expired(conn: Conn, webhook: str, before_iso: str, busy: Collection[str]) -> list[str]:
    """Give up the webhook's pending deliveries of alerts sent before `before_iso`, but
    those in `busy`; the robot of each delivery given up."""
    marks = ", ".join("?" * len(busy))
    spared = f"AND d.id NOT IN ({marks})" if busy else ""
    # From the old alerts (by their time's index; the retention job keeps them few) to
    # their deliveries, never through every pending delivery: a CROSS JOIN is SQLite's way
    # to say which table leads.
    rows = conn.execute(
        "UPDATE deliveries SET state = ?, given_up_reason = ? WHERE id IN ("
        "SELECT d.id FROM alerts AS a CROSS JOIN deliveries AS d ON d.alert_id = a.id "
        f"AND d.webhook = ? WHERE a.time < ? AND d.state = ? {spared}) RETURNING robot_id",
        (
            DeliveryState.GIVEN_UP.value,
            RETENTION_REASON,
            webhook,
            before_iso,
            DeliveryState.PENDING.value,
            *busy,
        ),
    ).fetchall()
    return [row["robot_id"] for row in rows]


def give_up_unconfigured(conn: Conn, configured: Collection[str]) -> int:
    """Give up the pending deliveries to webhooks not in `configured` (their keys): no one
    will send them. How many."""
    marks = ", ".join("?" * len(configured))
    others = f"AND webhook NOT IN ({marks})" if configured else ""
    changed: int = conn.execute(
        f"UPDATE deliveries SET state = ?, given_up_reason = ? WHERE state = ? {others}",
        (
            DeliveryState.GIVEN_UP.value,
            UNCONFIGURED_REASON,
            DeliveryState.PENDING.value,
            *configured,
        ),
    ).rowcount
    return changed


def of_alerts(conn: Conn, alert_ids: Sequence[int]) -> dict[int, list[DeliveryRecord]]:
    """The deliveries of each of the alerts, by alert id."""
    out: dict[int, list[DeliveryRecord]] = {}
    if not alert_ids:
        return out
    marks = ", ".join("?" * len(alert_ids))
    for row in conn.execute(
        f"SELECT {DELIVERY_COLUMNS} FROM deliveries WHERE alert_id IN ({marks}) "
        "ORDER BY alert_id, rowid",
        list(alert_ids),
    ).fetchall():
        record = DeliveryRecord.from_row(row)
        out.setdefault(record.alert_id, []).append(record)
    return out


MAX_IDS = 500  # alert ids one query names (SQLite bounds a statement's parameters)


def _with_alerts(conn: Conn, found: Sequence[DeliveryRecord]) -> list[DueDelivery]:
    """The deliveries with their alerts, in the order given (one whose alert is gone is
    left out)."""
    alerts: dict[int, StoredAlert] = {}
    for start in range(0, len(found), MAX_IDS):
        ids = [d.alert_id for d in found[start : start + MAX_IDS]]
        marks = ", ".join("?" * len(ids))
        for row in conn.execute(
            f"SELECT {ALERT_COLUMNS} FROM alerts WHERE id IN ({marks})", ids
        ).fetchall():
            alerts[row["id"]] = StoredAlert.from_row(row)
    return [DueDelivery(d, alerts[d.alert_id]) for d in found if d.alert_id in alerts]
