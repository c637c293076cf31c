"""The selected robot's uPlot charts: v(t) (the paper's Fig. 5) and margin(t) (Fig. 7).

uPlot wants one x array shared by every series. viser sends float arrays, so a gap is NaN;
uPlot then skips the point but joins its neighbours, and cannot range an axis that holds NaN.
So every series here is NaN only before and after its own span, and every plot comes with an
explicit y range.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import viser
import viser.uplot as uplot

from web.track import ProfilePiece, RobotTrack

MAX_POINTS = 1_500  # samples of a measured series sent to a plot
RETIRE_AFTER_S = 30.0  # [s] a replaced chart stays (hidden) this long before it is removed
V_COLORS = {"planned": "#64748b", "reconfigured": "#f97316", "measured": "#2563eb"}


@dataclass(frozen=True, slots=True)
class Series:
    """Arrays for one uPlot chart: `x` shape (K,), each of `ys` shape (K,), with labels."""

    x: np.ndarray
    ys: tuple[np.ndarray, ...]
    labels: tuple[str, ...]

    @property
    def data(self) -> tuple[np.ndarray, ...]:
        return (self.x, *self.ys)

    def finite_range(self) -> tuple[float, float]:
        """The least and the greatest finite value of the ys ((0, 0) if there is none)."""
        finite = [y[np.isfinite(y)] for y in self.ys]
        values = np.concatenate(finite) if finite else np.zeros(0)
        return (float(values.min()), float(values.max())) if values.size else (0.0, 0.0)


def _stride(n: int, limit: int = MAX_POINTS) -> int:
    return max(1, -(-n // limit))


def _on_grid(grid: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v(t) sampled on `grid`, NaN outside [t[0], t[-1]]."""
    out = np.full(grid.shape, np.nan)
    if t.size == 0:
        return out
    inside = (grid >= t[0]) & (grid <= t[-1])
    out[inside] = np.interp(grid[inside], t, v)
    return out


def _merged(pieces: list[ProfilePiece]) -> ProfilePiece | None:
    if not pieces:
        return None
    return ProfilePiece(
        np.concatenate([p.t_s for p in pieces]), np.concatenate([p.v_mps for p in pieces])
    )


def velocity_series(track: RobotTrack) -> Series:
    """v(t) [m/s] over mission time [s]: planned, reconfigured, measured."""
    hist_t = np.asarray(track.hist_t_s, dtype=np.float64)
    hist_v = np.asarray(track.hist_speed_mps, dtype=np.float64)
    step = _stride(hist_t.size)
    planned = _merged(track.planned)
    parts = [hist_t[::step]]
    if planned is not None:
        parts.append(planned.t_s)
    parts.extend(p.t_s for p in track.reconfigured)
    grid = np.unique(np.concatenate(parts)) if parts else np.zeros(0)

    ys: list[np.ndarray] = []
    labels: list[str] = []
    ys.append(
        _on_grid(grid, planned.t_s, planned.v_mps) if planned else np.full(grid.shape, np.nan)
    )
    labels.append("planned")
    # Always there (all NaN until a re-plan): a chart whose series change must be made anew.
    ys.append(_latest_on_grid(grid, track.reconfigured))
    labels.append("reconfigured")
    ys.append(_measured_on_grid(grid, hist_t, hist_v))
    labels.append("measured")
    return Series(grid, tuple(ys), tuple(labels))


def _latest_on_grid(grid: np.ndarray, pieces: list[ProfilePiece]) -> np.ndarray:
    """The reconfigured reference: at each time, the latest re-plan that covers it.

    Each re-plan runs from its own start to the end of the mission, so the pieces chain
    into one line, as in the paper's Fig. 5."""
    out = np.full(grid.shape, np.nan)
    for piece in pieces:  # oldest first: a later re-plan overwrites from its start on
        inside = (grid >= piece.t_s[0]) & (grid <= piece.t_s[-1])
        out[inside] = np.interp(grid[inside], piece.t_s, piece.v_mps)
    return out


