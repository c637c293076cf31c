"""The dashboard of a real `ontime serve --demo`, in a real headless chromium, on free ports.

Everything here goes through the service: the robots come from /robots, the
obstacle removal must let the waiting robot go on in the service's own simulation.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import TimeoutError as PlaywrightTimeout

from service.demo import ROBOT_IDS as DEMO_ROBOT_IDS
from tests.web.serving import close_software_gl_notice, serve
from web.style import STATUS_RGB

LOAD_TIMEOUT_MS = 60_000
EVENT_TIMEOUT_MS = 180_000  # the demo's scenario has to play up to the obstacle
SPEED = "5"  # sim seconds per wall second: fast, yet slow enough to watch a robot wait
VIEWPORT = {"width": 1400, "height": 850}  # a laptop's browser window


pytestmark = [
    pytest.mark.browser,
    pytest.mark.e2e,
]


def _items(body: Any, key: str) -> list[dict[str, Any]]:
    """A list endpoint's items, whether it answers a list or an object holding one."""
    if isinstance(body, dict):
        body = body.get(key, body.get("items", []))
    return list(body)


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, str]]:
    """`ontime serve --demo` without a token; yields (api_url, dashboard_url at /dashboard/)."""
    with serve(tmp_path_factory.mktemp("serve"), "--demo", "--speed", SPEED) as s:
        yield s.api, s.dashboard


@pytest.fixture(scope="module")
def page(served: tuple[str, str], browser: Any) -> Iterator[Any]:
    _, url = served
    page = browser.new_page(viewport=VIEWPORT)
    page.console_errors = []  # type: ignore[attr-defined]
    page.on("console", lambda m: page.console_errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: page.console_errors.append(str(e)))
    page.goto(url)
    page.wait_for_selector("canvas", timeout=LOAD_TIMEOUT_MS)
    page.get_by_text("Selected robot").wait_for(timeout=LOAD_TIMEOUT_MS)
    close_software_gl_notice(page, LOAD_TIMEOUT_MS)
    yield page
    page.close()


def _mode(page: Any, robot_id: str) -> str:
    cells = page.locator(f'table.ontime-fleet tr[data-robot="{robot_id}"] td').all_inner_texts()
    return cells[3].strip() if len(cells) > 3 else ""


def test_fleet_table_names_every_robot(served: tuple[str, str], page: Any) -> None:
    api, _ = served
    # the demo adds its robots a few seconds apart: wait for the table to show them all
    ids = sorted(DEMO_ROBOT_IDS)
    page.wait_for_function(
        "n => document.querySelectorAll('table.ontime-fleet tr[data-robot]').length >= n",
        arg=len(ids),
        timeout=LOAD_TIMEOUT_MS,
    )
    shown = page.locator("table.ontime-fleet tr[data-robot]").evaluate_all(
        "rows => rows.map(r => r.dataset.robot)"
    )
    assert sorted(shown) == ids
    robots = _items(httpx.get(f"{api}/robots", timeout=5.0).json(), "robots")
    assert sorted(str(r.get("id", r.get("robot_id"))) for r in robots) == ids


def test_the_margin_column_is_in_view_at_the_default_panel_width(page: Any) -> None:
    """At 1400 x 850 the margin of every robot shows: its header and cells lie inside the
    table's visible box and the window, and nothing covers them."""
    page.wait_for_function(
        "n => document.querySelectorAll('table.ontime-fleet tr[data-robot]').length >= n",
        arg=len(DEMO_ROBOT_IDS),
        timeout=LOAD_TIMEOUT_MS,
    )
    hidden = page.evaluate(
        """() => {
        const wrap = document.querySelector('.ontime-table-wrap').getBoundingClientRect();
        const cells = [...document.querySelectorAll('table.ontime-fleet th')]
            .filter(th => th.innerText.startsWith('Margin'))
            .concat([...document.querySelectorAll('table.ontime-fleet td.ontime-margin')]);
        if (cells.length < 2) return ['no margin column'];
        return cells.filter(c => {
            const r = c.getBoundingClientRect();
            const inside = r.left >= wrap.left - 0.5 && r.right <= wrap.right + 0.5
                && r.right <= window.innerWidth && r.width > 0;
            const top = document.elementFromPoint((r.left + r.right) / 2, (r.top + r.bottom) / 2);
            return !inside || !(top === c || c.contains(top));
        }).map(c => c.innerText || c.tagName);
        }"""
    )
    assert hidden == []


