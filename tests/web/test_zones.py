"""The zone layer: its colour scale, its tiles and its legend from a history learned by the
real obstacle model, and its reads of the history (a real viser server, no browser)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator, Mapping
from datetime import datetime
from typing import Any

import numpy as np
import pytest
import viser

from sim.fabmap import load_map
from sim.zones import ZoneGrid
from tests.web.simfeed import BUSY_ZONE, QUIET_ZONE, learned_obstacles, obstacle_history
from web.style import ZONE_RAMP_RGB, stylesheet
from web.zones import (
    TILE_INSET_M,
    TILE_OPACITY,
    TILE_Z_M,
    ColourScale,
    ZoneLayer,
    ZoneReport,
    legend_html,
    nice_ceiling,
    zone_tiles,
)

WAIT_S = 10.0  # [s] wall: a bound on waiting for a thread, never a measurement


@pytest.fixture(scope="module")
def history() -> dict[str, Any]:
    return obstacle_history(learned_obstacles(load_map("paper")), "paper")


@pytest.fixture(scope="module")
def report(history: dict[str, Any]) -> ZoneReport:
    return ZoneReport.from_json(history)


def _luminance(rgb: np.ndarray) -> np.ndarray:
    return rgb.astype(float) @ np.array([0.2126, 0.7152, 0.0722])


def test_the_report_has_every_zone_of_the_map_and_the_busy_one_is_the_busiest(
    report: ZoneReport,
) -> None:
    grid = ZoneGrid.of_map(load_map("paper"))
    assert [z.zone_id for z in report.zones] == [z.id for z in grid.zones()]
    busiest = max(report.zones, key=lambda z: z.rate_per_m)
    assert busiest.zone_id == BUSY_ZONE and busiest.enough
    by_id = {z.zone_id: z for z in report.zones}
    assert by_id[QUIET_ZONE].enough and by_id[QUIET_ZONE].rate_per_m < report.prior_rate_per_m
    assert {z.zone_id for z in report.zones if z.enough} == {BUSY_ZONE, QUIET_ZONE}


def test_nice_ceiling_rounds_up_to_one_two_two_and_a_half_or_five() -> None:
    assert nice_ceiling(0.0267) == pytest.approx(0.05)
    assert nice_ceiling(0.0103) == pytest.approx(0.02)
    assert nice_ceiling(0.021) == pytest.approx(0.025)
    assert nice_ceiling(0.02) == pytest.approx(0.02)
    assert nice_ceiling(0.0051) == pytest.approx(0.01)
    assert nice_ceiling(7.0) == pytest.approx(10.0)


def test_the_scale_runs_from_no_obstacles_to_a_round_number_over_the_busiest_zone(
    report: ZoneReport,
) -> None:
    scale = ColourScale.of(report)
    assert scale.top_per_m == pytest.approx(0.05)  # over the busy zone's 0.0267 / m
    rgb = scale.rgb([0.0, scale.top_per_m, 3 * scale.top_per_m, -1.0])
    assert rgb.dtype == np.uint8 and rgb.shape == (4, 3)
    assert tuple(rgb[0]) == ZONE_RAMP_RGB[0] and tuple(rgb[1]) == ZONE_RAMP_RGB[-1]
    assert tuple(rgb[2]) == ZONE_RAMP_RGB[-1] and tuple(rgb[3]) == ZONE_RAMP_RGB[0]  # clipped
    # between two stops, halfway between their colours
    quarter = scale.rgb([scale.top_per_m / (2 * (len(ZONE_RAMP_RGB) - 1))])[0]
    halfway = (np.array(ZONE_RAMP_RGB[0]) + np.array(ZONE_RAMP_RGB[1])) / 2
    assert np.abs(quarter - halfway).max() <= 0.5
    # sequential: the more obstacles, the darker
    lum = _luminance(scale.rgb(np.linspace(0.0, scale.top_per_m, 50)))
    assert np.all(np.diff(lum) < 0)


def test_a_floor_still_on_the_prior_shows_it_mid_scale() -> None:
    grid = ZoneGrid.of_map(load_map("paper"))
    from sim.obstacle_model import ObstacleModel

    report = ZoneReport.from_json(obstacle_history(ObstacleModel.learn(grid, {}, []), "paper"))
    scale = ColourScale.of(report)
    assert not any(z.enough for z in report.zones)
    assert 0.2 < report.prior_rate_per_m / scale.top_per_m < 0.8
    tiles = zone_tiles(report, scale)
    assert len(np.unique(tiles.colours, axis=0)) == 1 and len(tiles.outlines) == 0


def test_each_tile_covers_its_zone_less_an_inset_flat_on_the_floor(report: ZoneReport) -> None:
    grid = ZoneGrid.of_map(load_map("paper"))
    scale = ColourScale.of(report)
    tiles = zone_tiles(report, scale)
    n = len(report.zones)
    assert tiles.positions.shape == (n, 3) and tiles.scales.shape == (n, 3)
    for z, centre, size in zip(report.zones, tiles.positions, tiles.scales, strict=True):
        zone = grid.zone(z.zone_id)
        assert grid.zone_at(centre[0], centre[1]) == z.zone_id
        assert centre[0] == pytest.approx((zone.x0 + zone.x1) / 2)
        assert centre[1] == pytest.approx((zone.y0 + zone.y1) / 2)
        assert centre[2] == pytest.approx(TILE_Z_M)
        assert size[0] == pytest.approx(zone.x1 - zone.x0 - 2 * TILE_INSET_M)
        assert size[1] == pytest.approx(zone.y1 - zone.y0 - 2 * TILE_INSET_M)
        assert size[2] == 1.0
    by_id = {z.zone_id: k for k, z in enumerate(report.zones)}
    busy, quiet = by_id[BUSY_ZONE], by_id[QUIET_ZONE]
    lum = _luminance(tiles.colours)
    assert lum[busy] == lum.min() and lum[quiet] == lum.max()
    assert tiles.opacities[busy] == tiles.opacities[quiet] == TILE_OPACITY[True]
    others = np.delete(tiles.opacities, [busy, quiet])
    assert np.all(others == TILE_OPACITY[False]) and TILE_OPACITY[False] < TILE_OPACITY[True]


def test_zones_with_enough_history_are_outlined_and_no_other(report: ZoneReport) -> None:
    grid = ZoneGrid.of_map(load_map("paper"))
    tiles = zone_tiles(report, ColourScale.of(report))
    assert tiles.outlines.shape == (8, 2, 3)  # four sides of each of the two zones
    outlined = {grid.zone_at(*seg.mean(axis=0)[:2]) for seg in tiles.outlines[:, :, :]}
    # each side's midpoint is just inside its zone
    assert outlined == {BUSY_ZONE, QUIET_ZONE}
    busy = grid.zone(BUSY_ZONE)
    around = [s for s in tiles.outlines if grid.zone_at(*s.mean(axis=0)[:2]) == BUSY_ZONE]
    corners = {(float(x), float(y)) for x, y, _ in np.concatenate(around)}
    i = TILE_INSET_M
    assert corners == {(busy.x0 + i, busy.y0 + i), (busy.x1 - i, busy.y0 + i),
                       (busy.x1 - i, busy.y1 - i), (busy.x0 + i, busy.y1 - i)}  # fmt: skip
    assert np.all(tiles.outlines[:, :, 2] > TILE_Z_M)


def test_the_legend_states_the_range_and_names_the_busiest_zone_first(
    report: ZoneReport,
) -> None:
    scale = ColourScale.of(report)
    text = legend_html(report, scale, True)
    assert 'data-zones="136"' in text and 'data-enough="2"' in text
    assert 'data-top-per-100m="5"' in text and "<span>0</span><span>5</span>" in text
    prior = f"({report.prior_rate_per_m * 100:.2f} / 100 m)"  # fitted to the zones' history
    assert "per 100 m" in text and prior in text  # the prior, as the faint tiles
    busiest = text[text.index('<ul class="ontime-zones-busiest">') :]
    assert busiest.index(BUSY_ZONE) < busiest.index("</li>")
    busy = next(z for z in report.zones if z.zone_id == BUSY_ZONE)
    assert 2.5 < busy.rate_per_m * 100 < 3.0  # 30 met in 1000 m, a little of the prior's pull
    assert f"{busy.rate_per_m * 100:.2f} / 100 m" in busiest and "30 met in 1000 m" in busiest
    assert "style=" not in text  # the look is in the stylesheet
    assert ".ontime-zone-ramp { background: linear-gradient(to right, rgb(255, 255, 204)" in (
        stylesheet()
    )
    assert "Off" in legend_html(report, scale, False)


def test_a_report_of_the_wrong_shape_is_refused_naming_what_is_wrong(
    history: dict[str, Any],
) -> None:
    with pytest.raises(ValueError, match="rate_per_m"):
        ZoneReport.from_json({**history, "zones": [{**history["zones"][0], "rate_per_m": None}]})
    with pytest.raises(ValueError, match="zones"):
        ZoneReport.from_json({k: v for k, v in history.items() if k != "zones"})
    flat = {**history["zones"][0], "x1": history["zones"][0]["x0"]}
    with pytest.raises(ValueError, match="no area"):
        ZoneReport.from_json({**history, "zones": [flat]})


class _History:
    """The service's history as the dashboard reads it; counts the obstacle reads."""

    def __init__(self, answer: Mapping[str, Any] | Exception) -> None:
        self.answer = answer
        self.reads = 0
        self.read = threading.Event()

    def lateness(self, since: datetime) -> Mapping[str, Any]:
        return {"since": since.isoformat(), "until": None, "robots": []}

    def obstacles(self) -> Mapping[str, Any]:
        self.reads += 1
        self.read.set()
        if isinstance(self.answer, Exception):
            raise self.answer
        return self.answer


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def _draw_until(layer: ZoneLayer, server: viser.ViserServer, condition: Any) -> None:
    deadline = time.monotonic() + WAIT_S
    while not condition():
        assert time.monotonic() < deadline, "the layer did not get there"
        layer.draw(server)
        time.sleep(0.01)


