"""The zone layer: each zone of the fab's obstacle model as a tile on the floor, by its rate."""

from __future__ import annotations

import html
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from web.background import BackgroundRead
from web.panel import ObstacleHistory
from web.style import ZONE_RAMP_RGB, linear_rgb

log = logging.getLogger(__name__)

ZONE_PERIOD_S = 30.0  # [s] wall between two reads of the obstacle history while shown
TILE_Z_M = 0.01  # [m] above the floor's plane, below the paths (0.015) and trails (0.03)
TILE_INSET_M = 0.25  # [m] each side of a tile stays clear of the zone's edge: cells read apart
TILE_OPACITY = {True: 0.75, False: 0.35}  # a zone with enough history is the more solid
OUTLINE_RGB = (30, 41, 59)  # around the zones with enough history
OUTLINE_PX = 2.0
PER_M_SHOWN = 100.0  # the legend speaks of obstacles per 100 m travelled
BUSIEST_SHOWN = 3  # zones named in the legend, the highest rates first
_STEPS = (1.0, 2.0, 2.5, 5.0, 10.0)


@dataclass(frozen=True, slots=True)
class ZoneRate:
    """One zone of GET /history/obstacles, as the layer draws it."""

    zone_id: str
    x0: float  # [m] world frame, lower-left corner
    y0: float
    x1: float  # [m] upper-right corner
    y1: float
    rate_per_m: float  # [1/m] obstacles per metre travelled
    enough: bool  # its history outweighs the prior (else the tile shows mostly the prior)
    obstacles: int  # met there
    metres: float  # [m] travelled there
    blocking_p90_s: float | None  # [s]


@dataclass(frozen=True, slots=True)
class ZoneReport:
    """GET /history/obstacles, read once at the boundary."""

    map_name: str
    prior_rate_per_m: float  # [1/m] what a zone without history shows
    enough_weight: float
    zones: tuple[ZoneRate, ...]

    @staticmethod
    def from_json(doc: Mapping[str, Any]) -> ZoneReport:
        """ValueError naming the field when `doc` is not the shape of GET /history/obstacles."""
        zones_doc = _field(doc, "zones", "the report")
        if not isinstance(zones_doc, list):
            raise ValueError("the report's zones must be a list of zones")
        zones = tuple(_zone_rate(z, k) for k, z in enumerate(zones_doc))
        prior = _field(doc, "prior", "the report")
        return ZoneReport(
            str(doc.get("map", "")),
            _number(prior, "rate_per_m", "the report's prior"),
            _number(doc, "enough_weight", "the report"),
            zones,
        )


def _field(doc: Any, key: str, where: str) -> Any:
    if not isinstance(doc, Mapping) or key not in doc:
        raise ValueError(f"{where} has no {key!r} (GET /history/obstacles)")
    return doc[key]


def _number(doc: Any, key: str, where: str) -> float:
    value = _field(doc, key, where)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where}: {key} must be a finite number; got {value!r}")
    return float(value)


def _zone_rate(z: Any, k: int) -> ZoneRate:
    where = f"zone {k} ({z.get('id') if isinstance(z, Mapping) else z!r})"
    p90 = z.get("blocking_p90_s") if isinstance(z, Mapping) else None
    rate = ZoneRate(
        str(_field(z, "id", where)),
        _number(z, "x0", where), _number(z, "y0", where),
        _number(z, "x1", where), _number(z, "y1", where),
        _number(z, "rate_per_m", where),
        bool(_field(z, "enough", where)),
        int(_number(z, "obstacles", where)),
        _number(z, "metres", where),
        None if p90 is None else _number(z, "blocking_p90_s", where),
    )  # fmt: skip
    if not (rate.x1 > rate.x0 and rate.y1 > rate.y0):
        raise ValueError(f"{where} has no area: ({rate.x0}, {rate.y0}, {rate.x1}, {rate.y1})")
    if rate.rate_per_m < 0:
        raise ValueError(f"{where}: rate_per_m must be >= 0; got {rate.rate_per_m}")
    return rate


def nice_ceiling(x: float) -> float:
    """The smallest of 1, 2, 2.5, 5 times a power of ten that is >= x (x > 0)."""
    exponent = math.floor(math.log10(x))
    for step in _STEPS:
        top = step * 10.0**exponent
        if top >= x * (1 - 1e-12):
            return top
    return 10.0 ** (exponent + 1)  # pragma: no cover - the last step is 10


