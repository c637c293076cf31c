"""The side panel's HTML, built from the state without viser: the fleet table, the
header's on-time line, the alert log and its notifications' words."""

from __future__ import annotations

import heapq
import html
import math
from dataclasses import dataclass
from typing import Any, Literal

from service.messages import AlertMsg
from service.schemas import MissionPublic
from web.lateness import LatenessSummary
from web.state import natural_key
from web.track import RobotTrack, Status, robot_status

NotificationColor = Literal["red", "green", "blue", "gray"]
ALERT_COLOR: dict[str, NotificationColor] = {
    "margin_negative": "red",
    "mission_late": "red",
    "worker_failed": "red",
    "robot_stuck": "red",
    "margin_recovered": "green",
    "mission_completed": "blue",
}


@dataclass(frozen=True, slots=True)
class FleetRow:
    """One line of the fleet table, as text (and its margin, to sort by)."""

    robot: str
    mission: str
    leg: str
    mode: str
    lateness: str  # [s]
    margin: str  # [s]
    status: Status
    margin_s: float | None = None

    @property
    def late(self) -> bool:
        return self.status == "late"


def count_text(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def muted(text: str) -> str:
    return f'<div class="ontime-muted">{html.escape(text)}</div>'


def fmt_s(value: float | None, fmt: str = "{:.1f}") -> str:
    return "–" if value is None or not math.isfinite(value) else fmt.format(value)


def fleet_row(r: RobotTrack, mission: MissionPublic | None) -> FleetRow:
    n_legs = len(mission.waypoints) if mission else 0
    leg = "–" if r.leg is None else (f"{r.leg}/{n_legs}" if n_legs else str(r.leg))
    return FleetRow(
        robot=r.robot_id,
        mission=r.mission_id or "–",
        leg=leg,
        mode=r.mode if r.has_pose else "–",
        lateness=fmt_s(r.lateness_s),
        margin=fmt_s(r.margin_s),
        status=robot_status(r.mode, r.margin_s),
        margin_s=r.margin_s if r.margin_s is not None and math.isfinite(r.margin_s) else None,
    )


def by_margin(row: FleetRow) -> tuple[bool, float, tuple[Any, ...]]:
    """The least margin first; robots without one last; ties by robot id."""
    return (row.margin_s is None, row.margin_s or 0.0, natural_key(row.robot))


def on_time_html(summary: LatenessSummary) -> str:
    """The header's second line: on-time share and mean lateness over the last 24 h."""
    pct = summary.on_time_pct
    where = "history" if summary.source == "history" else "missions seen since start"
    if pct is None or summary.mean_lateness_s is None:
        body = "no mission completed"
        attrs = ""
    else:
        cls = ' class="ontime-late"' if summary.on_time < summary.completed else ""
        body = (
            f"<b{cls}>{pct:.0f} % on time</b> ({summary.on_time} of {summary.completed}) · "
            f"mean lateness <b>{summary.mean_lateness_s:.1f} s</b>"
        )
        attrs = (
            f' data-on-time-pct="{pct:.1f}" data-mean-lateness-s="{summary.mean_lateness_s:.2f}"'
        )
    return (
        f'<div class="ontime-header ontime-history"{attrs} title="over the missions completed'
        f' in the last 24 h ({where})">last 24 h: {body}</div>'
    )


# (title, right-aligned); the margin right after the robot, so that it always shows
COLUMNS = (
    ("Robot", False), ("Margin [s]", True), ("Late [s]", True), ("Mode", False),
    ("Leg", True), ("Mission", False),
)  # fmt: skip


TABLE_ROWS_MAX = 50  # robots in the fleet table: the least margins (every late robot first)


def table_html(rows: list[FleetRow], rows_max: int = TABLE_ROWS_MAX) -> str:
    """The fleet table, the least margin first: the `rows_max` robots that most need a
    look, and under them how many are not shown (a browser gets tens of rows, not a
    thousand, at every panel pass)."""
    if not rows:
        return muted("No robots reported yet.")
    total = len(rows)
    rows = heapq.nsmallest(rows_max, rows, key=by_margin)
    head = "".join(
        f'<th class="ontime-num">{h}</th>' if num else f"<th>{h}</th>" for h, num in COLUMNS
    )
    body = []
    for row in rows:
        dot = f'<span class="ontime-dot ontime-status-{row.status}"></span>'
        cells = (
            f'<td class="ontime-robot" title="{html.escape(row.robot)}">{dot}'
            f"{html.escape(row.robot)}</td>"
            f'<td class="ontime-num ontime-margin">{row.margin}</td>'
            f'<td class="ontime-num">{row.lateness}</td>'
            f"<td>{html.escape(row.mode)}</td>"
            f'<td class="ontime-num">{row.leg}</td>'
            f'<td class="ontime-mission" title="{html.escape(row.mission)}">'
            f"{html.escape(row.mission)}</td>"
        )
        late_attr = ' data-late="true"' if row.late else ""
        body.append(f'<tr data-robot="{html.escape(row.robot)}"{late_attr}>{cells}</tr>')
    more = ""
    if total > len(rows):
        more = (
            f'<div class="ontime-muted ontime-table-more" data-shown="{len(rows)}" '
            f'data-robots="{total}">{len(rows)} of {total} robots, the least margins first; '
            "choose any robot below to follow it (GET /robots lists them all)</div>"
        )
    return (
        '<div class="ontime-table-wrap"><table class="ontime-fleet">'
        f"<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table></div>" + more
    )


def alert_text(alert: AlertMsg) -> tuple[str, str]:
    kind = alert.type
    robot = alert.robot_id or "?"
    margin = alert.margin_s
    waits = alert.waiting_for
    stuck = f"{robot}: stuck" + (f", waiting for {waits}" if waits else "")
    titles = {
        "margin_negative": f"{robot}: predicted late",
        "mission_late": f"{robot}: mission late",
        "margin_recovered": f"{robot}: back within its margin",
        "mission_completed": f"{robot}: mission completed",
        "worker_failed": f"{robot}: worker failed",
        "robot_stuck": stuck,
    }
    title = titles.get(kind, f"{robot}: {kind}")
    body = alert.message
    if not body and margin is not None and math.isfinite(margin):
        body = f"margin {margin:.1f} s"
    return title, body


def alerts_html(alerts: list[AlertMsg]) -> str:
    if not alerts:
        return muted("No alerts yet.")
    items = []
    for alert in reversed(alerts):
        title, body = alert_text(alert)
        bad = ALERT_COLOR.get(alert.type) == "red"
        cls = ' class="ontime-alert-bad"' if bad else ""
        when = alert.time[11:19]
        items.append(
            f"<li{cls}><b>{html.escape(title)}</b> "
            f'{html.escape(body)} <span class="ontime-when">{html.escape(when)}</span></li>'
        )
    return f'<ul class="ontime-alerts">{"".join(items)}</ul>'
