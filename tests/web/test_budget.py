"""The render thread's budgets: a layer that costs more than its share of the thread's
time is drawn less often (a thousand robots), never the poses."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest

import web.dashboard
from cli.benchmarks.dashboard import SyntheticFleet
from web.dashboard import Dashboard


class _Clock:
    """The render thread's clock, moved by hand: the layers' costs are what they say."""

    def __init__(self) -> None:
        self.t = 1000.0

    def monotonic(self) -> float:
        return self.t

    def thread_time(self) -> float:
        return self.t


@pytest.fixture
def dash() -> Iterator[Dashboard]:
    fleet = SyntheticFleet(4)
    d = Dashboard(fleet.map, host="127.0.0.1", port=0, render_hz=10)
    for m in fleet.start():
        d.publish(m)
    d.start()
    d._stop.set()  # the passes below are driven by hand
    time.sleep(0.3)
    yield d
    d.stop()


def test_a_slow_layer_is_drawn_less_often_and_the_poses_every_pass(
    dash: Dashboard, monkeypatch: pytest.MonkeyPatch
) -> None:
    clock = _Clock()
    monkeypatch.setattr(web.dashboard, "time", clock)
    calls = {"trails": 0, "table": 0, "fleet": 0}
    scene, panel = dash.scene, dash.panel
    draw_trails, draw_table, draw_fleet = (
        scene.trails.draw,
        panel.draw_table,
        scene.draw_fleet,
    )

    def trails(server: Any) -> None:
        calls["trails"] += 1
        draw_trails(server)
        clock.t += 0.05  # [s]: at 1/40 of the time, every 2 s at most

    def table() -> None:
        calls["table"] += 1
        draw_table()
        clock.t += 0.02  # [s]: at 1/40, every 0.8 s at most

    def poses(server: Any) -> None:
        calls["fleet"] += 1
        draw_fleet(server)

    monkeypatch.setattr(scene.trails, "draw", trails)
    monkeypatch.setattr(panel, "draw_table", table)
    monkeypatch.setattr(scene, "draw_fleet", poses)
    dash._next_trails = dash._next_panel = 0.0
    for _ in range(200):  # 20 s of passes at 10 Hz
        dash._render_pass()
        clock.t += 0.1
    assert calls["fleet"] == 200
    assert 9 <= calls["trails"] <= 11  # one every 2 s, not every second (1 Hz)
    assert 22 <= calls["table"] <= 26  # one every 0.8 s, not every 0.5 s (2 Hz)


def test_a_cheap_layer_keeps_its_own_rate(dash: Dashboard, monkeypatch: pytest.MonkeyPatch) -> None:
    clock = _Clock()
    monkeypatch.setattr(web.dashboard, "time", clock)
    calls = {"trails": 0}
    draw_trails = dash.scene.trails.draw

    def trails(server: Any) -> None:
        calls["trails"] += 1
        draw_trails(server)

    monkeypatch.setattr(dash.scene.trails, "draw", trails)
    dash._next_trails = 0.0
    for _ in range(100):  # 10 s
        dash._render_pass()
        clock.t += 0.1
    assert calls["trails"] in (10, 11)  # trail_hz: 1 Hz
