"""The zone layer in a real headless chromium: the box turns it on, the floor takes its colours;
and the forecast's reliability diagram beside it.

The dashboard runs without the service, on the paper map with two robots of the real
simulation (tests/web/simfeed.py); its history answers GET /history/obstacles from an
obstacle model learned on the map's own zones, with one busy zone and one quiet one, and
GET /history/forecast with the figures of the endpoint's own example (200 missions).
"""

from __future__ import annotations

import io
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from service.schemas.calibration import CALIBRATION_EXAMPLE, ForecastCalibration
from sim.fabmap import load_map
from sim.scenarios import paper_mission
from sim.types import Pose
from sim.zones import ZoneGrid
from tests.web.serving import close_software_gl_notice
from tests.web.simfeed import BUSY_ZONE, SimFeed, learned_obstacles, obstacle_history
from web.dashboard import Dashboard
from web.reliability import PAD_B, PAD_L, PAD_R, PAD_T, SIZE

pytestmark = pytest.mark.browser

LOAD_TIMEOUT_MS = 60_000  # software WebGL is slow to start
UI_TIMEOUT_MS = 30_000
COLOUR_TIMEOUT_S = 120.0  # [s] wall: a bound on waiting for the view to change
BOX = "Colour zones by obstacle rate"


class _History:
    """The service's history as the dashboard reads it, without the service."""

    def __init__(self, obstacles: Mapping[str, Any]) -> None:
        self._obstacles = obstacles
        self.obstacle_reads = 0

    def lateness(self, since: datetime) -> Mapping[str, Any]:
        return {"since": since.isoformat(), "until": None, "robots": []}

    def obstacles(self) -> Mapping[str, Any]:
        self.obstacle_reads += 1
        return self._obstacles

    def forecast_calibration(self, since: datetime) -> Mapping[str, Any]:
        # the endpoint's example, through its own model: the shape the service answers
        doc: dict[str, Any] = ForecastCalibration.model_validate(CALIBRATION_EXAMPLE).model_dump(
            mode="json"
        )
        return doc


@dataclass
class Session:
    dash: Dashboard
    history: _History
    page: Any
    console_errors: list[str]


@pytest.fixture(scope="module")
def session(browser: Any) -> Iterator[Session]:
    fab_map = load_map("paper")
    feed = SimFeed(fab_map)
    feed.add_robot("r1", Pose(0.0, 0.0), paper_mission(4))
    feed.add_robot("r2", Pose(0.0, 0.0), paper_mission(2))
    history = _History(obstacle_history(learned_obstacles(fab_map), fab_map.name))
    # read when the box is ticked, never by the period while the test runs: reads can be counted
    dash = Dashboard(fab_map, host="127.0.0.1", port=0, history=history, zone_period_s=3600.0)
    dash.publish(feed.snapshot())
    for msg in feed.advance(30.0):
        dash.publish(msg)
    dash.start()
    try:
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        errors: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"http://127.0.0.1:{dash.port}/")
        page.wait_for_selector("canvas", timeout=LOAD_TIMEOUT_MS)
        page.get_by_text(BOX).wait_for(timeout=LOAD_TIMEOUT_MS)
        close_software_gl_notice(page, LOAD_TIMEOUT_MS)
        yield Session(dash, history, page, errors)
        page.close()
    finally:
        dash.stop()


def _camera_on(session: Session, look_at: tuple[float, float, float], up_m: float) -> None:
    """This browser's camera `up_m` over a point a little south of `look_at`, looking at it."""
    client = next(iter(session.dash.server.get_clients().values()))
    x, y, z = look_at
    with client.atomic():
        client.camera.look_at = look_at
        client.camera.position = (x, y - 0.4 * up_m, z + up_m)
        client.camera.look_at = look_at


def _centre_rgb(page: Any) -> np.ndarray:
    """The mean colour of a patch at the centre of the 3D view, where the camera looks."""
    box = page.locator("canvas").first.bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    shot = Image.open(io.BytesIO(page.screenshot())).convert("RGB")
    pixels = np.asarray(shot, dtype=np.float64)
    patch = pixels[int(cy) - 12 : int(cy) + 12, int(cx) - 12 : int(cx) + 12]
    rgb: np.ndarray = patch.reshape(-1, 3).mean(axis=0)
    return rgb


def _wait_for_colour(page: Any, warm: bool) -> np.ndarray:
    """Screenshots until the centre is warm (red well over blue: a busy tile) or neutral (the
    floor), bounded by a generous timeout (a screenshot of software WebGL takes seconds)."""
    deadline = time.monotonic() + COLOUR_TIMEOUT_S
    while True:
        rgb = _centre_rgb(page)
        red_over_blue = rgb[0] - rgb[2]
        if (red_over_blue > 60.0) if warm else (abs(red_over_blue) < 20.0):
            return rgb
        assert time.monotonic() < deadline, f"the view's centre stayed {rgb.round()}"
        page.wait_for_timeout(250)


