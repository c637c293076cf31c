"""The dashboard of a real `ontime serve --demo` with ONTIME_TOKEN set, in a real chromium.

Both sides of the door: without a token the page shows no scene and no action can be sent;
with ONTIME_TOKEN the scene renders and "Remove obstacle" removes it in the service; with
ONTIME_READ_TOKEN the scene renders and the same click is refused.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import TimeoutError as PlaywrightTimeout

from service.demo import ROBOT_IDS as DEMO_ROBOT_IDS
from tests.web.serving import START_TIMEOUT_S, Served, close_software_gl_notice, serve

pytestmark = [pytest.mark.browser, pytest.mark.e2e]

TOKEN, READ_TOKEN = "s3cret-w", "s3cret-r"
WRITER = {"Authorization": f"Bearer {TOKEN}"}
# Bounds, not measurements: software WebGL on a loaded machine can take this long.
LOAD_TIMEOUT_MS = 120_000
UI_TIMEOUT_MS = 60_000
SPEED = "4"
DEMO_ROBOTS = sorted(DEMO_ROBOT_IDS)


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    env = {"ONTIME_TOKEN": TOKEN, "ONTIME_READ_TOKEN": READ_TOKEN}
    with serve(tmp_path_factory.mktemp("serve-auth"), "--demo", "--speed", SPEED, environ=env) as s:
        # /healthz answers before the demo has registered its robots: wait for all of them,
        # or the table and /robots would be compared at two different moments.
        deadline = time.monotonic() + START_TIMEOUT_S
        while _robots(s) != DEMO_ROBOTS:
            assert time.monotonic() < deadline, f"the demo registered {_robots(s)}"
            time.sleep(0.2)
        yield s


def _open(browser: Any, url: str) -> Any:
    """A page in a context of its own: cookies are never shared between the tests."""
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    page = context.new_page()
    page.console_errors = []
    page.on("console", lambda m: page.console_errors.append(m.text) if m.type == "error" else None)
    page.on(
        "response",
        lambda r: page.console_errors.append(f"{r.status} {r.url}") if r.status >= 400 else None,
    )
    page.goto(url, timeout=LOAD_TIMEOUT_MS)
    return page


def _signed_in(browser: Any, served: Served, token: str) -> Any:
    page = _open(browser, f"{served.dashboard}?token={token}")
    page.wait_for_url(served.dashboard + "*", timeout=LOAD_TIMEOUT_MS)  # the page moves on
    page.wait_for_selector("canvas", timeout=LOAD_TIMEOUT_MS)
    page.get_by_text("Selected robot").wait_for(timeout=LOAD_TIMEOUT_MS)
    close_software_gl_notice(page, UI_TIMEOUT_MS)
    return page


def _robots(served: Served) -> list[str]:
    r = httpx.get(f"{served.api}/robots", headers=WRITER, timeout=5.0)
    assert r.status_code == 200, r.text
    return sorted(str(x["id"]) for x in r.json())


def _obstacles(served: Served) -> set[str]:
    r = httpx.get(f"{served.api}/obstacles", headers=WRITER, timeout=5.0)
    return {str(o["id"]) for o in r.json()}


def _scene_drawn(page: Any, served: Served, artifacts: Path, name: str) -> None:
    """The fleet table names every robot and the canvas is no blank."""
    ids = _robots(served)
    page.wait_for_function(
        "n => document.querySelectorAll('table.ontime-fleet tr[data-robot]').length >= n",
        arg=len(ids),
        timeout=LOAD_TIMEOUT_MS,
    )
    shown = page.locator("table.ontime-fleet tr[data-robot]").evaluate_all(
        "rows => rows.map(r => r.dataset.robot)"
    )
    assert sorted(shown) == ids
    page.wait_for_timeout(1500)
    path = artifacts / name
    page.locator("canvas").first.screenshot(path=str(path), timeout=LOAD_TIMEOUT_MS)
    pixels = np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)
    assert pixels.std() > 15.0
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 300


def _click_remove(page: Any, obstacle_id: str) -> None:
    # The demo's own obstacles come and go, which re-renders the list (and closes the
    # dropdown): pick again until the pick holds.
    pick = page.get_by_role("combobox", name="Obstacle")
    for _ in range(20):
        try:
            pick.click(timeout=UI_TIMEOUT_MS)
            page.get_by_role("option", name=obstacle_id, exact=True).click(timeout=10_000)
            page.wait_for_function(
                "([id]) => [...document.querySelectorAll('input')].some(i => i.value === id)",
                arg=[obstacle_id],
                timeout=5000,
            )
            break
        except PlaywrightTimeout:
            page.keyboard.press("Escape")
    assert pick.input_value() == obstacle_id
    page.get_by_role("button", name="Remove obstacle").click(timeout=UI_TIMEOUT_MS)


@pytest.fixture(scope="module")
def obstacle(served: Served) -> str:
    made = httpx.post(f"{served.api}/obstacles", json={"x": 20, "y": 20}, headers=WRITER,
                      timeout=5.0)  # fmt: skip
    assert made.status_code == 201, made.text
    return str(made.json()["id"])


def test_without_a_token_no_scene_and_no_action(served: Served, browser: Any) -> None:
    page = _open(browser, served.dashboard)
    assert "ONTIME_TOKEN" in page.inner_text("body")  # the 401's sentence, not viser's page
    assert page.locator("canvas").count() == 0
    # The page's only way to act is viser's websocket: it does not open, from this page or
    # straight at the dashboard's route.
    import viser

    opened = page.evaluate(
        """([url, protocol]) => new Promise(done => {
             const ws = new WebSocket(url, [protocol]);
             ws.onopen = () => { ws.close(); done("open"); };
             ws.onerror = () => done("refused");
           })""",
        [served.api.replace("http", "ws", 1) + "/dashboard", f"viser-v{viser.__version__}"],
    )
    assert opened == "refused"
    # nor does a REST write the page might try with the browser's credentials
    status = page.evaluate(
        """async (url) => (await fetch(url, {method: "DELETE"})).status""",
        f"{served.api}/obstacles/o-1",
    )
    assert status == 401
    page.context.close()


def test_the_read_token_shows_the_scene_and_refuses_the_action(
    served: Served, browser: Any, obstacle: str, artifacts: Path
) -> None:
    page = _signed_in(browser, served, READ_TOKEN)
    _scene_drawn(page, served, artifacts, "dashboard-read-token.png")
    _click_remove(page, obstacle)
    note = page.locator(".mantine-Notification-root", has_text="Could not remove the obstacle")
    note.first.wait_for(timeout=UI_TIMEOUT_MS)
    assert "read-only" in note.first.inner_text()
    assert obstacle in _obstacles(served)
    page.context.close()


def test_the_token_shows_the_scene_and_the_action_works(
    served: Served, browser: Any, obstacle: str, artifacts: Path
) -> None:
    page = _signed_in(browser, served, TOKEN)
    _scene_drawn(page, served, artifacts, "dashboard-token.png")
    _click_remove(page, obstacle)
    page.wait_for_function(
        "([id]) => !document.body.innerText.includes(id + ' at')", arg=[obstacle],
        timeout=UI_TIMEOUT_MS,
    )  # fmt: skip
    assert obstacle not in _obstacles(served)
    assert [e for e in page.console_errors if "Failed to load resource" not in e] == []
    page.context.close()
