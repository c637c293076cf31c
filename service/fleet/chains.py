"""Each robot's schedule forecast, reused while its schedule and the obstacle model stay."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import numpy as np

from service.clock import Clock
from service.fleet.forecasts import ChainJob, Forecaster, Step, blocked_of, progress_of
from service.fleet.robots import Robots
from service.fleet.state import MissionState, RobotState
from service.fleet.timetable import Timetable
from service.fleet.zonehistory import ZoneHistory
from service.util import body_hash
from sim.forecast import Forecast

CHAIN_TTL_S = 2.0  # [s] wall: a robot's schedule forecast is reused this long, if unchanged
# A mission posted behind a queue is forecast from the queue's kept forecast while that is
# of the same missions, in order (those that ended since dropped from its head), each
# predicted to start at most TAIL_SLACK_S [s] (world) from where it was when it was
# forecast: a running mission's margin drifts by a fraction of a second per second on
# plan (below the max speed), and jumps by an obstacle's wait; a drift is left to the
# next read (which forecasts again what is older than CHAIN_TTL_S), a jump is forecast
# again at once.
TAIL_SLACK_S = 5.0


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

    def same_mission(self, other: _StepSig) -> bool:
        """The same mission (started since, or not), at a predicted start at most
        TAIL_SLACK_S away."""
        return (
            self.key == other.key
            and self.deadline_world_s == other.deadline_world_s
            and self.not_before_world_s == other.not_before_world_s
            and abs(self.zero_world_s - other.zero_world_s) <= TAIL_SLACK_S
        )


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


@dataclass(frozen=True, slots=True)
class _Ask:
    """One robot's schedule forecast asked for: the schedule, what is reused, what is not."""

    robot_id: str
    now_world_s: float
    steps: list[Step]
    sigs: list[_StepSig]
    reuse: int  # steps whose forecast is kept
    since: float  # [s] unix: when the first kept forecast was made
    kept: list[Forecast]
    job: ChainJob  # the steps left to forecast


def _reused(sigs: list[_StepSig], kept: _Chain, behind: bool, age: float) -> tuple[int, int]:
    """Which kept forecasts serve the steps `sigs`: (at, n), kept.forecasts[at:at + n] for
    the first n steps. `behind`: the last step is a mission just posted behind the others,
    which are reused as `_StepSig.same_mission`s of a run of the kept ones (whatever their
    age), else not at all. Then (or without `behind`) steps equal to the kept ones, in
    order from the first, while the kept forecasts are younger than CHAIN_TTL_S."""
    ahead = len(sigs) - 1
    if behind and ahead > 0:
        head = next((i for i, k in enumerate(kept.sigs) if k.key == sigs[0].key), None)
        if (
            head is not None
            and len(kept.sigs) >= head + ahead
            and all(m.same_mission(k) for m, k in zip(sigs[:ahead], kept.sigs[head:], strict=False))
        ):
            if head > 0:  # missions ended since: the last step is forecast anew
                return head, ahead
            at, reuse = 0, ahead
        else:
            at, reuse = 0, 0
    else:
        at, reuse = 0, 0
    for mine, theirs in zip(sigs[reuse:], kept.sigs[reuse:], strict=False):
        if mine != theirs or age >= CHAIN_TTL_S:
            break
        reuse += 1
    return at, reuse


