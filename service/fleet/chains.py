"""Each robot's schedule forecast, reused while its schedule and the obstacle model stay."""

from __future__ import annotations

from dataclasses import dataclass

from service.clock import Clock
from service.fleet.forecasts import Forecaster, Step, free_after, progress_of
from service.fleet.robots import Robots
from service.fleet.state import MissionState, RobotState
from service.fleet.timetable import Timetable
from service.fleet.zonehistory import ZoneHistory
from service.util import body_hash
from sim.forecast import Forecast

CHAIN_TTL_S = 2.0  # [s] wall: a robot's schedule forecast is reused this long, if unchanged


@dataclass(frozen=True, slots=True)
class _StepSig:
    """What one step's forecast depends on."""

    key: str
    zero_world_s: float
    deadline_world_s: float
    not_before_world_s: float | None
    queued: bool  # not started: no progress of its own

    @classmethod
    def of(cls, st: Step) -> _StepSig:
        return cls(
            st.key, st.zero_world_s, st.deadline_world_s, st.not_before_world_s,
            st.progress is None,
        )  # fmt: skip


@dataclass(frozen=True, slots=True)
class _Chain:
    """A robot's schedule as last forecast."""

    since: float  # [s] unix: when its first forecast was made
    version: int  # of the obstacle model
    sigs: list[_StepSig]  # what each step's forecast depends on, in order
    forecasts: list[Forecast]


@dataclass(frozen=True, slots=True)
class ChainForecast:
    """A robot's schedule and the forecast of each of its steps, in order."""

    now_world_s: float  # [s] when the schedule was taken
    steps: list[Step]
    forecasts: list[Forecast]  # one per step


class Chains:
    """The forecasts of every robot's schedule: its running mission, then its queue."""

    def __init__(
        self,
        clock: Clock,
        live: dict[str, MissionState],
        robots: Robots,
        zones: ZoneHistory,
        timetable: Timetable,
        forecaster: Forecaster,
    ) -> None:
        self.clock = clock
        self.live = live  # queued and running, by id
        self.robots = robots
        self.zones = zones  # the obstacle model, learned from the completed missions
        self.timetable = timetable
        self.forecaster = forecaster
        self._chains: dict[str, _Chain] = {}  # robot -> its schedule's forecasts: see chain

    def _steps(self, r: RobotState) -> tuple[float, float, list[Step]]:
        """Now, when the robot is free for the first step that has not started, and the
        robot's schedule as the forecast takes it: its running mission (or the one whose
        start is on its way, from that start), then its queue at its predicted starts."""
        now = free = self.clock.now()
        steps: list[Step] = []
        m = self.live.get(r.mission_id) if r.mission_id is not None else None
        if m is not None:
            if m.started_world is None:
                free = self.timetable.start_of(r, m)
                steps.append(
                    Step(m.id, m.seed_key, m.plan, m.deadline_world, free, m.start_at_world)
                )
            else:
                tel = r.tel if r.tel is not None and r.tel.mission_id == m.id else None
                progress = progress_of(m.plan, tel, now - m.started_world)
                steps.append(
                    Step(
                        m.id, m.seed_key, m.plan, m.deadline_world, m.started_world, None, progress
                    )
                )
        for p in self.timetable.predictions(r):
            q = self.live[p.mission_id]
            steps.append(
                Step(q.id, q.seed_key, q.plan, q.deadline_world, p.start_world_s, q.start_at_world)
            )
        return now, free, steps

    def chain(self, r: RobotState, extra: Step | None = None) -> ChainForecast:
        """The robot's schedule (and `extra`, a mission not yet queued, at its end) and the
        forecast of each of its missions. What was forecast before is reused while the
        model and the schedule up to it stay the same, for CHAIN_TTL_S of wall time (the
        running mission moves on meanwhile): a mission posted behind a queue costs one
        forecast, and reads in a burst answer alike."""
        now, free, steps = self._steps(r)
        if extra is not None:
            steps.append(extra)
        sigs = [_StepSig.of(st) for st in steps]
        unix = self.clock.unix_now()
        kept = self._chains.get(r.id)
        reuse = 0
        since = unix
        if (
            kept is not None
            and kept.version == self.zones.version
            and unix - kept.since < CHAIN_TTL_S
        ):
            for mine, theirs in zip(sigs, kept.sigs, strict=False):
                if mine != theirs:
                    break
                reuse += 1
            since = kept.since if reuse else unix
        forecasts = list(kept.forecasts[:reuse]) if kept is not None else []
        forecasts += self.forecaster.chain(
            free_after(steps[:reuse], forecasts, free), steps[reuse:]
        )
        self._chains[r.id] = _Chain(since, self.zones.version, sigs, forecasts)
        return ChainForecast(now, steps, forecasts)

    def forecast_of(self, m: MissionState) -> Forecast | None:
        """The forecast of a queued or running mission, for what remains of it."""
        r = self.robots.by_id.get(m.robot_id)
        if r is None:
            return None
        c = self.chain(r)
        return next(
            (f for st, f in zip(c.steps, c.forecasts, strict=True) if st.mission_id == m.id),
            None,
        )

    def seed_key(self, r: RobotState, raw_hash: str) -> str:
        """What seeds the draws of a mission posted now on `r`: its body and the key of the
        mission it follows. A dry run and the POST after it draw alike; the candidates of
        a dispatch share their draws (their comparison is not noise); two equal missions
        queued one behind the other do not; the same history gives the same draws."""
        last = r.queue[-1] if r.queue else r.mission_id
        ahead = self.live[last].seed_key if last is not None and last in self.live else ""
        return body_hash(f"{raw_hash}:{ahead}".encode())[:16]