@dataclass(frozen=True, slots=True)
class ColourScale:
    """A sequential scale: 0 obstacles per metre at the ramp's first colour, `top_per_m` and
    above at its last, linear in between."""

    top_per_m: float  # [1/m]
    ramp: tuple[tuple[int, int, int], ...] = ZONE_RAMP_RGB

    @staticmethod
    def of(report: ZoneReport) -> ColourScale:
        """Up to a round number over the highest rate (and the prior's, so that a floor still
        on the prior shows it mid-scale rather than at the top)."""
        highest = max([z.rate_per_m for z in report.zones] + [report.prior_rate_per_m])
        return ColourScale(nice_ceiling(highest) if highest > 0 else 1.0 / PER_M_SHOWN)

    def rgb(self, rate_per_m: Sequence[float] | np.ndarray) -> np.ndarray:
        """(N, 3) uint8 sRGB of N rates [1/m]."""
        u = np.clip(np.asarray(rate_per_m, dtype=float) / self.top_per_m, 0.0, 1.0)
        stops = np.asarray(self.ramp, dtype=float)
        at = np.linspace(0.0, 1.0, len(stops))
        channels = [np.interp(u, at, stops[:, c]) for c in range(3)]
        out: np.ndarray = np.rint(np.stack(channels, axis=-1)).astype(np.uint8).reshape(-1, 3)
        return out


@dataclass(frozen=True, slots=True)
class ZoneTiles:
    """The tiles of a report as one batched mesh of a unit square, and the outlines."""

    positions: np.ndarray  # [m] (N, 3) tile centres, world frame
    scales: np.ndarray  # [m] (N, 3) tile sizes along x, y (and 1 along z)
    colours: np.ndarray  # (N, 3) uint8 sRGB
    opacities: np.ndarray  # (N,)
    outlines: np.ndarray  # [m] (4 M, 2, 3) segments around the M zones with enough history


UNIT_SQUARE_VERTICES = np.array(
    [[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.5, 0.5, 0.0], [-0.5, 0.5, 0.0]], dtype=np.float32
)
UNIT_SQUARE_FACES = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)  # facing +z


def zone_tiles(report: ZoneReport, scale: ColourScale) -> ZoneTiles:
    zones = report.zones
    n = len(zones)
    lo = np.array([[z.x0, z.y0] for z in zones], dtype=float).reshape(n, 2)
    hi = np.array([[z.x1, z.y1] for z in zones], dtype=float).reshape(n, 2)
    # a zone cut thin by the map's edge keeps at least a sliver
    inset = np.minimum(TILE_INSET_M, 0.25 * (hi - lo))
    lo_in, hi_in = lo + inset, hi - inset
    positions = np.c_[(lo_in + hi_in) / 2, np.full(n, TILE_Z_M)]
    scales = np.c_[hi_in - lo_in, np.ones(n)]
    enough = np.array([z.enough for z in zones], dtype=bool)
    opacities = np.where(enough, TILE_OPACITY[True], TILE_OPACITY[False]).astype(np.float32)
    z = TILE_Z_M + 0.002
    segments = []
    for (x0, y0), (x1, y1) in zip(lo_in[enough], hi_in[enough], strict=True):
        corners = [(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)]
        segments += [(corners[k], corners[(k + 1) % 4]) for k in range(4)]
    return ZoneTiles(
        positions=positions,
        scales=scales,
        colours=scale.rgb([zn.rate_per_m for zn in zones]),
        opacities=opacities,
        outlines=np.array(segments, dtype=np.float32).reshape(-1, 2, 3),
    )


def legend_html(report: ZoneReport | None, scale: ColourScale | None, shown: bool) -> str:
    """The layer's legend: the colour scale with its range, what the outline means, the
    busiest zones. The gradient is the class .ontime-zone-ramp (web/style.py)."""
    if not shown:
        return '<div class="ontime-muted">Off: tick the box to colour the floor by zone.</div>'
    if report is None or scale is None:
        return '<div class="ontime-muted">Reading the obstacle history…</div>'
    top = scale.top_per_m * PER_M_SHOWN
    prior = report.prior_rate_per_m * PER_M_SHOWN
    n_enough = sum(1 for z in report.zones if z.enough)
    busiest = sorted(report.zones, key=lambda z: (-z.rate_per_m, z.zone_id))[:BUSIEST_SHOWN]
    items = "".join(
        f"<li><b>{html.escape(z.zone_id)}</b> {z.rate_per_m * PER_M_SHOWN:.2f} / 100 m"
        + (f", p90 blocked {z.blocking_p90_s:.0f} s" if z.blocking_p90_s is not None else "")
        + (f" · {z.obstacles} met in {z.metres:.0f} m" if z.enough else " · prior")
        + "</li>"
        for z in busiest
    )
    return (
        f'<div class="ontime-legend ontime-zone-legend" data-zones="{len(report.zones)}"'
        f' data-enough="{n_enough}" data-top-per-100m="{top:g}">'
        "obstacles per 100 m travelled"
        '<div class="ontime-zone-ramp"></div>'
        f'<div class="ontime-zone-scale"><span>0</span><span>{top:g}</span></div>'
        f"<div>outlined, solid: enough history ({n_enough} of {len(report.zones)} zones);"
        f" faint: still on the prior ({prior:.2f} / 100 m)</div>"
        f'<ul class="ontime-zones-busiest">{items}</ul></div>'
    )


