"""The side panel's HTML and stylesheet, checked without a browser."""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Mapping
from datetime import UTC, datetime, timedelta
from typing import Any

from tests.web.messages import alert, bare_pose
from web.lateness import LatenessSummary
from web.panel import Panel
from web.panelhtml import alerts_html, fleet_row, on_time_html, table_html
from web.state import FleetState
from web.style import STATUS_RGB, css_rgb, stylesheet


def test_the_stylesheet_ships_with_the_package_and_colours_every_status() -> None:
    css = stylesheet()
    assert "table.ontime-fleet" in css
    for status, rgb in STATUS_RGB.items():
        assert f".ontime-status-{status} {{ background: {css_rgb(rgb)}; }}" in css


def test_a_late_robot_is_marked_in_the_table_and_the_others_are_not() -> None:
    state = FleetState()
    for robot, margin in (("r1", -2.0), ("r2", 3.0)):
        state.apply(bare_pose(robot, f"m-{robot}", 1.0, mode="waiting", margin_s=margin))
    rows = [fleet_row(state.robots[r], None) for r in state.robot_ids()]
    table = table_html(rows)
    assert '<tr data-robot="r1" data-late="true">' in table
    assert '<tr data-robot="r2">' in table
    assert "ontime-status-late" in table and "ontime-status-held" in table
    assert "style=" not in table  # the look is in static/dashboard.css


def test_the_fleet_table_puts_the_least_margin_first_and_its_margin_second() -> None:
    state = FleetState()
    for robot, margin in (("r1", 12.0), ("r2", None), ("r3", -4.0), ("r10", 12.0)):
        state.apply(bare_pose(robot, f"m-{robot}", 1.0, mode="following", margin_s=margin))
    table = table_html([fleet_row(state.robots[r], None) for r in state.robot_ids()])
    order = re.findall(r'<tr data-robot="([^"]+)"', table)
    assert order == ["r3", "r1", "r10", "r2"]
    heads = re.findall(r"<th[^>]*>([^<]+)</th>", table)
    assert heads[:2] == ["Robot", "Margin [s]"]
    first_row = table[table.index('<tr data-robot="r3"') :]
    cells = re.findall(r"<td[^>]*>(.*?)</td>", first_row)
    assert cells[1] == "-4.0"


def test_the_header_shows_the_on_time_share_and_the_mean_lateness() -> None:
    text = on_time_html(LatenessSummary(4, 3, 2.25, "history"))
    assert 'data-on-time-pct="75.0"' in text and 'data-mean-lateness-s="2.25"' in text
    assert "75 % on time" in text and "(3 of 4)" in text and "2.2 s" in text
    assert "no mission completed" in on_time_html(LatenessSummary(0, 0, None, "seen"))


class _History:
    """The service's history as the dashboard reads it: answers like GET /history/lateness."""

    def __init__(self) -> None:
        self.asked: list[datetime] = []
        self.answered = threading.Event()

    def lateness(self, since: datetime) -> Mapping[str, Any]:
        self.asked.append(since)
        self.answered.set()
        return {"since": since.isoformat(), "until": None, "robots": [
            {"robot_id": "a", "missions": 2, "completed": 2, "on_time": 1, "late": 1,
             "mean_lateness_s": 4.0, "delay_by_cause_s": {}}]}  # fmt: skip


def test_the_header_reads_the_services_history_when_it_has_one() -> None:
    history = _History()
    panel = Panel(FleetState(), None, False, history)
    now = datetime(2026, 3, 1, 12, 0, tzinfo=UTC)
    panel._lateness_summary(now)  # starts the read, on a thread of its own
    assert history.answered.wait(10.0)
    deadline = time.monotonic() + 10.0
    while panel._lateness_summary(now) is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert panel._lateness_summary(now) == LatenessSummary(2, 1, 4.0, "history")
    assert history.asked == [now - timedelta(hours=24)]  # not again within the period


def test_actions_that_also_read_the_history_serve_as_it() -> None:
    class Both(_History):
        def identify(self, handshake: Mapping[str, str]) -> object:
            return None

    both = Both()
    assert Panel(FleetState(), both, False).history is both  # type: ignore[arg-type]
    assert Panel(FleetState(), None, False).history is None


def test_a_stuck_robot_is_a_red_alert_naming_whom_it_waits_for() -> None:
    base = {
        "mission_id": "m-1",
        "t_s": None,
        "margin_s": None,
        "predicted_lateness_s": None,
        "time": "2025-01-02T03:06:14.900Z",
        "message": "Robot amr-2 has stood still.",
    }
    html = alerts_html([alert("robot_stuck", "amr-2", **base, waiting_for="amr-4")])
    assert '<li class="ontime-alert-bad"><b>amr-2: stuck, waiting for amr-4</b>' in html
    assert "Robot amr-2 has stood still." in html and "03:06:14" in html
    alone = alerts_html([alert("robot_stuck", "amr-2", **base)])
    assert "<b>amr-2: stuck</b>" in alone


def test_a_large_fleet_shows_the_least_margins_and_says_how_many_are_not_shown() -> None:
    state = FleetState()
    margins = {f"r{i}": float((i * 37) % 200 - 20) for i in range(300)}
    margins["r7"] = None  # type: ignore[assignment]
    for robot, margin in margins.items():
        state.apply(bare_pose(robot, f"m-{robot}", 1.0, mode="following", margin_s=margin))
    table = table_html([fleet_row(state.robots[r], None) for r in state.robot_ids()], rows_max=50)
    shown = re.findall(r'<tr data-robot="([^"]+)"', table)
    least = sorted((m, r) for r, m in margins.items() if m is not None)[:50]
    assert len(shown) == 50 and set(shown) == {r for _, r in least}
    assert [margins[r] for r in shown] == sorted(margins[r] for r in shown)
    assert 'data-shown="50" data-robots="300"' in table and "50 of 300 robots" in table
    small = table_html([fleet_row(state.robots[r], None) for r in ("r1", "r2")])
    assert "ontime-table-more" not in small
