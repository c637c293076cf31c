"""How well the stored forecasts matched the outcomes: Brier score and skill, reliability
bins and p90 coverage over the missions that ended in a window (GET /history/forecast)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime

from service.clock import iso_from_unix
from service.fleet.status import MissionStatus
from service.schemas.calibration import CalibrationPublic, ForecastCalibration, ReliabilityBin
from service.store import forecasts as forecasts_db
from service.store.forecasts import ForecastAt
from service.store.history import EndedWindow
from service.store.writer import Store
from service.util import unix_of
from sim.forecast import ON_TIME_TOLERANCE_S

BINS = 10  # reliability bins of P(late), each 0.1 wide
DIGITS = 4  # the figures are rounded to this many decimals


def bin_of(p_late: float, bins: int = BINS) -> int:
    """The reliability bin of a forecast P(late): [k / bins, (k + 1) / bins), 1 in the last
    (a P(late) of exactly 0.3 is in [0.3, 0.4), whatever its binary rounding)."""
    return min(max(math.floor(p_late * bins + 1e-9), 0), bins - 1)


def is_late(lateness_s: float) -> bool:
    """A mission is late when it ends more than ON_TIME_TOLERANCE_S after its deadline, as
    the forecast's P(late) counts its draws."""
    return lateness_s > ON_TIME_TOLERANCE_S


def within_p90(lateness_s: float, p90_s: float) -> bool:
    """Whether a lateness [s] is at or below the forecast's p90 [s]; a mission on time is
    within any p90 (its few hundredths of a second are not lateness)."""
    return lateness_s <= p90_s or not is_late(lateness_s)


@dataclass(frozen=True, slots=True)
class Bin:
    p_low: float
    p_high: float
    n: int
    mean_p_late: float | None  # None when n is 0
    late_share: float | None


@dataclass(frozen=True, slots=True)
class Calibration:
    """The figures of a set of forecasts against their outcomes (None: nothing judged)."""

    n: int
    late_share: float | None
    mean_p_late: float | None
    brier: float | None
    brier_climatology: float | None  # late_share * (1 - late_share)
    brier_skill: float | None  # 1 - brier / climatology; None when climatology is 0
    p90_coverage: float | None
    bins: tuple[Bin, ...]


@dataclass(slots=True)
class Tally:
    """Running sums over forecasts and their outcomes, one at a time (`add`), per bin: a
    window of any length is judged in constant memory."""

    bins: int = BINS
    _n: list[int] = field(default_factory=list)
    _p: list[float] = field(default_factory=list)  # sum of P(late)
    _late: list[int] = field(default_factory=list)
    _sq: list[float] = field(default_factory=list)  # sum of (P(late) - late)^2
    _covered: int = 0

    def __post_init__(self) -> None:
        self._n, self._late = [0] * self.bins, [0] * self.bins
        self._p, self._sq = [0.0] * self.bins, [0.0] * self.bins

    def add(self, p_late: float, lateness_p90_s: float, lateness_s: float) -> None:
        """One forecast (P(late), lateness p90 [s]) and the mission's final lateness [s]."""
        k = bin_of(p_late, self.bins)
        late = is_late(lateness_s)
        self._n[k] += 1
        self._p[k] += p_late
        self._late[k] += late
        self._sq[k] += (p_late - late) ** 2
        self._covered += within_p90(lateness_s, lateness_p90_s)

    def result(self, digits: int = DIGITS) -> Calibration:
        def r(x: float) -> float:
            return round(x, digits)

        bins = tuple(
            Bin(
                r(k / self.bins),
                r((k + 1) / self.bins),
                n,
                r(self._p[k] / n) if n else None,
                r(self._late[k] / n) if n else None,
            )
            for k, n in enumerate(self._n)
        )
        n = sum(self._n)
        if n == 0:
            return Calibration(0, None, None, None, None, None, None, bins)
        base = sum(self._late) / n
        brier = sum(self._sq) / n
        climatology = base * (1.0 - base)
        return Calibration(
            n=n,
            late_share=r(base),
            mean_p_late=r(sum(self._p) / n),
            brier=r(brier),
            brier_climatology=r(climatology),
            brier_skill=r(1.0 - brier / climatology) if climatology > 0 else None,
            p90_coverage=r(self._covered / n),
            bins=bins,
        )


def calibration_public(c: Calibration, completed: int) -> CalibrationPublic:
    return CalibrationPublic(
        n=c.n,
        without_forecast=max(0, completed - c.n),
        late_share=c.late_share,
        mean_p_late=c.mean_p_late,
        brier=c.brier,
        brier_climatology=c.brier_climatology,
        brier_skill=c.brier_skill,
        p90_coverage=c.p90_coverage,
        bins=[
            ReliabilityBin(
                p_low=b.p_low,
                p_high=b.p_high,
                n=b.n,
                mean_p_late=b.mean_p_late,
                late_share=b.late_share,
            )
            for b in c.bins
        ],
    )


def _tallies(
    conn: forecasts_db.Conn, window: EndedWindow
) -> tuple[dict[MissionStatus, int], dict[ForecastAt, Calibration]]:
    """On the store's thread: the window's missions by status, and the figures of each
    forecast, read row by row."""
    tallies = {at: Tally() for at in ForecastAt}
    for j in forecasts_db.judged(conn, window):
        tallies[j.at].add(j.p_late, j.lateness_p90_s, j.lateness_s)
    return forecasts_db.ended_by_status(conn, window), {at: t.result() for at, t in tallies.items()}


async def forecast_report(
    store: Store, robot_id: str | None, since: datetime | None, until: datetime | None
) -> ForecastCalibration:
    """GET /history/forecast: the forecasts at submit and at start of the missions that
    ended in [since, until) (of one robot, or all), judged against how they ended."""
    window = EndedWindow(
        robot_id,
        None if since is None else unix_of(since),
        None if until is None else unix_of(until),
    )
    by_status, figures = await store.call(lambda conn: _tallies(conn, window))
    completed = by_status.get(MissionStatus.COMPLETED, 0)
    return ForecastCalibration(
        since=None if window.since_unix is None else iso_from_unix(window.since_unix),
        until=None if window.until_unix is None else iso_from_unix(window.until_unix),
        ended=sum(by_status.values()),
        completed=completed,
        not_judged={
            s.value: by_status.get(s, 0)
            for s in (MissionStatus.CANCELLED, MissionStatus.FAILED, MissionStatus.INTERRUPTED)
        },
        at_submit=calibration_public(figures[ForecastAt.SUBMIT], completed),
        at_start=calibration_public(figures[ForecastAt.START], completed),
    )
