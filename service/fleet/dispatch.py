"""Where a new mission goes: checked and planned on a robot, and the robot chosen for it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from service.clock import Clock, iso_from_unix
from service.errors import FieldError, Invalid, field_error, plan_error_list, plan_errors
from service.fleet.chains import Chains
from service.fleet.forecasts import Step
from service.fleet.onmap import outside_map_error, queue_horizon_error
from service.fleet.robots import Robots
from service.fleet.schedule import Queued, queued_end_world
from service.fleet.state import RobotState
from service.fleet.timetable import Timetable
from service.schemas import DispatchCandidate, DispatchPublic, MissionCreate
from service.util import unix_of
from sim.forecast import Forecast
from sim.planning import MissionPlan, PlanError, check_on_map, plan_mission
from sim.types import START_TOL_M, Disturbance, MissionSpec, Pose, Waypoint

if TYPE_CHECKING:
    from sim.fabmap import FabMap

CHOOSE_TRIES = 3  # a dispatch whose chosen robot's queue changed during its forecasts


def _last(r: RobotState) -> str | None:
    """The mission a new one would follow on `r` (its queue's last, or the one it runs)."""
    return r.queue[-1] if r.queue else r.mission_id


@dataclass(frozen=True, slots=True)
class Draft:
    """A mission checked and planned on one robot, not yet queued: its predicted schedule."""

    robot: RobotState
    spec: MissionSpec
    plan: MissionPlan
    start_world: float  # [s] its predicted start: where the robot's queue ends, or start_at
    end_world: float  # [s] its predicted end
    deadline_world: float
    deadline_unix: float  # [s] the same, as given (due_at) or fixed now
    margin_s: float
    start_at_world: float | None
    start_at_iso: str | None
    due_iso: str | None

    @property
    def predicted_lateness_s(self) -> float:
        return max(0.0, -self.margin_s)


@dataclass(frozen=True, slots=True)
class Candidate:
    """A robot that can take the mission: the mission drafted there, and its forecast."""

    draft: Draft
    forecast: Forecast


@dataclass(frozen=True, slots=True)
class Tried:
    """One robot tried for a mission posted without robot_id."""

    robot: RobotState
    candidate: Candidate | None  # None: it cannot take the mission
    why_not: str  # what keeps it from taking the mission ("" when it can)


@dataclass(frozen=True, slots=True)
class Choice:
    """The robot chosen for a mission: the winning candidate, and why it won."""

    best: Candidate
    dispatch: DispatchPublic


class Dispatcher:
    """Drafts a mission on a robot, and chooses the robot for one posted without it."""

    def __init__(
        self,
        clock: Clock,
        fab_map: FabMap,
        robots: Robots,
        timetable: Timetable,
        chains: Chains,
    ) -> None:
        self.clock = clock
        self.fab_map = fab_map
        self.robots = robots
        self.timetable = timetable
        self.chains = chains

    def draft(self, body: MissionCreate, r: RobotState, deadline_s: float | None = None) -> Draft:
        """The mission checked and planned on robot `r`, from where its queue ends, and
        its predicted schedule there; Invalid (422) naming what is wrong. Without due_at,
        its deadline is `deadline_s` after its predicted start (default: the legs'
        durations)."""
        spec = self._spec(body, self.timetable.plan_start(r), r.id)
        on_map = plan_error_list(check_on_map(spec, self.fab_map))
        for i, d in enumerate(body.disturbances):
            if d.x is not None and d.y is not None:
                err = outside_map_error(
                    self.fab_map, ("body", "disturbances", i), d.x, d.y, d.model_dump()
                )
                on_map += [err] if err is not None else []
        if on_map:
            raise Invalid(on_map)
        try:
            plan = plan_mission(spec)
        except PlanError as exc:
            raise plan_errors(exc.problems, str(exc)) from exc
        now_unix = self.clock.unix_now()
        start_at_world = start_at_iso = None
        if body.start_at is not None:
            start_at_unix = unix_of(body.start_at)
            start_at_world = self.clock.world_of_unix(start_at_unix)
            start_at_iso = iso_from_unix(start_at_unix)
        expected = max(self.timetable.expected_end_world(r), start_at_world or -math.inf)
        too_late = queue_horizon_error(
            self.clock.wall_of(expected) + plan.deadline_s / self.clock.speed, now_unix
        )
        if too_late is not None:
            raise Invalid([too_late])
        due_iso = None
        if body.due_at is not None:
            deadline_unix = unix_of(body.due_at)
            deadline_world = self.clock.world_of_unix(deadline_unix)
            due_iso = iso_from_unix(deadline_unix)
        else:
            deadline_world = expected + (plan.deadline_s if deadline_s is None else deadline_s)
            deadline_unix = self.clock.wall_of(deadline_world)
        margin = deadline_world - (expected + plan.min_duration_s)
        if margin < 0 and body.due_at is not None and body.if_late == "reject":
            raise Invalid([_unreachable(due_iso or "", -margin, self.clock.iso(expected))])
        end = queued_end_world(
            expected,
            Queued(
                "",
                deadline_world,
                plan.legs[-1].planned_end_s - plan.legs[0].planned_start_s,
                plan.min_duration_s,
            ),
        )
        return Draft(
            r, spec, plan, expected, end, deadline_world, deadline_unix, margin, start_at_world,
            start_at_iso, due_iso,
        )  # fmt: skip

    def _step(self, d: Draft, raw_hash: str) -> Step:
        """The draft as the forecast takes it: a mission behind the robot's schedule."""
        key = self.chains.seed_key(d.robot, raw_hash)
        return Step("", key, d.plan, d.deadline_world, d.start_world, d.start_at_world)

    async def forecast(self, d: Draft, raw_hash: str) -> Forecast:
        """The forecast of a mission not yet queued, behind the robot's schedule."""
        (f,) = await self.chains.extras([(d.robot, self._step(d, raw_hash))])
        return f

    async def choose(self, body: MissionCreate, raw_hash: str) -> Choice:
        """The robot that takes a mission posted without one: of every robot that can take
        it (from where its queue ends), the lowest predicted lateness, then the lowest
        P(late), then the earliest predicted start, then the id. Without due_at, the
        deadline is the same on every robot: the earliest predicted start any of them
        gives it, plus the legs' durations (so a robot whose queue would start it later
        is predicted late by as much, beyond what the mission can recover).

        The forecasts are awaited: a robot whose queue has grown or ended meanwhile is
        not chosen on what it was; the choice is made again (CHOOSE_TRIES times at most;
        then the last choice stands, and the mission is drafted again on its robot)."""
        for _ in range(CHOOSE_TRIES):
            robots = sorted(self.robots.by_id.values(), key=lambda r: r.id)
            drafts = self._drafts(body, robots)
            planned = [d for d in drafts.values() if isinstance(d, Draft)]
            ends = {d.robot.id: _last(d.robot) for d in planned}
            forecasts = await self.chains.extras(
                [(d.robot, self._step(d, raw_hash)) for d in planned]
            )
            fc = {d.robot.id: f for d, f in zip(planned, forecasts, strict=True)}
            tried = [
                Tried(r, Candidate(d, fc[r.id]), "") if isinstance(d, Draft) else Tried(r, None, d)
                for r, d in ((r, drafts[r.id]) for r in robots)
            ]
            choice = self._rank(tried)
            best = choice.best.draft.robot
            if self.robots.by_id.get(best.id) is best and _last(best) == ends[best.id]:
                return choice
        return choice

    def _drafts(self, body: MissionCreate, robots: list[RobotState]) -> dict[str, Draft | str]:
        """Each robot's draft of the mission, or why it cannot take it."""
        drafts: dict[str, Draft | str] = {}
        for r in robots:
            try:
                drafts[r.id] = self.draft(body, r)
            except Invalid as exc:
                drafts[r.id] = "; ".join(str(e["msg"]) for e in exc.errors)
        planned = [d for d in drafts.values() if isinstance(d, Draft)]
        if body.due_at is None and planned:
            first = min(planned, key=lambda d: d.start_world)
            common = first.deadline_world
            for r in robots:
                d = drafts[r.id]
                if isinstance(d, Draft):
                    drafts[r.id] = self.draft(body, r, common - d.start_world)
        return drafts

    def _rank(self, tried: list[Tried]) -> Choice:
        feasible = [t.candidate for t in tried if t.candidate is not None]
        if not feasible:
            raise Invalid([_no_robot(tried)])

        def rank(c: Candidate) -> tuple[float, float, float, str]:
            return (
                round(c.draft.predicted_lateness_s, 3),
                c.forecast.p_late,
                c.draft.start_world,
                c.draft.robot.id,
            )

        ranked = sorted(feasible, key=rank)
        best = ranked[0]
        candidates = []
        for t in tried:
            c = t.candidate
            if c is None:
                candidates.append(
                    DispatchCandidate(
                        robot_id=t.robot.id,
                        feasible=False,
                        predicted_lateness_s=None,
                        p_late=None,
                        predicted_start_at=None,
                        note=t.why_not,
                    )
                )
                continue
            candidates.append(
                DispatchCandidate(
                    robot_id=t.robot.id,
                    feasible=True,
                    predicted_lateness_s=round(c.draft.predicted_lateness_s, 3),
                    p_late=round(c.forecast.p_late, 4),
                    predicted_start_at=self.clock.iso(c.draft.start_world),
                    note="chosen" if c is best else _behind(c, best),
                )
            )
        reason = _why_chosen(best, ranked[1:])
        return Choice(
            best, DispatchPublic(robot_id=best.draft.robot.id, reason=reason, candidates=candidates)
        )

    def _spec(self, body: MissionCreate, start: Pose, robot_id: str) -> MissionSpec:
        if body.start is not None and (
            math.hypot(body.start.x - start.x, body.start.y - start.y) > START_TOL_M
        ):
            raise Invalid(
                [
                    field_error(
                        ("body", "start"),
                        f"start ({body.start.x:g}, {body.start.y:g}) is not where the mission "
                        f"would begin: robot {robot_id} is (or its queue ends) at "
                        f"({start.x:.2f}, {start.y:.2f}); leave start out.",
                        body.start.model_dump(),
                        "start_mismatch",
                    )
                ]
            )
        return MissionSpec(
            start=start,
            waypoints=tuple(Waypoint(w.x, w.y, w.theta, w.duration_s) for w in body.waypoints),
            policy=body.policy,
            disturbances=tuple(Disturbance(**d.model_dump()) for d in body.disturbances),
        )


def _unreachable(due_at: str, late_s: float, start_at: str) -> FieldError:
    """The 422 error of a due time that cannot be met, refused by `if_late: reject`."""
    said = f"due_at {due_at}" if due_at else "the deadline"
    return field_error(
        ("body", "due_at"),
        f"{said} cannot be met: even at the max limits from its predicted start "
        f"({start_at}) the mission would end {late_s:.2f} s late; give a later due_at, "
        "or if_late: accept to queue it flagged late",
        due_at,
        "due_unreachable",
        predicted_lateness_s=round(late_s, 3),
        predicted_start_at=start_at,
    )


def _no_robot(tried: Sequence[Tried]) -> FieldError:
    """The 422 error of a mission posted without robot_id that no robot can take."""
    if not tried:
        msg = "no robot can take this mission: there is none; add one (POST /robots) first"
    else:
        msg = "no robot can take this mission: " + "; ".join(
            f"{t.robot.id}: {t.why_not}" for t in tried
        )
    return field_error(
        ("body", "robot_id"),
        msg,
        None,
        "no_robot_can_take_it",
        robots={t.robot.id: t.why_not for t in tried},
    )


def _behind(c: Candidate, best: Candidate) -> str:
    """How a feasible candidate compares with the chosen one."""
    d, f, b, best_f = c.draft, c.forecast, best.draft, best.forecast
    if round(d.predicted_lateness_s, 3) > round(b.predicted_lateness_s, 3):
        return f"predicted {d.predicted_lateness_s:.2f} s late"
    if f.p_late > best_f.p_late:
        return f"P(late) {f.p_late:.3f}"
    if d.start_world > b.start_world:
        return "starts later"
    return "same forecast; the lower id wins"


def _why_chosen(best: Candidate, rest: Sequence[Candidate]) -> str:
    b, best_f = best.draft, best.forecast
    said = (
        f"lowest predicted lateness ({b.predicted_lateness_s:.2f} s)"
        f", then lowest P(late) ({best_f.p_late:.3f})"
    )
    if not rest:
        return (
            f"the only robot that can take it: predicted {b.predicted_lateness_s:.2f} s "
            f"late, P(late) {best_f.p_late:.3f}"
        )
    d, f = rest[0].draft, rest[0].forecast
    if round(d.predicted_lateness_s, 3) > round(b.predicted_lateness_s, 3):
        why = f"{d.robot.id} is predicted {d.predicted_lateness_s:.2f} s late"
    elif f.p_late > best_f.p_late:
        why = f"P(late) {f.p_late:.3f} for {d.robot.id}, the next best"
    elif d.start_world > b.start_world:
        why = f"the same forecast as {d.robot.id}, which starts later"
    else:
        why = f"the same forecast as {d.robot.id}: the lower id"
    return f"{said}: {why}"
