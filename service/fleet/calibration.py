"""How well the stored forecasts matched the outcomes: Brier score and skill, reliability
bins and p90 coverage over the missions that ended in a window (GET /history/forecast)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from datetime import datetime

from service.clock import iso_from_unix
from service.fleet.status import MissionStatus
from service.schemas.calibration import CalibrationPublic, ForecastCalibration, ReliabilityBin
from service.store import forecasts as forecasts_db
from service.store.forecasts import BinSums, ForecastAt
from service.store.history import EndedWindow
from service.store.writer import Store
from service.util import unix_of
from sim.forecast import ON_TIME_TOLERANCE_S

BINS = 10  # reliability bins of P(late), each 0.1 wide
DIGITS = 4  # the figures are rounded to this many decimals
# A mission is late when it ends more than ON_TIME_TOLERANCE_S after its deadline, as the
# forecast's P(late) counts its draws; and within the forecast's p90 by sim.forecast's
# `within_p90` (at or below it, or on time: its hundredths of a second are not lateness),
# the rule of the benches too. The store sums by these rules in SQLite
# (service.store.forecasts.judged); tests/service/test_calibration.py holds its sum to
# `within_p90`.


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


def calibration(sums: Iterable[BinSums], bins: int = BINS, digits: int = DIGITS) -> Calibration:
    """The figures of the forecasts whose per-bin sums are `sums` (one moment's)."""

    def r(x: float) -> float:
        return round(x, digits)

    by_bin = {s.bin: s for s in sums}
    shown = []
    for k in range(bins):
        s = by_bin.get(k)
        n = s.n if s is not None else 0
        shown.append(
            Bin(
                r(k / bins),
                r((k + 1) / bins),
                n,
                r(s.p_late / n) if s is not None and n else None,
                r(s.late / n) if s is not None and n else None,
            )
        )
    n = sum(s.n for s in by_bin.values())
    if n == 0:
        return Calibration(0, None, None, None, None, None, None, tuple(shown))
    base = sum(s.late for s in by_bin.values()) / n
    brier = sum(s.squared for s in by_bin.values()) / n
    climatology = base * (1.0 - base)
    return Calibration(
        n=n,
        late_share=r(base),
        mean_p_late=r(sum(s.p_late for s in by_bin.values()) / n),
        brier=r(brier),
        brier_climatology=r(climatology),
        brier_skill=r(1.0 - brier / climatology) if climatology > 0 else None,
        p90_coverage=r(sum(s.within_p90 for s in by_bin.values()) / n),
        bins=tuple(shown),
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


def _figures(
    conn: forecasts_db.Conn, window: EndedWindow
) -> tuple[dict[MissionStatus, int], dict[ForecastAt, Calibration]]:
    """On the store's thread: the window's missions by status, and each moment's figures."""
    sums = forecasts_db.judged(conn, window, BINS, ON_TIME_TOLERANCE_S)
    return forecasts_db.ended_by_status(conn, window), {
        at: calibration(s for s in sums if s.at is at) for at in ForecastAt
    }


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
    by_status, figures = await store.call(lambda conn: _figures(conn, window))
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
