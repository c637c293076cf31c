"""The side panel's HTML and stylesheet, checked without a browser."""

from __future__ import annotations

from web.panel import _row, _table_html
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
        state.apply({"type": "pose", "robot_id": robot, "mission_id": f"m-{robot}", "t_s": 1.0,
                     "x": 0.0, "y": 0.0, "mode": "waiting", "margin_s": margin})  # fmt: skip
    rows = [_row(state.robots[r], None) for r in state.robot_ids()]
    table = _table_html(rows)
    assert '<tr data-robot="r1" data-late="true">' in table
    assert '<tr data-robot="r2">' in table
    assert "ontime-status-late" in table and "ontime-status-held" in table
    assert "style=" not in table  # the look is in static/dashboard.css
