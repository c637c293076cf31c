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

from service.demo import SCENARIOS as DEMO_SCENARIOS
from service.demo import robot_id as demo_robot_id
from tests.web.serving import close_software_gl_notice, serve

LOAD_TIMEOUT_MS = 60_000
EVENT_TIMEOUT_MS = 180_000  # the demo's scenario has to play up to the obstacle
SPEED = "5"  # sim seconds per wall second: fast, yet slow enough to watch a robot wait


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
    page = browser.new_page(viewport={"width": 1400, "height": 900})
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
    ids = sorted(demo_robot_id(n) for n in DEMO_SCENARIOS)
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
    page.wait_for_timeout(1500)
    path = artifacts / "dashboard-serve.png"
    page.screenshot(path=str(path))
    pixels = np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)
    assert pixels.std() > 20.0
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 500
    assert page.console_errors == []
