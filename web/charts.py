"""The selected robot's plots as uPlot arrays: v(t) (the paper's Fig. 5), margin(t) (Fig. 7).

uPlot wants one x array shared by every series. viser sends float arrays, so a gap is NaN;
uPlot then skips the point but joins its neighbours, and cannot range an axis that holds NaN.
So every series here is NaN only before and after its own span, and every plot comes with an
explicit y range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from web.state import ProfilePiece, RobotTrack

MAX_POINTS = 1_500  # samples of a measured series sent to a plot


@dataclass(frozen=True, slots=True)
class Series:
    """Arrays for one uPlot chart: `x` shape (K,), each of `ys` shape (K,), with labels."""

    x: np.ndarray
    ys: tuple[np.ndarray, ...]
    labels: tuple[str, ...]
    y_range: tuple[float, float]

    @property
    def data(self) -> tuple[np.ndarray, ...]:
        return (self.x, *self.ys)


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
    return Series(grid, tuple(ys), tuple(labels), _range(ys, floor=0.0, least=1.0))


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
    return Series(t, (m, zero), ("margin", "deadline"), _range([m, zero], least=1.0))


def _range(
    ys: list[np.ndarray], floor: float | None = None, least: float = 1.0
) -> tuple[float, float]:
    """A y range holding every finite value with 10 % head room, at least `least` tall."""
    finite = [y[np.isfinite(y)] for y in ys]
    values = np.concatenate(finite) if finite else np.zeros(0)
    if values.size == 0:
        lo, hi = (floor if floor is not None else 0.0), least
    else:
        lo, hi = float(values.min()), float(values.max())
        if floor is not None:
            lo = min(lo, floor)
        pad = 0.1 * max(hi - lo, least)
        lo, hi = (lo if floor is not None and lo == floor else lo - pad), hi + pad
    if hi - lo < least:
        hi = lo + least
    return (lo, hi)
