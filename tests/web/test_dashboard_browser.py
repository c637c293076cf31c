"""The dashboard in a real headless chromium, fed with messages of the real simulation.

Three robots of `sim.robot.RobotSim` on the paper's fab map (tests/web/simfeed.py): r1 drives
the paper's scenario 4 (it bypasses one obstacle, then waits for another until it is late),
r2 scenario 2 from 60 s on, r3 stays parked. The test advances the sim clock itself and
waits only for the browser to show the result. The same checks against a real
`ontime serve --demo` are in test_serve_browser.py.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import pytest
from PIL import Image

from sim.fabmap import load_map
from sim.scenarios import paper_mission
from sim.types import Pose
from tests.web.messages import traffic
from tests.web.serving import close_software_gl_notice
from tests.web.simfeed import SimFeed
from web.dashboard import Dashboard

pytestmark = pytest.mark.browser

ROBOTS = ["r1", "r2", "r3"]
LOAD_TIMEOUT_MS = 60_000  # software WebGL is slow to start
UI_TIMEOUT_MS = 20_000


@dataclass
class Session:
    dash: Dashboard
    feed: SimFeed
    page: Any
    console_errors: list[str]
    requests: list[str]

    def advance(self, seconds: float) -> None:
        """Step the simulation by `seconds` of sim time and publish what it says."""
        for msg in self.feed.advance(seconds):
            self.dash.publish(msg)

    def advance_to(self, t_s: float) -> None:
        self.advance(max(0.0, t_s - self.feed.t_s))


@pytest.fixture(scope="module")
def session(browser: Any) -> Iterator[Session]:
    fab_map = load_map("paper")
    feed = SimFeed(fab_map)
    feed.add_robot("r1", Pose(0.0, 0.0), paper_mission(4))
    feed.add_robot("r2", Pose(0.0, 0.0), paper_mission(2), starts_at_s=60.0)
    feed.add_robot("r3", Pose(-5.0, -5.0, math.pi / 2))
    dash = Dashboard(fab_map, host="127.0.0.1", port=0, actions=feed, demo=True)
    dash.publish(feed.snapshot())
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
        yield Session(dash, feed, page, errors, requests)
        page.close()
    finally:
        dash.stop()


def _close_software_gl_notice(page: Any) -> None:
    close_software_gl_notice(page, LOAD_TIMEOUT_MS)


def _table_robots(page: Any) -> list[str]:
    return page.locator("table.ontime-fleet tr[data-robot]").evaluate_all(
        "rows => rows.map(r => r.dataset.robot)"
    )


def test_fleet_table_names_every_robot(session: Session) -> None:
    session.advance(1.0)
    page = session.page
    page.wait_for_function(
        "n => document.querySelectorAll('table.ontime-fleet tr[data-robot]').length === n",
        arg=len(ROBOTS),
        timeout=UI_TIMEOUT_MS,
    )
    assert sorted(_table_robots(page)) == ROBOTS
    header = page.locator("table.ontime-fleet th").all_inner_texts()
    assert [h.split(" [")[0] for h in header] == [
        "Robot", "Margin", "Late", "Mode", "Leg", "Mission",
    ]  # fmt: skip
    # One reading of the table: its rows are in the order of their margins, none last.
    margins = page.locator("table.ontime-fleet td.ontime-margin").all_inner_texts()
    known = [float(m) for m in margins if m.strip() not in ("–", "")]
    assert known == sorted(known)
    assert margins[len(known) :] == ["–"] * (len(margins) - len(known))
    assert "idle" in page.locator('table.ontime-fleet tr[data-robot="r3"]').inner_text()


def test_negative_margin_notifies_and_stands_out_in_the_table(session: Session) -> None:
    # Scenario 4: r1 waits for the second obstacle from about 89 s; its margin is gone at 120 s.
    session.advance_to(122.0)
    r1 = session.dash.state.robots["r1"]
    assert r1.mode == "waiting" and r1.margin_s is not None and r1.margin_s < 0
    page = session.page
    note = page.locator(".mantine-Notification-root", has_text="r1: predicted late")
    note.wait_for(timeout=UI_TIMEOUT_MS)
    assert "s late" in note.inner_text()
    late_row = page.locator('table.ontime-fleet tr[data-robot="r1"][data-late="true"]')
    late_row.wait_for(timeout=UI_TIMEOUT_MS)
    assert late_row.evaluate("r => getComputedStyle(r).backgroundColor") != "rgba(0, 0, 0, 0)"
    assert page.locator('table.ontime-fleet tr[data-robot="r3"]').get_attribute("data-late") is None


def test_screenshot_is_not_blank(session: Session, artifacts: Path) -> None:
    page = session.page
    # Still at 122 s: r1 late at the obstacle it waits for, r2 past the one it bypassed.
    page.get_by_role("combobox", name="Robot").click()
    page.get_by_role("option", name="r1", exact=True).click()
    page.locator("text=reconfigured").first.wait_for(timeout=UI_TIMEOUT_MS)
    _camera_on(session, (54.0, 33.0, 0.0), (42.0, 5.0, 30.0))
    page.wait_for_timeout(2000)  # let software WebGL draw a few frames
    path = artifacts / "dashboard.png"
    page.screenshot(path=str(path))
    pixels = np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)
    assert pixels.std() > 20.0  # not one flat colour
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 500
    # The 3D view itself (left of the panel) is drawn, not just the panel.
    view = pixels[100:800, 100:900]
    assert view.std() > 10.0


def _view(shot: Path) -> np.ndarray:
    """The 3D view (left of the panel) of a screenshot, as integer RGB."""
    return np.asarray(Image.open(shot).convert("RGB"), dtype=np.int64)[:, :1000]


def _differs(a: Path, b: Path) -> np.ndarray:
    """Where the 3D view differs between two screenshots: a boolean mask."""
    mask: np.ndarray = np.abs(_view(a) - _view(b)).max(axis=2) > 60
    return mask


def _changed(a: Path, b: Path) -> np.ndarray:
    """The pixels of the 3D view that differ between two screenshots, as they are in `b`."""
    changed: np.ndarray = _view(b)[_differs(a, b)]
    return changed


def test_a_reserved_stretch_is_drawn_from_the_robot_along_its_route(
    session: Session, artifacts: Path
) -> None:
    """A traffic message gives r2 the stretch ahead to (50, 50), then down the aisle: a
    line in the reserved colour (teal) is drawn, and goes when the stretch is released."""
    page = session.page
    _camera_on(session, (54.0, 33.0, 0.0), (42.0, 5.0, 30.0))
    page.wait_for_timeout(1500)
    before, drawn, after = (artifacts / f"reserved-{n}.png" for n in ("before", "on", "after"))
    page.screenshot(path=str(before))
    session.dash.publish(traffic(reservations=[("r2", [(50.0, 50.0), (70.0, 25.0)])]))
    _wait_for(lambda: session.dash.scene._reserved_lines.drawn != [], page)
    page.wait_for_timeout(1500)
    page.screenshot(path=str(drawn))
    line = _changed(before, drawn)
    assert len(line) > 300
    r, g, b = np.median(line, axis=0)
    assert g > r + 60 and b > r + 40 and g > b, (r, g, b)  # teal: RESERVED_RGB as rendered
    session.dash.publish(traffic())
    _wait_for(lambda: session.dash.scene._reserved_lines.drawn == [], page)
    page.wait_for_timeout(1500)
    page.screenshot(path=str(after))
    # The line's own pixels (those that turned teal) are back as they were; elsewhere in
    # the view a toast of an earlier test may come or go meanwhile, and thin grid lines
    # render a shade apart from frame to frame, which says nothing about the line.
    rgb = _view(drawn)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    drawn_at = _differs(before, drawn) & (g > r + 60) & (b > r + 40) & (g > b)
    left = (drawn_at & _differs(before, after)).sum()
    assert drawn_at.sum() > 300
    assert left < 0.05 * drawn_at.sum(), (left, drawn_at.sum())


def test_removing_an_obstacle_from_the_panel_lets_the_waiting_robot_go_on(
    session: Session,
) -> None:
    page = session.page
    blocking = "m-r1-d1"  # r1's second disturbance, the one it waits for
    assert blocking in {o.id for o in session.feed.world}
    page.locator("li", has_text=blocking).wait_for(timeout=UI_TIMEOUT_MS)
    page.get_by_role("combobox", name="Obstacle").click()
    page.get_by_role("option", name=blocking, exact=True).click()
    button = page.get_by_role("button", name="Remove obstacle")
    page.wait_for_function("el => !el.disabled", arg=button.element_handle(), timeout=UI_TIMEOUT_MS)
    button.click()
    _wait_for(lambda: ("remove_obstacle", blocking) in session.feed.actions, page)
    session.advance(8.0)
    assert blocking not in {o.id for o in session.feed.world}
    assert session.dash.state.robots["r1"].mode in ("following", "recovering")
    page.locator("li", has_text=blocking).wait_for(state="detached", timeout=UI_TIMEOUT_MS)
    page.wait_for_function(
        "() => !document.querySelector('table.ontime-fleet tr[data-robot=\"r1\"]')"
        ".innerText.includes('waiting')",
        timeout=UI_TIMEOUT_MS,
    )


def test_dropping_an_obstacle_in_demo_mode_calls_the_action(session: Session) -> None:
    page = session.page
    page.get_by_role("combobox", name="Robot").click()
    page.get_by_role("option", name="r2", exact=True).click()
    page.get_by_role("button", name="Drop obstacle ahead of robot").click()
    _wait_for(lambda: ("drop_obstacle", "r2", 3.0) in session.feed.actions, page)
    session.advance(0.5)
    page.locator("li", has_text="drop-1").wait_for(timeout=UI_TIMEOUT_MS)


def test_follow_moves_this_browsers_camera_to_the_robot(session: Session) -> None:
    page = session.page
    page.get_by_text("Follow with camera").click()
    session.advance(1.0)
    robot = session.dash.state.robots["r2"]

    def camera_on_robot() -> bool:
        client = next(iter(session.dash.server.get_clients().values()))
        look_at = np.asarray(client.camera.look_at)
        return bool(np.hypot(look_at[0] - robot.x, look_at[1] - robot.y) < 0.5)

    _wait_for(camera_on_robot, page)
    page.get_by_text("Follow with camera").click()  # let go again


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
    # The share button is hidden (viser shows it by default: a share icon titled "Share").
    assert (
        session.page.locator("svg.tabler-icon-share, [title*=hare], [aria-label*=hare]").count()
        == 0
    )


def _camera_on(
    session: Session, look_at: tuple[float, float, float], position: tuple[float, float, float]
) -> None:
    client = next(iter(session.dash.server.get_clients().values()))
    with client.atomic():
        client.camera.look_at = look_at
        client.camera.position = position
        client.camera.look_at = look_at


def _wait_for(condition: Any, page: Any, timeout_ms: int = UI_TIMEOUT_MS) -> None:
    """Wait for a server-side condition, letting the browser run meanwhile."""
    for _ in range(timeout_ms // 100):
        if condition():
            return
        page.wait_for_timeout(100)
    assert condition()