class ZoneLayer:
    """The checkbox, the legend and the tiles. `build(server)` once; `draw(server)` on the
    render thread does nothing until a new report came in. The history is read on a thread of
    its own, every `period_s` while the layer is on and as soon as it is turned on."""

    def __init__(self, history: ObstacleHistory | None, period_s: float = ZONE_PERIOD_S) -> None:
        self.history = history
        self._read: BackgroundRead[ZoneReport] = BackgroundRead(
            period_s, "ontime-dashboard-zones", "Could not read the obstacle history.", log
        )
        self._drawn_version = 0
        self._tiles: viser.BatchedMeshHandle | None = None
        self._outlines: viser.LineSegmentsHandle | None = None
        self._shown_drawn = False
        self._legend_html = ""
        self._legend_drawn: tuple[int, bool] | None = None  # (report version, shown)

    def build(self, server: viser.ViserServer) -> None:
        gui = server.gui
        with gui.add_folder("Obstacle history", order=45):
            self.checkbox = gui.add_checkbox(
                "Colour zones by obstacle rate", False, order=46,
                disabled=self.history is None,
                hint="Each zone of the floor, by the obstacles met there per metre travelled.",
            )  # fmt: skip
            self._legend = gui.add_html(legend_html(None, None, False), order=47)

        @self.checkbox.on_update
        def _(_: Any) -> None:
            if self.checkbox.value:
                self._read.again()  # read now, not at the next period

    @property
    def report(self) -> ZoneReport | None:
        return self._read.latest()[0]

    def draw(self, server: viser.ViserServer) -> None:
        shown = bool(self.checkbox.value)
        history = self.history
        if shown and history is not None:
            self._read.maybe(lambda: ZoneReport.from_json(history.obstacles()))
        report, version = self._read.latest()
        if version != self._drawn_version and report is not None:
            self._drawn_version = version
            self._redraw(server, report)
        if shown != self._shown_drawn:
            self._shown_drawn = shown
            for handle in (self._tiles, self._outlines):
                if handle is not None:
                    handle.visible = shown
        if (version, shown) != self._legend_drawn:
            self._legend_drawn = (version, shown)
            scale = ColourScale.of(report) if report is not None else None
            legend = legend_html(report, scale, shown)
            if legend != self._legend_html:
                self._legend.content = self._legend_html = legend

    def _redraw(self, server: viser.ViserServer, report: ZoneReport) -> None:
        for handle in (self._tiles, self._outlines):
            if handle is not None:
                handle.remove()
        self._tiles = self._outlines = None
        if not report.zones:
            return
        tiles = zone_tiles(report, ColourScale.of(report))
        n = len(report.zones)
        # three.js takes a batched mesh's colours as linear, as it does a line's
        colours = np.array([linear_rgb((int(r), int(g), int(b))) for r, g, b in tiles.colours])
        visible = bool(self.checkbox.value)
        self._tiles = server.scene.add_batched_meshes_simple(
            "/zones/tiles", UNIT_SQUARE_VERTICES, UNIT_SQUARE_FACES,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            batched_positions=tiles.positions, batched_scales=tiles.scales,
            batched_colors=colours.astype(np.uint8), batched_opacities=tiles.opacities, opacity=1.0,
            side="double", flat_shading=True, cast_shadow=False, receive_shadow=False,
            lod="off", visible=visible,
        )  # fmt: skip
        if len(tiles.outlines):
            self._outlines = server.scene.add_line_segments(
                "/zones/outlines", tiles.outlines, linear_rgb(OUTLINE_RGB),
                thickness=OUTLINE_PX, thickness_units="screen", visible=visible,
            )  # fmt: skip
        self._shown_drawn = visible