def _measured_on_grid(grid: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    keep = np.isfinite(v)
    return _on_grid(grid, t[keep], v[keep])


def margin_series(track: RobotTrack) -> Series:
    """margin(t) [s] over mission time [s], with the zero line that it must stay above."""
    t = np.asarray(track.hist_t_s, dtype=np.float64)
    m = np.asarray(track.hist_margin_s, dtype=np.float64)
    step = _stride(t.size)
    t, m = t[::step], m[::step]
    if track.hist_t_s and t[-1] != track.hist_t_s[-1]:  # always end at the latest sample
        t = np.append(t, track.hist_t_s[-1])
        m = np.append(m, track.hist_margin_s[-1])
    zero = np.zeros(t.shape)
    return Series(t, (m, zero), ("margin", "deadline"))


# -- the charts in a browser's panel -----------------------------------------------------


@dataclass(slots=True)
class Chart:
    """One uPlot chart: its handle, its fixed y range, the robot it shows."""

    handle: viser.GuiUplotHandle
    y_range: tuple[float, float]
    key: str


@dataclass(frozen=True, slots=True)
class ChartKind:
    """What a chart shows and how its fixed y range is chosen from its data."""

    title: str
    series: tuple[uplot.Series, ...]  # the x axis, then one per y
    order: int  # its place in the panel
    roomy_range: Callable[[float, float], tuple[float, float]]  # (lo, hi) -> y range

    def add(
        self, gui: viser.GuiApi, y_range: tuple[float, float], data: tuple[np.ndarray, ...]
    ) -> viser.GuiUplotHandle:
        return gui.add_uplot(
            data,
            self.series,
            title=self.title,
            scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(range=y_range)},
            legend=uplot.Legend(show=True),
            aspect=2.0,
            order=self.order,
        )


@dataclass(slots=True)
class RobotCharts:
    """One browser's v(t) and margin(t) charts of the robot it selected."""

    v: Chart | None = None
    m: Chart | None = None
    drawn: tuple[str, int] = ("", -1)  # (robot, series version) on the charts
    retired: list[tuple[float, viser.GuiUplotHandle]] = field(default_factory=list)

    def draw(self, gui: viser.GuiApi, key: str, v: Series, m: Series, now: float) -> None:
        """Show `v` and `m` for robot `key` (call inside the client's atomic() and folder)."""
        self.v = self._update(gui, self.v, key, v, VELOCITY, now)
        self.m = self._update(gui, self.m, key, m, MARGIN, now)

    def remove_retired(self, now: float) -> None:
        for retired_at, handle in list(self.retired):
            if now - retired_at > RETIRE_AFTER_S:
                handle.remove()
                self.retired.remove((retired_at, handle))

    def _update(
        self,
        gui: viser.GuiApi,
        chart: Chart | None,
        key: str,
        series: Series,
        kind: ChartKind,
        now: float,
    ) -> Chart:
        """Update a chart's data; make it anew for another robot, or when its data outgrow its
        y range. uPlot keeps growing with new data but stops once its scales or
        series change, so those are fixed per chart, with room to spare."""
        lo, hi = series.finite_range()
        fits = chart is not None and chart.y_range[0] <= lo and hi <= chart.y_range[1]
        if chart is not None and chart.key == key and fits:
            chart.handle.data = series.data
            return chart
        y_range = kind.roomy_range(lo, hi)
        if chart is not None:
            if chart.key == key:
                y_range = _union(y_range, chart.y_range)
            # Removed later, not now: viser drops a chart's creation still waiting for a
            # lagging browser when it is removed, but not its data updates, which the
            # browser then reports as errors.
            chart.handle.visible = False
            self.retired.append((now, chart.handle))
        return Chart(kind.add(gui, y_range, series.data), y_range, key)


def _roomy_v_range(lo: float, hi: float) -> tuple[float, float]:
    """From 0 to well above the top: a re-plan at the max limits goes ~1.5x the planned."""
    return (min(0.0, _nice((lo, lo), 0.5)[0]), _nice((0.0, max(1.0, 1.45 * hi)), 0.5)[1])


def _roomy_m_range(lo: float, hi: float) -> tuple[float, float]:
    """Room below zero for the delays to come, and above the margin at the start."""
    top = max(10.0, 1.1 * hi)
    bottom = min(-10.0, -0.5 * top, 1.2 * lo)
    return _nice((bottom, top), 5.0)


VELOCITY = ChartKind(
    title="v(t) [m/s]: planned, reconfigured, measured",
    series=(
        uplot.Series(label="t [s]"),
        uplot.Series(label="planned", stroke=V_COLORS["planned"], width=2, dash=(6, 4)),
        uplot.Series(label="reconfigured", stroke=V_COLORS["reconfigured"], width=2),
        uplot.Series(label="measured", stroke=V_COLORS["measured"], width=1.5),
    ),
    order=23,
    roomy_range=_roomy_v_range,
)
MARGIN = ChartKind(
    title="margin(t) [s]",
    series=(
        uplot.Series(label="t [s]"),
        uplot.Series(label="margin", stroke="#16a34a", width=2),
        uplot.Series(label="deadline", stroke="#dc2626", width=1, dash=(4, 4)),
    ),
    order=24,
    roomy_range=_roomy_m_range,
)


def _union(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    return (min(a[0], b[0]), max(a[1], b[1]))


def _nice(y_range: tuple[float, float], step: float) -> tuple[float, float]:
    """The range widened to multiples of `step`, so that it rarely changes."""
    lo, hi = y_range
    return (math.floor(lo / step) * step, math.ceil(hi / step) * step)
