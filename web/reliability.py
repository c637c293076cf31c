"""The forecast's reliability diagram in the side panel: GET /history/forecast's bins as
points against the diagonal, with each bin's count and the Brier skill and p90 coverage,
read from the service's history on a thread of its own. The SVG is built without viser."""

from __future__ import annotations

import html
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any, Protocol, runtime_checkable

import viser

from web.background import BackgroundRead

log = logging.getLogger(__name__)

CALIBRATION_WINDOW = timedelta(days=7)  # the diagram judges the missions ended in this
CALIBRATION_PERIOD_S = 30.0  # [s] wall between two reads of the history
SIZE = 300  # [px] the SVG's width and height (viewBox units)
PAD_L, PAD_B, PAD_T, PAD_R = 34, 28, 16, 14  # [px] room for the axes and the labels at 1
PLOT_W, PLOT_H = SIZE - PAD_L - PAD_R, SIZE - PAD_T - PAD_B  # [px] the plot inside them
AT_STYLE = {  # how each forecast is drawn: label, colour, marker
    "submit": ("at submit", "#2563eb", "circle"),
    "start": ("at start", "#ea580c", "square"),
}


@runtime_checkable
class ForecastHistory(Protocol):
    """A history that also judges the forecasts (GET /history/forecast), from any thread."""

    def forecast_calibration(self, since: datetime) -> Mapping[str, Any]:
        """What GET /history/forecast?since=`since` answers, as JSON."""
        ...


@dataclass(frozen=True, slots=True)
class BinPoint:
    """One reliability bin with missions in it."""

    mean_p_late: float  # the bin's mean forecast P(late)
    late_share: float  # the share of its missions that ended late
    n: int


@dataclass(frozen=True, slots=True)
class Judged:
    """One forecast (at submit, at start) of the report."""

    at: str
    n: int
    brier_skill: float | None
    p90_coverage: float | None
    late_share: float | None
    mean_p_late: float | None
    points: tuple[BinPoint, ...]


@dataclass(frozen=True, slots=True)
class Calibration:
    """GET /history/forecast, read once at the boundary."""

    completed: int
    judged: tuple[Judged, ...]  # at submit, then at start

    @staticmethod
    def from_json(doc: Mapping[str, Any]) -> Calibration:
        """ValueError naming the field when `doc` is not the shape of GET /history/forecast."""
        completed = _int(doc, "completed", "the report")
        return Calibration(completed, tuple(_judged(doc, at) for at in AT_STYLE))


def _field(doc: Any, key: str, where: str) -> Any:
    if not isinstance(doc, Mapping) or key not in doc:
        raise ValueError(f"{where} has no {key!r} (GET /history/forecast)")
    return doc[key]


def _number(doc: Any, key: str, where: str, optional: bool = False) -> float | None:
    value = _field(doc, key, where)
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where}: {key} must be a finite number; got {value!r}")
    return float(value)


def _int(doc: Any, key: str, where: str) -> int:
    value = _number(doc, key, where)
    assert value is not None
    if value < 0 or value != int(value):
        raise ValueError(f"{where}: {key} must be a count; got {value!r}")
    return int(value)


def _judged(doc: Mapping[str, Any], at: str) -> Judged:
    where = f"at_{at}"
    part = _field(doc, where, "the report")
    bins = _field(part, "bins", where)
    if not isinstance(bins, list):
        raise ValueError(f"{where}: bins must be a list")
    points = []
    for k, b in enumerate(bins):
        n = _int(b, "n", f"{where} bin {k}")
        if n:
            p = _number(b, "mean_p_late", f"{where} bin {k}")
            late = _number(b, "late_share", f"{where} bin {k}")
            assert p is not None and late is not None
            points.append(BinPoint(p, late, n))
    return Judged(
        at,
        _int(part, "n", where),
        _number(part, "brier_skill", where, optional=True),
        _number(part, "p90_coverage", where, optional=True),
        _number(part, "late_share", where, optional=True),
        _number(part, "mean_p_late", where, optional=True),
        tuple(points),
    )


