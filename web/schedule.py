"""The schedule view: per robot its running and queued missions on a wall-clock axis (SVG).

A bar runs from a mission's predicted start to its predicted end, beside a tick at its
deadline, and takes the colour of its margin. The times come from the mission's own fields
(`predicted_start_at`, `predicted_end_at`, `deadline_at`, `due_at`, `margin_s`); a field the
service did not send is estimated here from what it did send, and the bar says so (dashed).
Nothing here imports viser: the panel puts the SVG into an HTML element.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any, Literal

from service.schemas import MissionPublic
from web.state import natural_key, parse_time
from web.style import STATUS_RGB, css_rgb
from web.track import Status, finite

WARN_MARGIN_S = 10.0  # [s] sim: a margin below this is shown as at risk
MAX_AHEAD = timedelta(hours=2)  # the axis ends at most this far after now
MIN_SPAN = timedelta(minutes=1)  # the axis spans at least this
ROWS_MAX = 40  # robots shown; the least margins first

MarginClass = Literal["late", "risk", "ok", "unknown"]
MARGIN_STATUS: dict[MarginClass, Status] = {
    "late": "late",
    "risk": "held",
    "ok": "on_plan",
    "unknown": "idle",
}
MARGIN_LABEL: dict[MarginClass, str] = {
    "late": "predicted late",
    "risk": f"margin < {WARN_MARGIN_S:.0f} s",
    "ok": "on time",
    "unknown": "no prediction",
}


def wall_per_sim(mission: MissionPublic) -> float:
    """Wall seconds per sim second of a mission (1 / the service's --speed), from its legs'
    planned times in both clocks; 1.0 when they do not tell."""
    for leg in mission.legs:
        t0, t1 = parse_time(leg.planned_start_at), parse_time(leg.planned_end_at)
        s0, s1 = finite(leg.planned_start_s), finite(leg.planned_end_s)
        if t0 and t1 and s0 is not None and s1 is not None and s1 - s0 > 1e-6:
            ratio = (t1 - t0).total_seconds() / (s1 - s0)
            if ratio > 0:
                return ratio
    return 1.0


def margin_class(margin_s: float | None) -> MarginClass:
    if margin_s is None:
        return "unknown"
    if margin_s < 0:
        return "late"
    return "risk" if margin_s < WARN_MARGIN_S else "ok"


@dataclass(frozen=True, slots=True)
class Bar:
    """One mission on the schedule; times are wall clock, UTC."""

    mission_id: str
    status: str  # running or queued
    start: datetime  # predicted start (the actual one once running)
    end: datetime  # predicted end
    deadline: datetime | None
    margin_s: float | None  # [s] sim: deadline - predicted end at the max limits
    estimated: bool  # True when start or end was estimated here, not given by the service
    predicted_lateness_s: float | None = None  # [s] sim, as the service predicts it

    @property
    def margin_class(self) -> MarginClass:
        return margin_class(self.margin_s)


@dataclass(frozen=True, slots=True)
class RobotRow:
    """One robot's line of the schedule: its running mission, then its queue."""

    robot_id: str
    bars: tuple[Bar, ...]

    @property
    def least_margin_s(self) -> float | None:
        margins = [b.margin_s for b in self.bars if b.margin_s is not None]
        return min(margins) if margins else None


def _duration_s(mission: MissionPublic) -> float:
    """[s] sim: the planned duration of a mission (its legs' durations)."""
    total = sum(finite(wp["duration_s"]) or 0.0 for wp in mission.waypoints)
    return total if total > 0 else (finite(mission.deadline_s) or 0.0)


def _queue_key(mission: MissionPublic) -> tuple[int, str, str]:
    running = mission.status == "running"
    when = mission.predicted_start_at or mission.start_at or ""
    return (0 if running else 1, when, mission.created_at)


def robot_row(
    robot_id: str,
    missions: Iterable[MissionPublic],
    now: datetime,
    live_margin_s: float | None = None,
) -> RobotRow:
    """The schedule of one robot from its live missions (running and queued, any order).

    `live_margin_s` is the margin of the robot's latest pose, fresher than the running
    mission's own. A queued mission without a predicted start starts when the bar before
    it ends (or now, or its `start_at`, whichever is later); without a predicted end, it ends
    its planned duration later; a running one without a predicted end ends at its deadline
    less its margin, the margin being the time it can still lose at the max limits."""
    bars: list[Bar] = []
    previous_end = now
    for m in sorted(missions, key=_queue_key):
        status = m.status
        scale = wall_per_sim(m)
        deadline = parse_time(m.deadline_at) or parse_time(m.due_at)
        margin = finite(m.margin_s)
        if status == "running" and live_margin_s is not None:
            margin = live_margin_s
        estimated = False
        start = parse_time(m.predicted_start_at)
        if status == "running":
            start = parse_time(m.started_at) or start
        if start is None:
            estimated = True
            start = max(previous_end, parse_time(m.start_at) or previous_end)
        end = parse_time(m.predicted_end_at)
        if end is None:
            estimated = True
            if status == "running" and deadline is not None and margin is not None:
                end = deadline - timedelta(seconds=margin * scale)
            else:
                end = start + timedelta(seconds=_duration_s(m) * scale)
            end = max(end, start, now if status == "running" else start)
        if status != "running" and margin is None and deadline is not None:
            # Its margin, as the service defines it, from the times it gave or we estimated.
            margin = (deadline - end).total_seconds() / scale
        lateness = finite(m.predicted_lateness_s)
        bars.append(Bar(m.id, status, start, end, deadline, margin, estimated, lateness))
        previous_end = max(previous_end, end)
    return RobotRow(robot_id, tuple(bars))


def schedule_rows(
    live: Mapping[str, Sequence[MissionPublic]],
    now: datetime,
    live_margins: Mapping[str, float | None] | None = None,
    rows_max: int = ROWS_MAX,
) -> list[RobotRow]:
    """Every robot with a live mission, the least margin first (no margin last, then by id)."""
    margins = live_margins or {}
    rows = [robot_row(r, ms, now, margins.get(r)) for r, ms in live.items() if ms]

    def key(row: RobotRow) -> tuple[int, float, tuple[Any, ...]]:
        least = row.least_margin_s
        return (least is None, least if least is not None else 0.0, natural_key(row.robot_id))

    return sorted(rows, key=key)[:rows_max]


# -- drawing -----------------------------------------------------------------------------

WIDTH = 400  # SVG user units; the SVG scales to the panel's width
GUTTER = 86  # left, for the robot ids
AXIS_H = 18
ROW_H = 22
BAR_H = 14


def _nice_step(span_s: float) -> float:
    """A tick step [s] that puts about 4 ticks over `span_s`."""
    for step in (10, 15, 30, 60, 120, 300, 600, 900, 1800, 3600, 7200):
        if span_s / step <= 5:
            return float(step)
    return 14400.0


def window(rows: Sequence[RobotRow], now: datetime) -> tuple[datetime, datetime]:
    """The axis [t0, t1]: from the earliest bar start (at most a quarter of the span before
    now) to the latest end or deadline, at most MAX_AHEAD after now."""
    ends = [now + MIN_SPAN]
    starts = [now]
    for row in rows:
        for b in row.bars:
            starts.append(b.start)
            ends.append(b.end)
            if b.deadline is not None:
                ends.append(b.deadline)
    t1 = min(max(ends), now + MAX_AHEAD)
    t1 = t1 + (t1 - now) * 0.04  # room for the last deadline tick
    t0 = max(min(starts), now - (t1 - now) / 3)
    return t0, t1


def schedule_svg(rows: Sequence[RobotRow], now: datetime) -> str:
    """The schedule as an inline SVG (HTML), or a line saying there is none."""
    if not rows:
        return '<div class="ontime-muted">No running or queued missions.</div>'
    t0, t1 = window(rows, now)
    span_s = max(1.0, (t1 - t0).total_seconds())
    plot_w = WIDTH - GUTTER - 4

    def x_of(t: datetime) -> float:
        frac = (t - t0).total_seconds() / span_s
        return GUTTER + plot_w * min(1.0, max(0.0, frac))

    height = AXIS_H + ROW_H * len(rows) + 4
    parts = [
        f'<svg class="ontime-schedule" viewBox="0 0 {WIDTH} {height}" '
        f'width="100%" role="img" aria-label="Schedule: each robot\'s missions against '
        f'their deadlines" xmlns="http://www.w3.org/2000/svg">'
    ]
    # time axis: ticks on round wall-clock times
    step = _nice_step(span_s)
    first = math.ceil(t0.timestamp() / step) * step
    fmt = "%H:%M" if step >= 60 else "%H:%M:%S"
    tick = first
    while tick <= t1.timestamp():
        t = datetime.fromtimestamp(tick, UTC)
        x = x_of(t)
        parts.append(
            f'<line class="ontime-grid" x1="{x:.1f}" y1="{AXIS_H - 3}" x2="{x:.1f}" '
            f'y2="{height - 2}"/>'
            f'<text class="ontime-tick" x="{x:.1f}" y="{AXIS_H - 6}" '
            f'text-anchor="middle">{t.strftime(fmt)}</text>'
        )
        tick += step
    for i, row in enumerate(rows):
        y = AXIS_H + i * ROW_H
        name = row.robot_id if len(row.robot_id) <= 13 else row.robot_id[:12] + "…"
        parts.append(
            f'<g class="ontime-schedule-row" data-robot="{html.escape(row.robot_id)}">'
            f'<text class="ontime-robot" x="2" y="{y + ROW_H / 2 + 4:.1f}">'
            f"{html.escape(name)}<title>{html.escape(row.robot_id)}</title></text>"
        )
        for bar in row.bars:
            parts.append(_bar_svg(bar, x_of, y + (ROW_H - BAR_H) / 2))
        parts.append("</g>")
    x_now = x_of(now)
    parts.append(
        f'<line class="ontime-now" x1="{x_now:.1f}" y1="{AXIS_H - 2}" x2="{x_now:.1f}" '
        f'y2="{height - 2}"/></svg>'
    )
    legend = " ".join(
        f'<span class="ontime-legend-item"><span class="ontime-swatch ontime-status-'
        f'{MARGIN_STATUS[c]}"></span>{MARGIN_LABEL[c]}</span>'
        for c in ("late", "risk", "ok")
    )
    return (
        f'<div class="ontime-schedule-wrap">{"".join(parts)}'
        f'<div class="ontime-legend">{legend} <span class="ontime-legend-item">'
        '<span class="ontime-deadline-key"></span>deadline</span></div></div>'
    )


def _bar_svg(bar: Bar, x_of: Callable[[datetime], float], y: float) -> str:
    x0, x1 = x_of(bar.start), x_of(bar.end)
    w = max(2.0, x1 - x0)
    cls = bar.margin_class
    fill = css_rgb(STATUS_RGB[MARGIN_STATUS[cls]])
    margin = "–" if bar.margin_s is None else f"{bar.margin_s:+.1f} s"
    deadline = bar.deadline.strftime("%H:%M:%S") if bar.deadline else "none"
    title = (
        f"{bar.mission_id} ({bar.status}): {bar.start:%H:%M:%S} → {bar.end:%H:%M:%S}"
        f"{' (estimated)' if bar.estimated else ''}, deadline {deadline}, margin {margin}"
        + (
            f", predicted {bar.predicted_lateness_s:.1f} s late"
            if bar.predicted_lateness_s is not None and bar.predicted_lateness_s > 0
            else ""
        )
    )
    dashed = ' stroke-dasharray="3 2"' if bar.estimated else ""
    out = (
        f'<rect class="ontime-bar" data-mission="{html.escape(bar.mission_id)}" '
        f'data-status="{html.escape(bar.status)}" data-margin="{cls}" '
        f'x="{x0:.1f}" y="{y:.1f}" width="{w:.1f}" height="{BAR_H}" rx="2" '
        f'fill="{fill}"{dashed}><title>{html.escape(title)}</title></rect>'
    )
    if w > 46:
        text = bar.mission_id if len(bar.mission_id) * 5.2 < w - 4 else margin
        out += (
            f'<text class="ontime-bar-text" x="{x0 + 3:.1f}" y="{y + BAR_H - 4:.1f}">'
            f"{html.escape(text)}</text>"
        )
    if bar.deadline is not None:
        xd = x_of(bar.deadline)
        out += (
            f'<path class="ontime-deadline" d="M{xd:.1f} {y - 3:.1f} V{y + BAR_H + 3:.1f}" />'
            f'<path class="ontime-deadline-head" d="M{xd - 3:.1f} {y - 4:.1f} '
            f'H{xd + 3:.1f} L{xd:.1f} {y:.1f} Z" />'
        )
    return out