def test_the_layer_reads_the_history_only_when_on_and_draws_one_mesh(
    server: viser.ViserServer, history: dict[str, Any]
) -> None:
    source = _History(history)
    layer = ZoneLayer(source, period_s=3600.0)
    layer.build(server)
    for _ in range(3):
        layer.draw(server)
    assert source.reads == 0 and layer._tiles is None  # off: nothing read, nothing drawn
    layer.checkbox.value = True
    _draw_until(layer, server, lambda: layer._tiles is not None)
    assert source.reads == 1  # once when turned on, then once a period
    assert layer._tiles is not None and layer._tiles.visible
    assert layer._tiles.batched_positions.shape == (136, 3)
    assert layer._outlines is not None and layer._outlines.visible
    assert 'data-zones="136"' in layer._legend.content
    layer.checkbox.value = False
    layer.draw(server)
    assert not layer._tiles.visible and not layer._outlines.visible
    layer.checkbox.value = True
    _draw_until(layer, server, lambda: source.reads == 2 and not _reading(layer))
    layer.draw(server)
    assert layer._tiles.visible  # turned on again: read again at once, shown
    assert layer._drawn_version == 1  # the same report: the tiles were not sent again
    source.answer = {**history, "zones": history["zones"][:10]}
    layer.checkbox.value = False
    layer.draw(server)
    layer.checkbox.value = True  # read again
    _draw_until(layer, server, lambda: layer._drawn_version == 2)
    assert layer._tiles.batched_positions.shape == (10, 3)