def _fmt(value: float | None, digits: int = 2) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def _marker(shape: str, x: float, y: float, r: float, colour: str, attrs: str) -> str:
    if shape == "square":
        return (
            f'<rect class="ontime-bin" x="{x - r:.1f}" y="{y - r:.1f}" width="{2 * r:.1f}" '
            f'height="{2 * r:.1f}" fill="{colour}" {attrs}/>'
        )
    return (
        f'<circle class="ontime-bin" cx="{x:.1f}" cy="{y:.1f}" r="{r:.1f}" fill="{colour}" '
        f"{attrs}/>"
    )


def _x_of(p: float) -> float:
    """[px] The plot's x of a forecast P(late), clipped to [0, 1]."""
    return PAD_L + PLOT_W * min(1.0, max(0.0, p))


def _y_of(p: float) -> float:
    """[px] The plot's y of an observed share late, clipped to [0, 1]."""
    return PAD_T + PLOT_H * (1.0 - min(1.0, max(0.0, p)))


def _frame() -> str:
    """The plot's grid with its ticks every 0.2, the diagonal and the axes' names."""
    parts = []
    for k in range(0, 11, 2):
        v = k / 10
        parts.append(
            f'<line class="ontime-grid" x1="{_x_of(v):.1f}" y1="{PAD_T}" x2="{_x_of(v):.1f}" '
            f'y2="{PAD_T + PLOT_H}"/><line class="ontime-grid" x1="{PAD_L}" y1="{_y_of(v):.1f}" '
            f'x2="{PAD_L + PLOT_W}" y2="{_y_of(v):.1f}"/>'
            f'<text class="ontime-tick" x="{_x_of(v):.1f}" y="{PAD_T + PLOT_H + 11}" '
            f'text-anchor="middle">{v:g}</text>'
            f'<text class="ontime-tick" x="{PAD_L - 4}" y="{_y_of(v) + 3:.1f}" '
            f'text-anchor="end">{v:g}</text>'
        )
    parts.append(
        f'<line class="ontime-diagonal" x1="{_x_of(0):.1f}" y1="{_y_of(0):.1f}" '
        f'x2="{_x_of(1):.1f}" y2="{_y_of(1):.1f}"/>'
        f'<text class="ontime-axis" x="{PAD_L + PLOT_W / 2:.1f}" y="{SIZE - 3}" '
        'text-anchor="middle">forecast P(late)</text>'
        f'<text class="ontime-axis" x="9" y="{PAD_T + PLOT_H / 2:.1f}" text-anchor="middle" '
        f'transform="rotate(-90 9 {PAD_T + PLOT_H / 2:.1f})">observed share late</text>'
    )
    return "".join(parts)


def _marks(report: Calibration) -> str:
    """Each forecast's bins as marks, their area growing with the bin's count, labelled."""
    most = max((pt.n for j in report.judged for pt in j.points), default=1)
    parts = []
    for j in report.judged:
        _, colour, shape = AT_STYLE[j.at]
        parts.append(f'<g class="ontime-reliability-{j.at}" data-at="{j.at}">')
        for pt in j.points:
            x, y = _x_of(pt.mean_p_late), _y_of(pt.late_share)
            r = 2.5 + 3.5 * math.sqrt(pt.n / most)  # the area grows with the count
            attrs = (
                f'data-n="{pt.n}" data-p="{pt.mean_p_late:.4f}" data-observed="{pt.late_share:.4f}"'
            )
            parts.append(_marker(shape, x, y, r, colour, attrs))
            dy = -r - 2 if j.at == "submit" else r + 8  # the two forecasts' labels apart
            parts.append(
                f'<text class="ontime-bin-n" x="{x:.1f}" y="{y + dy:.1f}" text-anchor="middle" '
                f'fill="{colour}">{pt.n}</text>'
            )
        parts.append("</g>")
    return "".join(parts)