def test_the_schedule_shows_each_robots_missions_against_their_deadlines(
    served: tuple[str, str], page: Any
) -> None:
    """Every demo robot has a row with its running mission's bar, coloured by margin, and a
    deadline tick; each mission shown is one the service has, on that robot."""
    api, _ = served
    # Read in the same evaluation that sees every row: a robot between two runs has no
    # live mission, and the panel redraws the schedule twice a second.
    shown = page.wait_for_function(
        """n => {
        const gs = [...document.querySelectorAll('svg.ontime-schedule g.ontime-schedule-row')];
        const rows = gs.map(g => ({
            robot: g.dataset.robot,
            bars: [...g.querySelectorAll('rect.ontime-bar')].map(r => ({
                mission: r.dataset.mission, margin: r.dataset.margin,
                width: parseFloat(r.getAttribute('width')), fill: r.getAttribute('fill')})),
            deadlines: g.querySelectorAll('path.ontime-deadline').length}));
        if (rows.filter(r => r.bars.length).length < n) return null;
        const box = document.querySelector('svg.ontime-schedule').getBoundingClientRect();
        return {rows: rows, box: [box.left, box.right, box.height]};
        }""",
        arg=len(DEMO_ROBOT_IDS),
        timeout=EVENT_TIMEOUT_MS,
    ).json_value()
    box = shown["box"]
    assert box[1] - box[0] > 200 and box[1] <= VIEWPORT["width"] and box[2] > 40
    ids = sorted(DEMO_ROBOT_IDS)
    assert sorted(row["robot"] for row in shown["rows"]) == ids
    for row in shown["rows"]:
        assert row["bars"], row
        assert row["deadlines"] >= 1, row
        for bar in row["bars"]:
            assert bar["margin"] in ("late", "risk", "ok", "unknown")
            assert bar["width"] > 0 and bar["fill"].startswith("rgb(")
            # A mission's robot never changes: this holds whenever it is read.
            got = httpx.get(f"{api}/missions/{bar['mission']}", timeout=5.0)
            assert got.status_code == 200, got.text
            assert got.json()["robot_id"] == row["robot"]


def test_the_header_shows_the_on_time_share_of_the_last_24_h(page: Any) -> None:
    figures = page.locator(".ontime-history[data-on-time-pct]")
    figures.wait_for(timeout=EVENT_TIMEOUT_MS)  # once the first demo mission has ended
    pct = float(figures.get_attribute("data-on-time-pct") or "nan")
    mean_s = float(figures.get_attribute("data-mean-lateness-s") or "nan")
    assert 0.0 <= pct <= 100.0 and mean_s >= 0.0
    text = figures.inner_text()
    assert "last 24 h" in text and "% on time" in text and "mean lateness" in text


def test_negative_margin_shows_a_notification(page: Any) -> None:
    note = page.locator(".mantine-Notification-root", has_text="predicted late")
    note.first.wait_for(timeout=EVENT_TIMEOUT_MS)
    page.locator('table.ontime-fleet tr[data-late="true"]').first.wait_for(timeout=EVENT_TIMEOUT_MS)


def test_removing_an_obstacle_lets_the_waiting_robot_go_on(
    served: tuple[str, str], page: Any
) -> None:
    """An operator's obstacle, too wide to bypass, stops a moving robot until it is
    removed from the panel."""
    api, _ = served
    moving = page.locator("table.ontime-fleet tr[data-robot]", has_text="following")
    moving.first.wait_for(timeout=EVENT_TIMEOUT_MS)
    robot_id = moving.first.get_attribute("data-robot")
    assert robot_id
    made = httpx.post(
        f"{api}/obstacles",
        json={"robot_id": robot_id, "ahead_m": 3.0, "width_m": 6.0, "depth_m": 0.8},
        timeout=5.0,
    )
    assert made.status_code == 201, made.text
    obstacle_id = str(made.json()["id"])
    page.wait_for_function(
        "([robot]) => { const r = document.querySelector("
        '`table.ontime-fleet tr[data-robot="${robot}"]`);'
        " return r && r.innerText.includes('waiting'); }",
        arg=[robot_id],
        timeout=EVENT_TIMEOUT_MS,
    )
    # The list is re-rendered (and the dropdown closed) whenever an obstacle comes or goes in
    # the running demo: pick again until the pick holds.
    pick = page.get_by_role("combobox", name="Obstacle")
    for _ in range(20):
        try:
            pick.click(timeout=5000)
            page.get_by_role("option", name=obstacle_id, exact=True).click(timeout=3000)
            page.wait_for_function(
                "([id]) => [...document.querySelectorAll('input')].some(i => i.value === id)",
                arg=[obstacle_id],
                timeout=2000,
            )
            break
        except PlaywrightTimeout:
            page.keyboard.press("Escape")
    assert pick.input_value() == obstacle_id
    page.get_by_role("button", name="Remove obstacle").click()
    page.wait_for_function(
        "([robot]) => { const r = document.querySelector("
        '`table.ontime-fleet tr[data-robot="${robot}"]`);'
        " return r && !r.innerText.includes('waiting'); }",
        arg=[robot_id],
        timeout=EVENT_TIMEOUT_MS,
    )
    left = _items(httpx.get(f"{api}/obstacles", timeout=5.0).json(), "obstacles")
    assert obstacle_id not in {str(o["id"]) for o in left}
    assert _mode(page, robot_id) != "waiting"


