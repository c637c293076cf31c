"""The dashboard in a real headless chromium, fed with stream messages by the test itself.

The messages come from `SyntheticFleet` (scripted robots with the shapes of docs/streams.md);
the test advances its clock directly and then waits only for the browser to show the result.
The same checks against a real `ontime serve --demo` are in test_serve_browser.py.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import pytest
from PIL import Image

from web.bench import SyntheticFleet
from web.dashboard import Dashboard

pytestmark = pytest.mark.browser

N_ROBOTS = 6
LOAD_TIMEOUT_MS = 60_000  # software WebGL is slow to start
UI_TIMEOUT_MS = 20_000


@dataclass
class RecordingActions:
    """Operator actions as the service would receive them."""

    calls: list[tuple[Any, ...]] = field(default_factory=list)

    def remove_obstacle(self, obstacle_id: str) -> None:
        self.calls.append(("remove_obstacle", obstacle_id))

    def drop_obstacle(self, robot_id: str, ahead_m: float) -> None:
        self.calls.append(("drop_obstacle", robot_id, ahead_m))


@dataclass
class Session:
    dash: Dashboard
    fleet: SyntheticFleet
    actions: RecordingActions
    page: Any
    console_errors: list[str]
    requests: list[str]
    t_s: float = 0.0

    def advance(self, seconds: float, dt_s: float = 0.1) -> None:
        """Step the scripted fleet by `seconds` of mission time and publish what it says."""
        for _ in range(round(seconds / dt_s)):
            for msg in self.fleet.tick(dt_s):
                self.dash.publish(msg)
            self.t_s += dt_s


@pytest.fixture(scope="module")
def session(browser: Any) -> Iterator[Session]:
    fleet = SyntheticFleet(N_ROBOTS)
    actions = RecordingActions()
    dash = Dashboard(fleet.map, host="127.0.0.1", port=0, actions=actions, demo=True)
    for msg in fleet.start():
        dash.publish(msg)
    dash.start()
    try:
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        errors: list[str] = []
        requests: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: requests.append(r.url))
        page.goto(f"http://127.0.0.1:{dash.port}/")
        page.wait_for_selector("canvas", timeout=LOAD_TIMEOUT_MS)
        page.get_by_text("Selected robot").wait_for(timeout=LOAD_TIMEOUT_MS)
        _close_software_gl_notice(page)
        yield Session(dash, fleet, actions, page, errors, requests)
        page.close()
    finally:
        dash.stop()


def _close_software_gl_notice(page: Any) -> None:
    """viser warns that WebGL runs in software (it does, here): close it so it hides nothing."""
    notice = page.locator(".mantine-Notification-root", has_text="Software WebGL")
    if notice.count():
        notice.first.locator("button").click()
        notice.first.wait_for(state="detached", timeout=UI_TIMEOUT_MS)


def _table_robots(page: Any) -> list[str]:
    return page.locator("table.ontime-fleet tr[data-robot]").evaluate_all(
        "rows => rows.map(r => r.dataset.robot)"
    )


def test_fleet_table_names_every_robot(session: Session) -> None:
    session.advance(2.0)
    page = session.page
    expected = [f"r{k + 1}" for k in range(N_ROBOTS)]
    page.wait_for_function(
        "n => document.querySelectorAll('table.ontime-fleet tr[data-robot]').length === n",
        arg=N_ROBOTS,
        timeout=UI_TIMEOUT_MS,
    )
    assert _table_robots(page) == expected
    header = page.locator("table.ontime-fleet th").all_inner_texts()
    assert [h.split(" [")[0] for h in header] == [
        "Robot", "Mission", "Leg", "Mode", "Late", "Margin",
    ]  # fmt: skip


def test_negative_margin_notifies_and_stands_out_in_the_table(session: Session) -> None:
    # r2 and r6 wait for an obstacle from 11 s on; their margin goes below zero at 15 s.
    session.advance(15.5 - session.t_s)
    page = session.page
    note = page.locator(".mantine-Notification-root", has_text="r2: predicted late")
    note.wait_for(timeout=UI_TIMEOUT_MS)
    assert "late by" in note.inner_text()
    late_row = page.locator('table.ontime-fleet tr[data-robot="r2"][data-late="true"]')
    late_row.wait_for(timeout=UI_TIMEOUT_MS)
    assert late_row.evaluate("r => getComputedStyle(r).backgroundColor") != "rgba(0, 0, 0, 0)"
    on_time_row = page.locator('table.ontime-fleet tr[data-robot="r1"]')
    assert on_time_row.get_attribute("data-late") is None


def test_removing_an_obstacle_from_the_panel_calls_the_action(session: Session) -> None:
    page = session.page
    assert set(session.fleet.obstacles) == {"ob-r2", "ob-r6"}  # both robots wait
    session.advance(0.5)
    page.locator("li", has_text="ob-r6").wait_for(timeout=UI_TIMEOUT_MS)
    page.get_by_role("combobox", name="Obstacle").click()
    page.get_by_role("option", name="ob-r6").click()
    button = page.get_by_role("button", name="Remove obstacle")
    page.wait_for_function("el => !el.disabled", arg=button.element_handle(), timeout=UI_TIMEOUT_MS)
    button.click()
    page.wait_for_function("() => true")  # one round trip of the page's event loop
    _wait_for(lambda: ("remove_obstacle", "ob-r6") in session.actions.calls, page)


def test_dropping_an_obstacle_in_demo_mode_calls_the_action(session: Session) -> None:
    page = session.page
    page.get_by_role("combobox", name="Robot").click()
    page.get_by_role("option", name="r3", exact=True).click()
    page.get_by_role("button", name="Drop obstacle ahead of robot").click()
    _wait_for(lambda: ("drop_obstacle", "r3", 3.0) in session.actions.calls, page)


def test_follow_moves_this_browsers_camera_to_the_robot(session: Session) -> None:
    page = session.page
    page.get_by_text("Follow with camera").click()
    session.advance(1.0)
    robot = session.dash.state.robots["r3"]

    def camera_on_robot() -> bool:
        clients = list(session.dash.server.get_clients().values())
        look_at = np.asarray(clients[0].camera.look_at)
        return bool(np.hypot(look_at[0] - robot.x, look_at[1] - robot.y) < 0.5)

    _wait_for(camera_on_robot, page)
    page.get_by_text("Follow with camera").click()  # let go again


def test_screenshot_is_not_blank(session: Session, artifacts: Path) -> None:
    page = session.page
    session.advance(22.0 - session.t_s)  # r2 catching up on its reconfigured profile
    page.get_by_role("combobox", name="Robot").click()
    page.get_by_role("option", name="r2", exact=True).click()
    page.locator("text=reconfigured").first.wait_for(timeout=UI_TIMEOUT_MS)
    _overview_camera(session)
    page.wait_for_timeout(1500)  # let software WebGL draw a few frames
    path = artifacts / "dashboard-synthetic.png"
    page.screenshot(path=str(path))
    pixels = np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)
    assert pixels.std() > 20.0  # not one flat colour
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 500
    # The 3D view itself (left of the panel) is drawn, not just the panel.
    view = pixels[100:800, 100:900]
    assert view.std() > 10.0


def test_page_loads_without_console_errors_and_fetches_nothing_from_outside(
    session: Session,
) -> None:
    assert session.console_errors == []
    # Everything the page loads comes from the dashboard (blob: and data: URLs are local).
    hosts = {
        urlsplit(url.removeprefix("blob:")).netloc
        for url in session.requests
        if not url.startswith("data:")
    }
    assert hosts == {f"127.0.0.1:{session.dash.port}"}
    # The share button is hidden.
    assert session.page.get_by_role("button", name=re.compile("share", re.I)).count() == 0


def _overview_camera(session: Session) -> None:
    client = next(iter(session.dash.server.get_clients().values()))
    xmin, ymin, xmax, ymax = session.fleet.map.bounds
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    span = max(xmax - xmin, ymax - ymin)
    with client.atomic():
        client.camera.look_at = (cx + 0.15 * span, cy, 0.0)
        client.camera.position = (cx + 0.15 * span, cy - 0.7 * span, 0.55 * span)
        client.camera.look_at = (cx + 0.15 * span, cy, 0.0)


def _wait_for(condition: Any, page: Any, timeout_ms: int = UI_TIMEOUT_MS) -> None:
    """Wait for a server-side condition, letting the browser run meanwhile."""
    for _ in range(timeout_ms // 100):
        if condition():
            return
        page.wait_for_timeout(100)
    assert condition()