def test_the_layer_is_off_until_its_box_is_ticked(session: Session) -> None:
    page = session.page
    assert session.history.obstacle_reads == 0
    assert session.dash.zones._tiles is None
    page.get_by_text("Off: tick the box").wait_for(timeout=UI_TIMEOUT_MS)


def test_ticking_the_box_colours_the_busy_zone_and_states_the_scale(session: Session) -> None:
    page = session.page
    busy = ZoneGrid.of_map(load_map("paper")).zone(BUSY_ZONE)
    _camera_on(session, (*busy.centre, 0.0), 18.0)
    _wait_for_colour(page, warm=False)  # the bare floor, before
    page.get_by_text(BOX).click()
    legend = page.locator('.ontime-zone-legend[data-zones="136"]')
    legend.wait_for(timeout=UI_TIMEOUT_MS)
    assert legend.get_attribute("data-enough") == "2"
    assert legend.get_attribute("data-top-per-100m") == "5"
    assert "0" in legend.locator(".ontime-zone-scale").inner_text()
    assert page.locator("ul.ontime-zones-busiest li").first.inner_text().startswith(BUSY_ZONE)
    ramp = legend.locator(".ontime-zone-ramp")
    assert "linear-gradient" in ramp.evaluate("el => getComputedStyle(el).backgroundImage")
    tiles = session.dash.zones._tiles
    assert tiles is not None and tiles.visible and len(tiles.batched_positions) == 136
    rgb = _wait_for_colour(page, warm=True)
    assert rgb[0] > rgb[1] > rgb[2]  # orange-red: high on the scale
    assert session.history.obstacle_reads == 1


def test_unticking_the_box_hides_the_layer(session: Session) -> None:
    page = session.page
    page.get_by_text(BOX).click()
    page.get_by_text("Off: tick the box").wait_for(timeout=UI_TIMEOUT_MS)
    _wait_for_colour(page, warm=False)
    tiles = session.dash.zones._tiles
    assert tiles is not None and not tiles.visible
    page.get_by_text(BOX).click()  # on again, for the next test
    _wait_for_colour(page, warm=True)
    assert session.history.obstacle_reads == 2  # read again when turned on


def test_screenshot_of_the_floor_by_zone(session: Session, artifacts: Path) -> None:
    page = session.page
    _camera_on(session, (48.0, 22.0, 0.0), 70.0)
    page.wait_for_timeout(2000)  # let software WebGL draw a few frames
    path = artifacts / "dashboard-zones.png"
    page.screenshot(path=str(path))
    pixels = np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)
    view = pixels[100:800, 50:900]
    assert view.std() > 10.0
    assert session.console_errors == []


def test_the_reliability_diagram_puts_each_bin_where_its_figures_say(
    session: Session, artifacts: Path
) -> None:
    page = session.page
    diagram = page.locator('.ontime-reliability[data-n-submit="200"]')
    diagram.wait_for(timeout=UI_TIMEOUT_MS)
    assert diagram.get_attribute("data-n-start") == "198"
    assert diagram.get_attribute("data-skill-submit") == "0.2302"
    assert diagram.get_attribute("data-coverage-submit") == "0.8850"
    for at in ("submit", "start"):
        expected = CALIBRATION_EXAMPLE[f"at_{at}"]["bins"]
        marks = diagram.locator(f'g[data-at="{at}"] .ontime-bin')
        assert marks.count() == 10
        shown = marks.evaluate_all("els => els.map(e => Number(e.dataset.n))")
        assert shown == [b["n"] for b in expected]
        labels = diagram.locator(f'g[data-at="{at}"] .ontime-bin-n').all_text_contents()
        assert labels == [str(b["n"]) for b in expected]
        figures = diagram.locator(f'.ontime-reliability-figures[data-at="{at}"]').inner_text()
        assert "Brier skill" in figures and "p90 coverage" in figures
    text = diagram.inner_text()
    assert "Brier skill 0.23" in text and "Brier skill 0.32" in text  # submit, start
    # where the browser drew them: each mark's centre on the plot's axes
    plot = diagram.locator("svg.ontime-reliability-plot").bounding_box()
    scale = plot["width"] / SIZE
    w, h = SIZE - PAD_L - PAD_R, SIZE - PAD_T - PAD_B
    marks = diagram.locator('g[data-at="submit"] .ontime-bin')
    for k, b in enumerate(CALIBRATION_EXAMPLE["at_submit"]["bins"]):
        box = marks.nth(k).bounding_box()
        cx = (box["x"] + box["width"] / 2 - plot["x"]) / scale
        cy = (box["y"] + box["height"] / 2 - plot["y"]) / scale
        assert cx == pytest.approx(PAD_L + w * b["mean_p_late"], abs=1.5)
        assert cy == pytest.approx(PAD_T + h * (1 - b["late_share"]), abs=1.5)
    path = artifacts / "dashboard-reliability.png"
    diagram.screenshot(path=str(path))
    pixels = np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)
    blue = (pixels[..., 2] - pixels[..., 0] > 80).sum()  # the marks at submit
    orange = (pixels[..., 0] - pixels[..., 2] > 80).sum()  # the marks at start
    assert blue > 100 and orange > 100
    assert session.console_errors == []
