"""The deliveries table, the alert webhooks' outbox: typed reads and writes, its only SQL.

A delivery is written pending in the job that stores its alert, so that an alert kept is
an alert to deliver, whatever happens to the process after; `record_attempt` and the two
give-ups are the only writers of its state.
"""

from __future__ import annotations

import sqlite3
import uuid
from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

from service.store.records import (
    ALERT_COLUMNS,
    DELIVERY_COLUMNS,
    DeliveryRecord,
    DueDelivery,
    StoredAlert,
)
from service.webhooks.state import DeliveryState, check_transition

Conn = sqlite3.Connection

MAX_HEADS = 2000  # robots whose next delivery one scan reads (the oldest first)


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


@dataclass(frozen=True, slots=True)
class Scan:
    """One look at a webhook's outbox."""

    heads: list[DueDelivery]  # each robot's oldest pending delivery, the oldest alert first
    pending: int  # deliveries pending, heads included
    given_up: int  # deliveries this scan gave up: their alert is older than the retention


def scan(conn: Conn, webhook: str, before_iso: str, busy: Collection[str]) -> Scan:
    """Give up the webhook's pending deliveries of alerts sent before `before_iso` (the
    retention's cutoff), but those in `busy` (an attempt is under way: its answer decides);
    then each robot's next delivery and the number pending."""
    given_up = give_up_expired(conn, webhook, before_iso, busy)
    heads = [
        DeliveryRecord.from_row(row)
        for row in conn.execute(
            f"SELECT {', '.join('d.' + c.strip() for c in DELIVERY_COLUMNS.split(','))} "
            "FROM (SELECT MIN(alert_id) AS alert_id FROM deliveries "
            "WHERE webhook = ? AND state = ? GROUP BY robot_id) AS h "
            "JOIN deliveries AS d ON d.alert_id = h.alert_id AND d.webhook = ? "
            "ORDER BY d.alert_id LIMIT ?",
            (webhook, DeliveryState.PENDING.value, webhook, MAX_HEADS),
        ).fetchall()
    ]
    alerts = _alerts(conn, [d.alert_id for d in heads])
    due = [DueDelivery(d, alerts[d.alert_id]) for d in heads if d.alert_id in alerts]
    (pending,) = conn.execute(
        "SELECT COUNT(*) FROM deliveries WHERE webhook = ? AND state = ?",
        (webhook, DeliveryState.PENDING.value),
    ).fetchone()
    return Scan(due, int(pending), given_up)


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


def give_up_expired(conn: Conn, webhook: str, before_iso: str, busy: Collection[str]) -> int:
    """Give up the webhook's pending deliveries of alerts sent before `before_iso`, but
    those in `busy`; how many."""
    marks = ", ".join("?" * len(busy))
    spared = f"AND id NOT IN ({marks})" if busy else ""
    return conn.execute(
        "UPDATE deliveries SET state = ?, given_up_reason = ? WHERE webhook = ? AND state = ? "
        f"AND alert_id IN (SELECT id FROM alerts WHERE time < ?) {spared}",
        (
            DeliveryState.GIVEN_UP.value,
            RETENTION_REASON,
            webhook,
            DeliveryState.PENDING.value,
            before_iso,
            *busy,
        ),
    ).rowcount


def give_up_unconfigured(conn: Conn, configured: Collection[str]) -> int:
    """Give up the pending deliveries to webhooks not in `configured` (their keys): no one
    will send them. How many."""
    marks = ", ".join("?" * len(configured))
    others = f"AND webhook NOT IN ({marks})" if configured else ""
    return conn.execute(
        f"UPDATE deliveries SET state = ?, given_up_reason = ? WHERE state = ? {others}",
        (
            DeliveryState.GIVEN_UP.value,
            UNCONFIGURED_REASON,
            DeliveryState.PENDING.value,
            *configured,
        ),
    ).rowcount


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


def _alerts(conn: Conn, ids: Sequence[int]) -> dict[int, StoredAlert]:
    if not ids:
        return {}
    marks = ", ".join("?" * len(ids))
    rows = conn.execute(
        f"SELECT {ALERT_COLUMNS} FROM alerts WHERE id IN ({marks})", list(ids)
    ).fetchall()
    return {row["id"]: StoredAlert.from_row(row) for row in rows}