def test_screenshot_is_not_blank_and_no_console_errors(page: Any, artifacts: Path) -> None:
    # the panel's top (header, fleet, schedule) in view: an earlier test scrolled it down
    page.evaluate("() => document.querySelector('.ontime-header').scrollIntoView()")
    page.wait_for_timeout(1500)
    path = artifacts / "dashboard-serve.png"
    # At the default camera (the whole floor) the robots' markers are discs of a status
    # colour, far larger than the few pixels of a robot: one at least shows in the 3D view
    # (the panel is right of x = 990). Notifications cover the left, where the demo's robots
    # start, and a robot is idle (grey) between runs: look again until one shows.
    for _ in range(30):
        page.screenshot(path=str(path))
        pixels = np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)
        if _marker_discs(pixels[:, :990]) >= 1:
            break
        page.wait_for_timeout(1000)
    assert _marker_discs(pixels[:, :990]) >= 1
    assert pixels.std() > 20.0
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 500
    # the panel redraws these parts (new elements) as time goes on: shoot their boxes
    for selector, name in ((".ontime-schedule-wrap", "schedule"), (".ontime-table-wrap", "fleet")):
        box = page.wait_for_function(  # the schedule is away while no mission is live
            "sel => { const e = document.querySelector(sel); if (!e) return null;"
            " e.scrollIntoView(); const r = e.getBoundingClientRect();"
            " return {x: r.left, y: r.top, width: r.width, height: r.height}; }",
            arg=selector,
            timeout=EVENT_TIMEOUT_MS,
        ).json_value()
        page.screenshot(path=str(artifacts / f"{name}-serve.png"), clip=box)
    assert page.console_errors == []


def _marker_discs(pixels: np.ndarray, side: int = 5) -> int:
    """How many blobs of a status colour (idle's grey aside: shaded fixtures come close to
    it) are at least `side` px wide and high: lines (the trails, the pins) are thinner and
    drop out; a marker's disc stays."""
    solid = np.zeros(pixels.shape[:2], dtype=bool)
    for status, rgb in STATUS_RGB.items():
        if status == "idle":
            continue
        # within 24 of it per channel: the renderer's tone mapping shifts colours by ~15
        solid |= np.abs(pixels - np.asarray(rgb, dtype=np.float64)).max(axis=2) <= 24
    # erosion by a side x side square: a pixel stays if its whole square is solid
    h, w = solid.shape
    core = np.ones((h - side + 1, w - side + 1), dtype=bool)
    for dy in range(side):
        for dx in range(side):
            core &= solid[dy : dy + h - side + 1, dx : dx + w - side + 1]
    blobs = 0
    seen = np.zeros_like(core)
    for y, x in zip(*np.nonzero(core), strict=True):
        if seen[y, x]:
            continue
        blobs += 1
        stack = [(y, x)]
        while stack:
            cy, cx = stack.pop()
            if not (0 <= cy < core.shape[0] and 0 <= cx < core.shape[1]):
                continue
            if seen[cy, cx] or not core[cy, cx]:
                continue
            seen[cy, cx] = True
            stack.extend([(cy + 1, cx), (cy - 1, cx), (cy, cx + 1), (cy, cx - 1)])
    return blobs


def test_the_reliability_diagram_judges_the_services_own_forecasts(
    served: tuple[str, str], page: Any
) -> None:
    """Once demo missions have completed: the diagram counts what GET /history/forecast
    counts (read before and after it, as missions go on completing meanwhile)."""
    api, _ = served
    diagram = page.locator('.ontime-reliability:not([data-n-submit="0"])')
    diagram.wait_for(timeout=EVENT_TIMEOUT_MS)
    shown = int(diagram.get_attribute("data-n-submit") or "0")
    after = httpx.get(f"{api}/history/forecast", timeout=30).json()
    assert 1 <= shown <= after["at_submit"]["n"] <= after["completed"]
    points = int(diagram.get_attribute("data-points-submit") or "0")
    assert 1 <= points <= min(shown, 10)
    assert diagram.locator('g[data-at="submit"] .ontime-bin').count() == points
    assert "Brier skill" in diagram.inner_text()


def test_the_zone_layer_reads_the_services_obstacle_history(
    served: tuple[str, str], page: Any
) -> None:
    """Through the service's own reading of GET /history/obstacles: every zone of the map
    (last in this file: the layer stays on and tints the floor)."""
    api, _ = served
    model = httpx.get(f"{api}/history/obstacles", timeout=30).json()
    box = page.get_by_text("Colour zones by obstacle rate")
    box.click()
    legend = page.locator(f'.ontime-zone-legend[data-zones="{len(model["zones"])}"]')
    legend.wait_for(timeout=EVENT_TIMEOUT_MS)
    assert len(model["zones"]) == 17 * 8  # the paper map's 10 m zones
    # a fresh database: no zone can have 800 m of its own history within this test's run
    assert not any(z["enough"] for z in model["zones"])
    assert legend.get_attribute("data-enough") == "0"
