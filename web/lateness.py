"""The header's on-time figures: the missions the dashboard saw end, or the service's history
of them, summed over a window."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Literal

from service.alerts import ON_TIME_TOLERANCE_S


@dataclass(frozen=True, slots=True)
class EndedMission:
    """A mission the dashboard saw end: when (wall clock, UTC), on which robot, how late."""

    ended_at: datetime
    robot_id: str
    completed: bool
    lateness_s: float  # [s] 0 when on time


@dataclass(frozen=True, slots=True)
class LatenessSummary:
    """On-time share and mean lateness over the missions completed in a window."""

    completed: int
    on_time: int
    mean_lateness_s: float | None  # [s] over the completed missions
    source: Literal["history", "seen"]  # the service's history, or what the dashboard saw

    @property
    def on_time_pct(self) -> float | None:
        return 100.0 * self.on_time / self.completed if self.completed else None

    @staticmethod
    def from_ended(ended: Sequence[EndedMission], since: datetime) -> LatenessSummary:
        """The rule of GET /history/lateness: completed missions only; on time when at most
        ON_TIME_TOLERANCE_S late."""
        lat = [e.lateness_s for e in ended if e.completed and e.ended_at >= since]
        on_time = sum(1 for x in lat if x <= ON_TIME_TOLERANCE_S)
        mean = sum(lat) / len(lat) if lat else None
        return LatenessSummary(len(lat), on_time, mean, "seen")

    @staticmethod
    def from_report(report: Any) -> LatenessSummary | None:
        """From a GET /history/lateness answer (JSON): its per-robot counts summed, the mean
        weighted by completed missions. None if it holds no per-robot list it can read."""
        if not isinstance(report, Mapping):
            return None
        robots = report.get("robots")
        if not isinstance(robots, Sequence) or isinstance(robots, str):
            return None
        completed = on_time = 0
        total_s = 0.0
        for r in robots:
            if not isinstance(r, Mapping):
                continue
            n = r.get("completed")
            ok = r.get("on_time")
            if not isinstance(n, int) or not isinstance(ok, int) or n <= 0:
                continue
            completed += n
            on_time += ok
            mean_s = r.get("mean_lateness_s")
            if isinstance(mean_s, int | float) and math.isfinite(mean_s):
                total_s += n * mean_s
        mean = total_s / completed if completed else None
        return LatenessSummary(completed, on_time, mean, "history")