def _figures(report: Calibration) -> str:
    """Each forecast's line of figures under the plot: judged, skill, coverage, shares."""
    return "".join(
        f'<div class="ontime-reliability-figures" data-at="{j.at}">'
        f'<span class="ontime-swatch" style="background: {AT_STYLE[j.at][1]}"></span>'
        f"<b>{AT_STYLE[j.at][0]}</b>: {j.n} judged · Brier skill <b>{_fmt(j.brier_skill)}</b>"
        f" · p90 coverage <b>{_fmt(j.p90_coverage)}</b>"
        f" · mean P(late) {_fmt(j.mean_p_late)}, share late {_fmt(j.late_share)}</div>"
        for j in report.judged
    )


def reliability_svg(report: Calibration | None, window: timedelta = CALIBRATION_WINDOW) -> str:
    """The diagram as inline SVG with its figures (HTML), or a line saying why there is none."""
    if report is None:
        return '<div class="ontime-muted">Reading the forecasts\' history…</div>'
    days = window.total_seconds() / 86400
    span = f"last {days:g} days" if days >= 1 else f"last {window.total_seconds() / 3600:g} h"
    if not any(j.n for j in report.judged):
        return (
            f'<div class="ontime-muted ontime-reliability" data-n-submit="0" data-n-start="0">'
            f"No completed mission with a forecast in the {span} yet.</div>"
        )
    plot = (
        f'<svg class="ontime-reliability-plot" viewBox="0 0 {SIZE} {SIZE}" width="100%" '
        'role="img" aria-label="Reliability: observed share late against forecast P(late)" '
        f'xmlns="http://www.w3.org/2000/svg">{_frame()}{_marks(report)}</svg>'
    )
    sub, start = report.judged
    attrs = (
        f'data-n-submit="{sub.n}" data-n-start="{start.n}" '
        f'data-skill-submit="{_fmt(sub.brier_skill, 4)}" '
        f'data-coverage-submit="{_fmt(sub.p90_coverage, 4)}" '
        f'data-points-submit="{len(sub.points)}" data-points-start="{len(start.points)}"'
    )
    return (
        f'<div class="ontime-reliability" {attrs}>{plot}'
        f'<div class="ontime-legend">{html.escape(span)}: {report.completed} completed; '
        "each mark a bin of 0.1 of P(late), with its count; on the dashed diagonal the "
        f"forecast is right</div>{_figures(report)}</div>"
    )


class ReliabilityPanel:
    """The folder with the diagram. `build(server)` once; `draw()` on the render thread sends
    the diagram when a new report came in. The history is read on a thread of its own,
    every `period_s`."""

    def __init__(
        self,
        history: ForecastHistory | None,
        period_s: float = CALIBRATION_PERIOD_S,
        window: timedelta = CALIBRATION_WINDOW,
    ) -> None:
        self.history = history
        self.window = window
        self._read: BackgroundRead[Calibration] = BackgroundRead(
            period_s,
            "ontime-dashboard-reliability",
            "Could not read the forecasts' history.",
            log,
        )
        self._html = ""
        self._drawn_version = 0  # of the report last drawn (0: none yet)
        self._handle: viser.GuiHtmlHandle | None = None

    def build(self, server: viser.ViserServer) -> None:
        if self.history is None:
            return  # a dashboard without the service's history: no folder
        with server.gui.add_folder("Forecast reliability", order=30):
            self._html = reliability_svg(None)
            self._handle = server.gui.add_html(self._html, order=31)

    def draw(self) -> None:
        if self._handle is None:
            return
        history, window = self.history, self.window
        if history is not None:
            self._read.maybe(
                lambda: Calibration.from_json(
                    history.forecast_calibration(datetime.now(UTC) - window)
                )
            )
        report, version = self._read.latest()
        if report is None or version == self._drawn_version:
            return  # nothing read yet, or drawn already
        self._drawn_version = version
        shown = reliability_svg(report, self.window)
        if shown != self._html:
            self._handle.content = self._html = shown
