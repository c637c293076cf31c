"""The schedule view: bars from the missions' predicted times, coloured by margin, as SVG."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from datetime import UTC, datetime, timedelta
from typing import Any

from cli.benchmarks.dashboard import mission_public
from service.schemas import MissionPublic
from web import schedule
from web.schedule import Bar, robot_row, schedule_rows, schedule_svg, wall_per_sim
from web.state import parse_time
from web.style import STATUS_RGB, css_rgb

NOW = datetime(2026, 3, 1, 10, 0, 0, tzinfo=UTC)


def iso(t: datetime) -> str:
    return t.isoformat().replace("+00:00", "Z")


def at(seconds: float) -> datetime:
    return NOW + timedelta(seconds=seconds)


def mission(mid: str, status: str, **kw: Any) -> MissionPublic:
    fields: dict[str, Any] = {
        "id": mid, "robot_id": "r1", "status": status, "created_at": iso(at(-100)),
        "start": {"x": 0.0, "y": 0.0, "theta": 0.0},
        "waypoints": [{"x": 5.0, "y": 0.0, "theta": 0.0, "duration_s": 60.0},
                      {"x": 5.0, "y": 5.0, "theta": 0.0, "duration_s": 40.0}],
        "deadline_s": 100.0,
    }  # fmt: skip
    return mission_public(**(fields | kw))


def legs_at_speed(speed: float) -> list[dict[str, Any]]:
    """A leg planned over 0..60 s sim, whose wall times are `speed` times shorter."""
    return [
        {"index": 1, "start": {"x": 0.0, "y": 0.0, "theta": 0.0},
         "end": {"x": 5.0, "y": 0.0, "theta": 0.0}, "duration_s": 60.0, "distance_m": 5.0,
         "t_min_s": 10.0, "t_min_max_s": 8.0,
         "planned_start_s": 0.0, "planned_end_s": 60.0, "planned_start_at": iso(at(0)),
         "planned_end_at": iso(at(60.0 / speed))}
    ]  # fmt: skip


def test_the_services_predictions_are_drawn_as_given() -> None:
    running = mission(
        "A", "running", started_at=iso(at(-30)), deadline_at=iso(at(70)),
        predicted_start_at=iso(at(-30)), predicted_end_at=iso(at(89)), margin_s=-19.0,
    )  # fmt: skip
    queued = mission(
        "B", "queued", due_at=iso(at(150)), deadline_at=iso(at(150)),
        predicted_start_at=iso(at(89)), predicted_end_at=iso(at(189)), margin_s=-39.0,
        predicted_lateness_s=39.0,
    )  # fmt: skip
    row = robot_row("r1", [queued, running], NOW)
    assert [b.mission_id for b in row.bars] == ["A", "B"]  # the running one first
    a, b = row.bars
    assert (a.start, a.end, a.deadline, a.margin_s) == (at(-30), at(89), at(70), -19.0)
    assert (b.start, b.end, b.deadline, b.margin_s) == (at(89), at(189), at(150), -39.0)
    assert not a.estimated and not b.estimated
    assert a.margin_class == b.margin_class == "late"
    assert row.least_margin_s == -39.0
    assert b.predicted_lateness_s == 39.0
    assert "predicted 39.0 s late" in schedule_svg([row], NOW)


def test_the_live_margin_of_the_running_mission_wins_over_its_dict() -> None:
    running = mission("A", "running", started_at=iso(at(-10)), deadline_at=iso(at(90)),
                      predicted_end_at=iso(at(80)), margin_s=10.0)  # fmt: skip
    (bar,) = robot_row("r1", [running], NOW, live_margin_s=3.5).bars
    assert bar.margin_s == 3.5 and bar.margin_class == "risk"


def test_missing_predictions_are_estimated_from_what_the_mission_says() -> None:
    """Today's missions: the running one ends at its deadline less its margin (sim seconds
    turned to wall seconds at the service's speed); a queued one starts when the one before
    ends and lasts its planned duration; its margin is then deadline - end."""
    speed = 5.0
    running = mission(
        "A", "running", started_at=iso(at(-10)), deadline_at=iso(at(26)), margin_s=20.0,
        legs=legs_at_speed(speed),
    )  # fmt: skip
    queued = mission("B", "queued", deadline_at=iso(at(60)), legs=legs_at_speed(speed))
    assert wall_per_sim(running) == 1 / speed
    a, b = robot_row("r1", [running, queued], NOW).bars
    assert a.estimated and b.estimated
    assert a.end == at(26 - 20 / speed)
    assert b.start == a.end
    assert b.end == b.start + timedelta(seconds=100 / speed)
    assert b.margin_s is not None
    assert abs(b.margin_s - (60 - (22 + 20)) * speed) < 1e-9  # (deadline - end) in sim s
    assert b.margin_class == "ok"


def test_a_queued_mission_with_a_later_start_at_waits_for_it() -> None:
    queued = mission("B", "queued", start_at=iso(at(600)))
    (bar,) = robot_row("r1", [queued], NOW).bars
    assert bar.start == at(600) and bar.end == at(700)
    assert bar.deadline is None and bar.margin_class == "unknown"


def test_rows_come_least_margin_first_and_robots_without_one_last() -> None:
    live = {
        "r10": [mission("C", "running", margin_s=5.0, started_at=iso(at(-1)))],
        "r2": [mission("D", "running", margin_s=50.0, started_at=iso(at(-1)))],
        "r1": [mission("E", "queued")],
        "r3": [mission("F", "running", margin_s=-2.0, started_at=iso(at(-1)))],
        "r4": [],
    }
    rows = schedule_rows(live, NOW)
    assert [r.robot_id for r in rows] == ["r3", "r10", "r2", "r1"]


def _svg(html: str) -> ET.Element:
    start, end = html.index("<svg"), html.index("</svg>") + len("</svg>")
    return ET.fromstring(html[start:end])


def test_the_svg_is_well_formed_and_shows_every_bar_and_deadline_in_place() -> None:
    running = mission("A", "running", started_at=iso(at(-30)), deadline_at=iso(at(70)),
                      predicted_end_at=iso(at(89)), margin_s=-19.0)  # fmt: skip
    queued = mission("B", "queued", deadline_at=iso(at(400)), predicted_start_at=iso(at(89)),
                     predicted_end_at=iso(at(189)), margin_s=211.0)  # fmt: skip
    other = mission("C", "running", robot_id="r2", started_at=iso(at(-5)),
                    deadline_at=iso(at(300)), predicted_end_at=iso(at(295)),
                    margin_s=5.0)  # fmt: skip
    rows = schedule_rows({"r1": [running, queued], "r2": [other]}, NOW)
    svg = _svg(schedule_svg(rows, NOW))
    ns = {"s": "http://www.w3.org/2000/svg"}
    groups = svg.findall("s:g", ns)
    assert [g.get("data-robot") for g in groups] == ["r1", "r2"]
    rects = {r.get("data-mission"): r for r in svg.iterfind(".//s:rect", ns)}
    assert set(rects) == {"A", "B", "C"}
    assert rects["A"].get("data-margin") == "late"
    assert rects["A"].get("fill") == css_rgb(STATUS_RGB["late"])
    assert rects["B"].get("data-margin") == "ok"
    assert rects["C"].get("data-margin") == "risk"
    x = {k: float(r.get("x", "nan")) for k, r in rects.items()}
    right = {k: x[k] + float(r.get("width", "nan")) for k, r in rects.items()}
    assert x["A"] < right["A"] <= x["B"] + 0.1 < right["B"]
    # A's deadline tick lies inside A's bar: A ends after its deadline
    ticks = [p.get("d", "") for p in groups[0].iterfind("s:path", ns)]
    tick_x = sorted(float(d.split()[0][1:]) for d in ticks if d.startswith("M") and " V" in d)
    assert x["A"] < tick_x[0] < right["A"]
    assert tick_x[1] > right["B"]  # B's deadline is after its end


def test_the_axis_spans_the_queue_but_not_past_two_hours_ahead() -> None:
    far = mission("Z", "queued", predicted_start_at=iso(at(10)),
                  predicted_end_at=iso(at(6 * 3600)), margin_s=1.0)  # fmt: skip
    t0, t1 = schedule.window(schedule_rows({"r1": [far]}, NOW), NOW)
    assert t0 <= NOW < t1 <= NOW + schedule.MAX_AHEAD * 1.05


def test_no_live_mission_says_so() -> None:
    assert "No running or queued missions" in schedule_svg([], NOW)


def test_times_parse_with_z_offsets_or_none() -> None:
    assert parse_time("2026-03-01T10:00:00Z") == NOW
    assert parse_time("2026-03-01T11:00:00+01:00") == NOW
    assert parse_time("2026-03-01T10:00:00") == NOW  # no zone: UTC, as the API reads it
    assert parse_time("soon") is None and parse_time(None) is None


def test_a_bar_never_has_a_negative_width() -> None:
    bar = Bar("A", "running", at(10), at(5), None, None, True)
    html = schedule._bar_svg(bar, lambda t: (t - NOW).total_seconds(), 0.0)
    assert 'width="2.0"' in html