def _reading(layer: ZoneLayer) -> bool:
    return layer._read.busy.is_set()


def test_a_failing_history_is_logged_and_the_layer_stays_empty(
    server: viser.ViserServer, caplog: pytest.LogCaptureFixture
) -> None:
    source = _History(RuntimeError("the database is locked"))
    layer = ZoneLayer(source, period_s=3600.0)
    layer.build(server)
    layer.checkbox.value = True
    with caplog.at_level(logging.ERROR, logger="web.zones"):
        _draw_until(
            layer,
            server,
            lambda: source.read.is_set() and "Could not read" in caplog.text,
        )
    layer.draw(server)
    assert layer.report is None and layer._tiles is None
    assert "Reading the obstacle history" in layer._legend.content


def test_without_a_history_the_box_is_disabled(server: viser.ViserServer) -> None:
    layer = ZoneLayer(None)
    layer.build(server)
    assert layer.checkbox.disabled


def test_the_layer_reads_a_history_that_knows_obstacles_and_the_header_any_history(
    history: dict[str, Any],
) -> None:
    from web.dashboard import Dashboard

    class LatenessOnly:
        def lateness(self, since: datetime) -> Mapping[str, Any]:
            return {"since": since.isoformat(), "until": None, "robots": []}

    both = _History(history)
    dash = Dashboard(None, history=both)
    assert dash.panel.history is both and dash.zones.history is both
    only = LatenessOnly()
    dash = Dashboard(None, history=only)
    assert dash.panel.history is only and dash.zones.history is None