class Chains:
    """The forecasts of every robot's schedule: its running mission, then its queue.

    With the forecasts in a pool, one robot's schedule is forecast by one request at a
    time (a lock per robot): the next one finds what the first made and forecasts only
    what is left. The schedule is taken when a request's turn comes, so what is forecast
    is the schedule of that moment, and what is kept is what it was made on."""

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
        self._locks: dict[str, asyncio.Lock] = {}  # robot -> held while it is forecast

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
                progress = blocked_of(m.plan, progress, m.obstacle_events)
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

    def _ask(
        self, r: RobotState, extra: Step | None, upto: str | None, behind: bool
    ) -> _Ask | None:
        """The robot's schedule up to mission `upto` (all of it: None), and `extra` at its
        end; None when `upto` is not in it. What was forecast before is reused while the
        model and the schedule up to it stay the same, for CHAIN_TTL_S of wall time (the
        running mission moves on meanwhile). `behind`: the last step is a mission just
        posted behind the queue, forecast from where the queue's kept forecast ends while
        that is of the same missions (`_StepSig.same_mission`, TAIL_SLACK_S): one forecast
        per mission posted, however long the queue and whatever its age."""
        now, free, steps = self._steps(r)
        if upto is not None:
            at = next((i for i, st in enumerate(steps) if st.mission_id == upto), None)
            if at is None:
                return None
            steps = steps[: at + 1]
        if extra is not None:
            steps.append(extra)
        sigs = [_StepSig.of(st) for st in steps]
        unix = self.clock.unix_now()
        kept = self._chains.get(r.id)
        if kept is None or kept.version != self.zones.version:
            return _Ask(r.id, now, steps, sigs, 0, unix, [], ChainJob(free, steps))
        at, reuse = _reused(sigs, kept, behind, unix - kept.since)
        since = kept.since if reuse else unix
        done: list[Forecast] = list(kept.forecasts[at : at + reuse])
        sigs[:reuse] = kept.sigs[at : at + reuse]  # what the kept forecasts were made on
        start: float | np.ndarray = free
        if reuse:
            start = sigs[reuse - 1].zero_world_s + done[-1].end_s  # its draws' ends, then
        return _Ask(r.id, now, steps, sigs, reuse, since, done, ChainJob(start, steps[reuse:]))

    def _keep(self, ask: _Ask, made: list[Forecast]) -> ChainForecast:
        forecasts = ask.kept + made
        if made or ask.robot_id not in self._chains:
            self._chains[ask.robot_id] = _Chain(ask.since, self.zones.version, ask.sigs, forecasts)
        return ChainForecast(ask.now_world_s, ask.steps, forecasts)

    async def chain(
        self,
        r: RobotState,
        extra: Step | None = None,
        upto: str | None = None,
        behind: bool = False,
    ) -> ChainForecast | None:
        """The robot's schedule up to mission `upto` (None: all of it; and `extra`, a
        mission not yet queued, at its end) and the forecast of each of its missions (see
        `_ask`); None when `upto` is no longer in its schedule."""
        lock = self._locks.setdefault(r.id, asyncio.Lock())
        async with lock:
            ask = self._ask(r, extra, upto, behind)
            if ask is None:
                return None
            version = self.zones.version
            (made,) = await self.forecaster.chains([ask.job]) if ask.job.steps else ([],)
            if version != self.zones.version:  # the model changed meanwhile: kept as made
                return ChainForecast(ask.now_world_s, ask.steps, ask.kept + made)
            return self._keep(ask, made)

    async def extras(self, asked: list[tuple[RobotState, Step]]) -> list[Forecast]:
        """The forecast of each mission not yet queued on its robot (a dispatch's
        candidates, each on a robot of its own), all at once in the pool."""
        if not self.forecaster.pooled:  # in this thread: one after the other, no suspension
            out = []
            for r, step in asked:
                c = await self.chain(r, step, behind=True)
                assert c is not None
                out.append(c.forecasts[-1])
            return out
        done = await asyncio.gather(*(self.chain(r, step, behind=True) for r, step in asked))
        return [c.forecasts[-1] for c in done if c is not None]

    async def forecast_of(self, m: MissionState, just_queued: bool = False) -> Forecast | None:
        """The forecast of a queued or running mission, for what remains of it.
        `just_queued`: it was queued behind the robot's schedule a moment ago."""
        r = self.robots.by_id.get(m.robot_id)
        if r is None:
            return None
        c = await self.chain(r, upto=m.id, behind=just_queued)
        return None if c is None else c.forecasts[-1]

    def seed_key(self, r: RobotState, raw_hash: str) -> str:
        """What seeds the draws of a mission posted now on `r`: its body and the key of the
        mission it follows. A dry run and the POST after it draw alike; the candidates of
        a dispatch share their draws (their comparison is not noise); two equal missions
        queued one behind the other do not; the same history gives the same draws."""
        last = r.queue[-1] if r.queue else r.mission_id
        ahead = self.live[last].seed_key if last is not None and last in self.live else ""
        return body_hash(f"{raw_hash}:{ahead}".encode())[:16]
