"""The forecast of a robot's schedule: its running mission from where it is, then each
queued one behind the draws of the one ahead of it, sample by sample.

Each mission's draws are seeded by a key of its own, fixed at submit (the same state
gives the same forecast); a
mission's start in draw k is when the mission ahead of it ended in draw k (or its
`start_at`), so a mission behind a risky one is itself at risk.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from service.store.records import EventRecord
from service.workers.protocol import TelemetrySample
from sim.causes import Cause
from sim.fabmap import FabMap
from sim.forecast import Blocked, Forecast, Progress, forecast
from sim.obstacle_model import ObstacleModel
from sim.planning import MissionPlan
from sim.types import Action


def seed_of(key: str) -> int:
    """The draws' seed of a mission's key, the same in every process."""
    return zlib.crc32(key.encode())


@dataclass(frozen=True, slots=True)
class Step:
    """One mission of a robot's schedule, as the forecast takes it."""

    mission_id: str  # "" for a mission not yet queued
    key: str  # what seeds its draws (`seed_of`)
    plan: MissionPlan  # mission time 0: its planned start
    deadline_world_s: float
    zero_world_s: float  # [s] world time of its mission time 0: started, or predicted start
    not_before_world_s: float | None = None  # start_at
    progress: Progress | None = None  # under way: only what remains is forecast


def progress_of(plan: MissionPlan, tel: TelemetrySample | None, tau_s: float) -> Progress:
    """Where a running mission is, from its robot's latest sample: the leg it reports, the
    robot's place projected on that leg, its speed."""
    if tel is None or tel.leg is None or tel.t_s is None or not math.isfinite(tel.t_s):
        return Progress(0, 0.0, 0.0, max(0.0, tau_s))
    i = min(max(tel.leg - 1, 0), len(plan.legs) - 1)
    leg = plan.legs[i]
    along = (tel.x - leg.start.x) * math.cos(leg.heading_rad) + (tel.y - leg.start.y) * math.sin(
        leg.heading_rad
    )
    s_m = min(max(along, 0.0), leg.distance_m)
    v = tel.speed_mps if math.isfinite(tel.speed_mps) else 0.0
    return Progress(i, s_m, max(0.0, v), max(0.0, tel.t_s))


DECISIONS: tuple[Action, ...] = ("wait", "bypass_left", "bypass_right")
"""What a robot decides at rest before an obstacle (`obstacle_action`)."""


def blocked_of(plan: MissionPlan, progress: Progress, events: Sequence[EventRecord]) -> Progress:
    """`progress` with the obstacle its robot deals with now, from the mission's obstacle
    events: the last one detected and not yet cleared, on the leg under way, and what the
    robot decided about it (a robot met on the way is traffic, whose blocking time is not
    the obstacles' law: left out)."""
    seen: EventRecord | None = None
    action: object = None
    for e in events:
        if e.kind == "obstacle_detected":
            seen, action = e, None
        elif e.kind == "obstacle_action" and seen is not None:
            action = e.data.get("action")
        elif e.kind == "obstacle_cleared":
            seen, action = None, None
    if seen is None or seen.t_s is None or action not in (None, *DECISIONS):
        return progress
    d = seen.data
    cause, leg = d.get("cause"), d.get("leg")
    met = Cause.parse(cause) if isinstance(cause, str) else None
    if met is not None and met.robot_id is not None:
        return progress
    x, y, v = d.get("x"), d.get("y"), d.get("speed_mps")
    if leg != progress.leg + 1 or not all(isinstance(c, int | float) for c in (x, y, v)):
        return progress
    assert isinstance(x, int | float) and isinstance(y, int | float) and isinstance(v, int | float)
    if not all(math.isfinite(c) for c in (x, y, v, seen.t_s)):
        return progress
    lp = plan.legs[progress.leg]
    along = (x - lp.start.x) * math.cos(lp.heading_rad) + (y - lp.start.y) * math.sin(
        lp.heading_rad
    )
    s_m = min(max(along, 0.0), lp.distance_m)
    decided = next((a for a in DECISIONS if a == action), None)
    blocked = Blocked(seen.t_s, s_m, max(float(v), 0.0), float(x), float(y), decided)
    return replace(progress, blocked=blocked)


