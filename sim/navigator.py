"""The navigator: follow the plan, stop for an obstacle, bypass or wait, recover the delay.

An explicit state machine (`NavState`, paper sections 3.3 and 4). Each period of a running
mission it reads the estimate and, when the lasers scanned, their unexplained hits; it
sets the straight-line reference the controller tracks (`line`) and the mission's margin,
and reports what it did as events (`sim.events`). A new state is one more `NavState`
value (`sim.navstates`), its handler in `Navigator._HANDLERS` and its rule in
`sim.navstates.update_margin`; a new kind of obstacle is one more query in `sim.lookout`.
A bypass's side and its lines are `sim.bypass`'s. The traffic order and the waits it
makes (`yielding`, a refuge and the way back) are its `Yielder`'s (`sim.yielding`): the
navigator asks it, and drives what it answers.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from sim import bypass, lookout, profiles
from sim.bypass import RESTOP_M, Bypass, ClearWatch
from sim.causes import Cause
from sim.control import Line
from sim.events import (
    LegCompleted,
    MissionCompleted,
    NavEvent,
    ObstacleAction,
    ObstacleCleared,
    ObstacleDetected,
    Replanned,
    ReplanReason,
)
from sim.fabmap import FabMap
from sim.mission import Encounter, MissionRun
from sim.navstates import NavState, update_margin
from sim.params import SimConfig
from sim.placement import half_extents
from sim.planning import LegPlan
from sim.profiles import Profile
from sim.sensors import Hits
from sim.shared import robot_of
from sim.yielding import Drive, Release, Yielder

_Handler = Callable[["Navigator", MissionRun, "NavInput", list[NavEvent]], None]


@dataclass(slots=True)
class NavInput:
    """What the navigator reads in one period."""

    tau: float  # [s] mission time
    est: Sequence[float]  # the estimate X̂ = (x, y, θ, ẋ, ẏ, θ̇)
    hits: Hits | None  # the lasers' unexplained hits, when they scanned this period
    world_t_s: float = 0.0  # [s] world time (the traffic rules' clock)


class Navigator:
    """The obstacle state machine of one robot, and the reference line it sets; `yielder`
    follows the traffic rules' order for it."""

    _started: tuple[NavEvent, ...] = ()  # a start's events (its planned profile), told next

    def __init__(self, config: SimConfig, fab_map: FabMap, line: Line) -> None:
        self.config = config
        self.line = line
        self.run: MissionRun | None = None
        self.state = NavState.DONE
        self.yielder = Yielder(config)  # the traffic order, and the wait it makes
        self._current: Encounter | None = None  # the obstacle met, until it is cleared
        self._bypass: Bypass | None = None
        self._s_hold = 0.0  # [m] along the leg where it waits
        self._clear = ClearWatch()  # since when the way has been seen clear
        self.attach(fab_map)

    def attach(self, fab_map: FabMap) -> None:
        """Use `fab_map` (again, after a restore: it is not part of the saved state)."""
        self.fab_map = fab_map

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "fab_map"}

    # ------------------------------------------------------------------ commands

    def start(self, run: MissionRun) -> None:
        """Begin `run` at its first leg, now (its mission time 0)."""
        self.run = run
        self.yielder.start()
        self._current = None
        self._bypass = None
        self._s_hold = 0.0
        self._clear = ClearWatch()
        started: list[NavEvent] = []
        self._begin_leg(0, 0.0, started)
        self._started = tuple(started)

    def cancel(self, tau: float) -> None:
        """Brake to rest on the current line at the max deceleration; the run ends."""
        run = self.run
        assert run is not None
        s, v, _ = self.line.profile.at(tau)
        brake = self.config.max.d_mps2
        self.line.profile = profiles.min_time(
            s, v, s + v * v / (2 * brake), profiles.Limits(max(v, 1e-3), brake, brake), tau
        )
        run.status = "cancelled"
        self.state = NavState.DONE
        run.end_s = tau

    @property
    def waiting_for(self) -> str | None:
        """The robot the lasers stopped this one for, while stopped or waiting for it."""
        cur = self._current
        if cur is not None and self.state in (NavState.STOPPING, NavState.WAITING):
            return cur.robot
        return None

    def step(self, inp: NavInput) -> list[NavEvent]:
        """One period of the running mission: what the navigator did, as events."""
        run = self.run
        assert run is not None and run.running
        events: list[NavEvent] = list(self._started)
        self._started = ()
        self.yielder.tick(inp.world_t_s, inp.tau)
        self._HANDLERS[self.state](self, run, inp, events)
        return events

    # ------------------------------------------------------------------ the states

    def _on_moving(self, run: MissionRun, inp: NavInput, events: list[NavEvent]) -> None:
        """Following or recovering: watch for an obstacle ahead, rejoin the plan once the
        recovery meets it, end the leg at the waypoint."""
        tau, est, hits = inp.tau, inp.est, inp.hits
        lp = run.plan.legs[run.leg_i]
        prof = run.leg_profile
        assert prof is not None
        s, v, _ = prof.at(tau)
        hit = None if hits is None else self._obstacle_ahead(hits, lp, s)
        if (
            hits is not None
            and hit is not None
            and not self.yielder.held_short_of(lp, self._stop_short_s(lp, hit))
        ):
            self._detected(run, hits, lp, prof, s, v, hit, tau, events)
            return
        if self.yielder.due(lp, s, v):
            self._begin_yield(run, lp, s, v, tau, events)
            return
        if self.state is NavState.RECOVERING:
            sp, vp, _ = lp.profile.at(tau)
            if abs(sp - s) < 1e-6 and abs(vp - v) < 1e-6 and tau > lp.profile.t0:
                self.state = NavState.FOLLOWING
        nav = self.config.nav
        if tau >= prof.t_end - 1e-9 and math.hypot(est[0] - lp.end.x, est[1] - lp.end.y) <= (
            nav.arrive_tol_m
        ):
            end_s = prof.t_end if tau - prof.t_end < 2 * self.config.dt_s else tau
            self._finish_leg(run, tau, end_s, events)
            if not run.running:
                return
            self._update_margin(run, tau)  # on the next leg's profile
            return
        self._update_margin(run, tau, (s, v))

    def _detected(
        self,
        run: MissionRun,
        hits: Hits,
        lp: LegPlan,
        prof: Profile,
        s: float,
        v: float,
        hit: float,
        tau: float,
        events: list[NavEvent],
    ) -> None:
        """An obstacle ahead at `hit` along the leg: what it is (the world knows), and the
        approach to the stop point short of it."""
        enc = Encounter(tau, hit, 0.0, 0.0, prof)
        _, half_across = half_extents(self.config.robot, lp.heading_rad, self.line.theta0)
        ux, uy = math.cos(lp.heading_rad), math.sin(lp.heading_rad)
        src = hits.source_at(
            lp.start.x + ux * (hit + 0.05),
            lp.start.y + uy * (hit + 0.05),
            half_across + self.config.nav.corridor_margin_m,
        )
        if src is not None:
            robot = robot_of(src.id)
            enc.cause = Cause.of_robot(robot) if robot is not None else Cause.of_obstacle(src.id)
            if robot is None:
                enc.seen.add(src.id)
        self._current = enc
        run.encounters.append(enc)
        self.state = NavState.STOPPING
        stop = self._approach(run, lp, s, v, hit, tau)
        x, y = lp.start.x + ux * s, lp.start.y + uy * s  # the obstacle model's place of it
        events.append(ObstacleDetected(tau, lp.index, hit - s, v, stop.s_end - s, enc.cause, x, y))
        self._update_margin(run, tau)

    # ------------------------------------------------------------------ yields

    def _begin_yield(
        self,
        run: MissionRun,
        lp: LegPlan,
        s: float,
        v: float,
        tau: float,
        events: list[NavEvent],
        here: bool = False,
    ) -> None:
        """Stop at the hold point the traffic rules gave, short of the shared stretch (at
        `s` itself when `here`)."""
        self.state = NavState.YIELDING
        self._drive(run, lp, self.yielder.begin(run, lp, s, v, tau, events, here), tau, events)
        self._update_margin(run, tau)

    def _on_yielding(self, run: MissionRun, inp: NavInput, events: list[NavEvent]) -> None:
        """Short of the stretch another robot goes through first, as the order says
        (`Yielder.step`); an obstacle closer than the hold point is met as any obstacle.
        Sent to a refuge, it waits there."""
        tau, hits = inp.tau, inp.hits
        lp = run.plan.legs[run.leg_i]
        prof = run.leg_profile
        assert prof is not None
        yielder = self.yielder
        if yielder.aside is not None:
            if hits is not None:
                half_along, half_across = half_extents(
                    self.config.robot, self.line.heading_rad, self.line.theta0
                )
                guarded = yielder.guard_aside(self.line, tau, hits.points, half_along, half_across)
                if guarded is not None:
                    self.line = guarded
            self._drive(run, lp, yielder.step_aside(lp, tau, self.line, events), tau, events)
            self._update_margin(run, tau)
            return
        s, v, _ = prof.at(tau)
        hit = None if hits is None else self._obstacle_ahead(hits, lp, s)
        if hits is not None and hit is not None and self._stop_short_s(lp, hit) < prof.s_end - 0.05:
            yielder.end(tau, s, events)  # an obstacle closer than the hold point
            self._detected(run, hits, lp, prof, s, v, hit, tau, events)
            return
        self._drive(run, lp, yielder.step(run, lp, s, v, tau, self.line, events), tau, events)
        self._update_margin(run, tau)

    def _drive(
        self, run: MissionRun, lp: LegPlan, drive: Drive, tau: float, events: list[NavEvent]
    ) -> None:
        """What the yield asks: a stop along the leg, a line off it, or on along it."""
        if isinstance(drive, Release):
            prof = run.replan(run.leg_i, drive.s_m, drive.v_mps, tau)
            self._set_leg_profile(run, prof, tau, events, "yielded")
        elif isinstance(drive, Line):
            self.line = drive
        elif drive is not None:
            run.leg_profile = drive
            self.line = Line.along(lp, drive)

    # ------------------------------------------------------------------ obstacles

    def _on_stopping(self, run: MissionRun, inp: NavInput, events: list[NavEvent]) -> None:
        """Braking for an obstacle: go on if it leaves, re-plan the stop if its near face
        comes closer, decide once at rest."""
        tau, hits = inp.tau, inp.hits
        lp = run.plan.legs[run.leg_i]
        prof = run.leg_profile
        current = self._current
        assert prof is not None and current is not None
        s, v, _ = prof.at(tau)
        if hits is not None:
            bypass.note_seen(hits, lp, current, self._bypass, self.line.theta0, self.config)
            hit = self._obstacle_ahead(hits, lp, s)
            if hit is None:  # it left before the robot stopped: go on at once
                self._obstacle_cleared(run, tau, s, events)
                self._set_leg_profile(
                    run, run.replan(run.leg_i, s, v, tau), tau, events, "obstacle_left"
                )
                return
            # its near face is closer than seen, or a traffic hold comes before the stop
            closer = hit < current.s_near - RESTOP_M
            if closer or self._stop_s(lp, hit) < prof.s_end - RESTOP_M:
                self._approach(run, lp, s, v, hit, tau)
            current.s_near = min(current.s_near, hit)
            if tau >= prof.t_end:
                self._decide(run, hits, lp, prof.s_end, tau, events)
        self._update_margin(run, tau)

    def _on_waiting(self, run: MissionRun, inp: NavInput, events: list[NavEvent]) -> None:
        """At rest before an obstacle there is no room to pass: go on once it has left."""
        tau, hits = inp.tau, inp.hits
        lp = run.plan.legs[run.leg_i]
        cur = self._current
        if hits is not None and cur is not None:
            bypass.note_seen(hits, lp, cur, self._bypass, self.line.theta0, self.config)
        if self.yielder.makes_room(lp):
            # face to face with a robot that has the right of way: make room for it
            self._obstacle_cleared(run, tau, self._s_hold, events)
            self._begin_yield(run, lp, self._s_hold, 0.0, tau, events, here=True)
            return
        if (
            hits is not None
            and cur is not None
            and cur.robot is not None
            and cur.robot in self.yielder.standing
            and not cur.standing_checked
        ):  # the robot waited for stands for good, or yields to this one: bypass it if it fits
            cur.standing_checked = True
            hit = self._obstacle_ahead(hits, lp, self._s_hold)
            if hit is not None:  # it may have moved on since it was first seen
                cur.s_near = hit
            self._decide(run, hits, lp, self._s_hold, tau, events)
            if self.state is not NavState.WAITING:
                return
        if hits is not None and self._clear.seen_clear(
            tau, self._obstacle_ahead(hits, lp, self._s_hold), self.config.nav.clear_s
        ):
            self._obstacle_cleared(run, tau, self._s_hold, events)
            self._set_leg_profile(
                run, run.replan(run.leg_i, self._s_hold, 0.0, tau), tau, events, "obstacle_left"
            )
            return
        self._update_margin(run, tau)

    def _on_bypassing(self, run: MissionRun, inp: NavInput, events: list[NavEvent]) -> None:
        """Aside, forward past the obstacle (as far as its side is seen), back onto the leg."""
        tau, hits = inp.tau, inp.hits
        lp = run.plan.legs[run.leg_i]
        bp, obs = self._bypass, self._current
        assert bp is not None and obs is not None
        if hits is not None:
            bypass.note_seen(hits, lp, obs, bp, self.line.theta0, self.config)
        line = bypass.advance(bp, obs, lp, self.line, tau, hits, self._clear, self.config, events)
        if line is not None:
            self.line = line
        else:  # back on the leg
            self._bypass = None
            self._obstacle_cleared(run, tau, bp.s_pass, events)
            self._set_leg_profile(
                run, run.replan(run.leg_i, bp.s_pass, 0.0, tau), tau, events, "bypassed"
            )
        self._update_margin(run, tau)

    _HANDLERS: ClassVar[dict[NavState, _Handler]] = {
        NavState.FOLLOWING: _on_moving,
        NavState.RECOVERING: _on_moving,
        NavState.STOPPING: _on_stopping,
        NavState.WAITING: _on_waiting,
        NavState.BYPASSING: _on_bypassing,
        NavState.YIELDING: _on_yielding,
    }

    # ------------------------------------------------------------------ obstacle handling

    def _stop_short_s(self, lp: LegPlan, hit: float) -> float:
        """[m] along the leg: where the robot stops for a hit at `hit` (the protection
        distance short of it)."""
        half_along, _ = half_extents(self.config.robot, lp.heading_rad, self.line.theta0)
        return hit - self.config.nav.protection_m - half_along

    def _stop_s(self, lp: LegPlan, hit: float) -> float:
        """[m] along the leg: where the robot braking for a hit at `hit` stops, at the
        traffic order's hold if that comes first (braking for an obstacle, it still keeps
        out of the stretch another robot was given)."""
        s_stop = min(self._stop_short_s(lp, hit), lp.distance_m)
        h = self.yielder.hold_s(lp)
        return s_stop if h is None else min(s_stop, h)

    def _obstacle_ahead(self, hits: Hits, lp: LegPlan, s_robot: float) -> float | None:
        half_along, half_across = half_extents(self.config.robot, lp.heading_rad, self.line.theta0)
        return lookout.obstacle_ahead(hits, lp, s_robot, half_along, half_across, self.config.nav)

    def _approach(
        self, run: MissionRun, lp: LegPlan, s: float, v: float, hit: float, tau: float
    ) -> Profile:
        """Head for the stop point short of an obstacle whose near face is at `hit`: the
        time-optimal approach at the recommended limits from (s, v), braking harder only
        when the stop point is closer than the stopping distance."""
        nav = self.config.nav
        stop = profiles.stop_at(
            s, v, max(self._stop_s(lp, hit), s), self.config.rec, tau, nav.brake_mps2
        )
        run.leg_profile = stop
        self.line = Line.along(lp, stop)
        return stop

    def _decide(
        self,
        run: MissionRun,
        hits: Hits,
        lp: LegPlan,
        s_robot: float,
        tau: float,
        events: list[NavEvent],
    ) -> None:
        """Stopped before an obstacle: bypass on the left if it fits, else on the right,
        else wait (paper section 3.3)."""
        obs = self._current
        assert obs is not None
        half_along, half_across = half_extents(self.config.robot, lp.heading_rad, self.line.theta0)
        action, target = bypass.choose_side(
            hits, self.fab_map, lp, s_robot, obs, half_along, half_across, self.config.nav
        )
        if obs.robot is not None and obs.robot not in self.yielder.standing:
            action = "wait"  # a robot on its way, or stopped for a moment: it will move on
        obs.action = action
        events.append(ObstacleAction(tau, lp.index, action))
        if action == "wait":
            self.state = NavState.WAITING
            self._s_hold = s_robot
            self.line = Line.along(lp, Profile(tau, s_robot, 0.0, (), ()))
            return
        self._bypass, self.line = bypass.begin(
            action, target, lp, s_robot, self.line, self.config.rec, tau
        )
        self.state = NavState.BYPASSING

    def _obstacle_cleared(
        self, run: MissionRun, tau: float, s: float, events: list[NavEvent]
    ) -> None:
        obs = self._current
        if obs is None:
            return
        obs.delay_s = round(max(0.0, tau - obs.ref_profile.time_at(s)), 3)
        if obs.action is None:
            obs.action = "wait"
        seen = tuple(sorted(str(Cause.of_obstacle(i)) for i in obs.seen))
        events.append(ObstacleCleared(tau, obs.action, obs.delay_s, seen))
        self._current = None

    def _update_margin(
        self, run: MissionRun, tau: float, sv: tuple[float, float] | None = None
    ) -> None:
        """The margin if nothing else happens, from where the current state leads; `sv`:
        the leg profile's position [m] and speed [m/s] at `tau`, when already known."""
        update_margin(
            run, self.state, tau, sv, self.yielder, self._s_hold, self._bypass, self.line,
            self.config.rec,
        )  # fmt: skip

    # ------------------------------------------------------------------ legs

    def _begin_leg(self, leg_i: int, tau: float, events: list[NavEvent]) -> None:
        run = self.run
        assert run is not None
        lp = run.plan.legs[leg_i]
        run.leg_i = leg_i
        if tau <= lp.planned_start_s + 1e-6:
            prof = lp.profile
            self.state = NavState.FOLLOWING
        else:  # the previous leg ended late: start this one on a recovery profile
            prof = run.replan(leg_i, 0.0, 0.0, tau, late_start=True)
            self.state = NavState.RECOVERING
            events.append(Replanned(tau, lp.index, "late_start"))
        run.leg_profile = prof
        self.line = Line.along(lp, prof)
        if leg_i == 0:
            events.append(run.profile_event(tau, "planned"))

    def _set_leg_profile(
        self,
        run: MissionRun,
        prof: Profile,
        tau: float,
        events: list[NavEvent],
        why: ReplanReason,
    ) -> None:
        lp = run.plan.legs[run.leg_i]
        run.leg_profile = prof
        self.state = NavState.RECOVERING
        self.line = Line.along(lp, prof)
        events.append(Replanned(tau, lp.index, why))
        events.append(run.profile_event(tau, "reconfigured"))

    def _finish_leg(
        self, run: MissionRun, tau: float, end_s: float, events: list[NavEvent]
    ) -> None:
        r = run.record_leg(end_s)
        events.append(
            LegCompleted(tau, r["index"], r["planned_end_s"], r["actual_end_s"], r["lateness_s"])
        )
        if run.leg_i + 1 < len(run.plan.legs):
            nxt = run.plan.legs[run.leg_i + 1]
            self._begin_leg(run.leg_i + 1, max(end_s, nxt.planned_start_s), events)
            if self.state is NavState.RECOVERING:
                events.append(run.profile_event(tau, "reconfigured"))
            return
        run.complete(end_s)
        self.state = NavState.DONE
        wp = run.plan.legs[run.leg_i].end
        self.line = Line.hold(wp.x, wp.y, wp.theta, tau)
        events.append(
            MissionCompleted(
                tau,
                max(0.0, end_s - run.plan.deadline_s),
                tuple(dict(r) for r in run.leg_results),
                tuple(run.obstacle_summary()),
            )
        )