def forecast_chain(
    fab_map: FabMap,
    model: ObstacleModel,
    samples: int,
    free_world_s: float | np.ndarray,
    steps: Sequence[Step],
) -> tuple[list[Forecast], list[float]]:
    """The forecast of each step in turn, the robot free from `free_world_s` (one time, or
    one per draw) for the first one that has not started; and the wall time [s] each took.

    A pure function of its arguments: run here or in a pool's process, the same draws."""
    free = np.broadcast_to(np.asarray(free_world_s, dtype=float), (samples,))
    out = []
    took = []
    for st in steps:
        began = time.perf_counter()
        deadline_s = st.deadline_world_s - st.zero_world_s
        if st.progress is not None:
            f = forecast(
                st.plan,
                fab_map,
                model,
                deadline_s=deadline_s,
                progress=st.progress,
                samples=samples,
                seed=seed_of(st.key),
            )
        else:
            start = free
            if st.not_before_world_s is not None:
                start = np.maximum(free, st.not_before_world_s)
            f = forecast(
                st.plan,
                fab_map,
                model,
                deadline_s=deadline_s,
                start_delay_s=start - st.zero_world_s,
                samples=samples,
                seed=seed_of(st.key),
            )
        took.append(time.perf_counter() - began)
        free = st.zero_world_s + f.end_s
        out.append(f)
    return out, took


@dataclass(frozen=True, slots=True)
class ChainJob:
    """One robot's schedule to forecast: free from `free_world_s`, then `steps` in turn."""

    free_world_s: float | np.ndarray  # [s] world time, one or one per draw
    steps: Sequence[Step]


class ChainRunner(Protocol):
    """Where schedule forecasts run: `ForecastPool` (processes) or none (this thread)."""

    def run(
        self, model: ObstacleModel, samples: int, jobs: Sequence[ChainJob]
    ) -> Awaitable[list[tuple[list[Forecast], list[float]]]]: ...


class Forecaster:
    """Forecasts on the fab's map with the obstacle model of the moment: in this thread
    (no `runner`: a clock moved by hand stays reproducible), or in a pool's processes,
    awaited (the event loop goes on meanwhile)."""

    def __init__(
        self,
        fab_map: FabMap,
        model: Callable[[], ObstacleModel],
        samples: int,
        timed: Callable[[float], None] | None = None,
        runner: ChainRunner | None = None,
    ) -> None:
        self.fab_map = fab_map
        self._model = model
        self.samples = samples
        self._timed = timed  # told the wall time of each mission's forecast (/metrics)
        self.runner = runner

    @property
    def pooled(self) -> bool:
        """Whether the forecasts run elsewhere (awaiting one lets the loop go on)."""
        return self.runner is not None

    def chain(self, free_world_s: float | np.ndarray, steps: Sequence[Step]) -> list[Forecast]:
        """The forecast of each step in turn, in this thread (`forecast_chain`)."""
        out, took = forecast_chain(self.fab_map, self._model(), self.samples, free_world_s, steps)
        self._time(took)
        return out

    async def chains(self, jobs: Sequence[ChainJob]) -> list[list[Forecast]]:
        """The forecasts of each job, in order: in the pool when there is one, else here
        (with no suspension: the caller's turn of the loop is not given up)."""
        if self.runner is None:
            return [self.chain(j.free_world_s, j.steps) for j in jobs]
        done = await self.runner.run(self._model(), self.samples, jobs)
        out = []
        for forecasts, took in done:
            self._time(took)
            out.append(forecasts)
        return out

    def _time(self, took: Sequence[float]) -> None:
        if self._timed is not None:
            for t in took:
                self._timed(t)
