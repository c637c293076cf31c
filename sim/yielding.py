"""The traffic order a robot's navigator follows: where it holds, when it brakes for the hold
point, when it goes on, and its wait in a refuge beside the leg and the way back.

`Yielder` keeps the order the traffic rules sent (`sim.traffic.Yield`) and the wait it
makes the robot take (booked to the robot it waits for, told as events). The navigator owns
it, asks it where to stop, and drives what it answers (`Drive`): the yield never sets the
reference line itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import numpy.typing as npt

from sim import profiles
from sim.causes import Cause
from sim.control import Line
from sim.events import NavEvent, RefugeLeft, RefugeTaken, YieldEnded, YieldStarted
from sim.mission import Encounter, MissionRun
from sim.params import SimConfig
from sim.planning import LegPlan
from sim.profiles import Profile
from sim.traffic import Yield
from sim.traffic_spots import BACK_OUT_M

# [m] a refuge farther than this from the robot is not for it: as far as the traffic rules
# look for one (behind it, out of an aisle, and beside that line)
REFUGE_REACH_M = BACK_OUT_M + 5.0
# [m] on its way to or from a refuge a robot stops when its lasers see anything within its
# stopping distance and this much more ahead on its line (the traffic rules' protective
# field, `TrafficParams.field_m`), and goes on once nothing is
ASIDE_FIELD_M = 0.3
ASIDE_RESUME_M = 0.5  # [m] held, it goes on once nothing is within this much more (no creep)
# [m] held on its way back, it aims at the point the rules now give when that lies farther
# than this from the one it aimed at
REAIM_M = 0.1
# [m] a hold this near the start of the next leg is where this one ends (the rules see a
# robot standing at a leg's end on the next one)
LEG_END_M = 0.3


@dataclass(slots=True)
class Aside:
    """A wait in a refuge beside the leg (traffic: a swap of ends), in its path frame."""

    s_from: float  # [m] along the leg where the robot left it
    s_at: float  # [m] the refuge, along the leg
    e_at: float  # [m] and to its left
    stage: Literal["out", "there", "back"]
    s_back: float = 0.0  # [m] along the leg where it goes back onto it
    held: bool = False  # stopped on the way (`Yielder.guard_aside`): something stood ahead
    ordered: bool = False  # stopped on its way back because the order holds it (`_hold_back`)


@dataclass(frozen=True, slots=True)
class Release:
    """The wait is over: the robot goes on along the leg from `s_m` at `v_mps` (re-planned)."""

    s_m: float  # [m] along the leg
    v_mps: float  # [m/s]


Drive = Profile | Line | Release | None
"""What a yield asks the navigator to drive: a stop along the leg (a `Profile`), a line off
the leg to or from a refuge (a `Line`), on along the leg (`Release`), or nothing new."""


class Yielder:
    """The traffic order in force for one robot, and the wait it makes for it."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.order: Yield | None = None  # the traffic rules' yield for this robot, if any
        self.standing: frozenset[str] = frozenset()  # robots it may treat as standing obstacles
        self.wait: Encounter | None = None  # the wait under way, booked to whom it is for
        self.aside: Aside | None = None  # in a refuge, or on the way to or from one
        self._world_minus_tau = 0.0  # [s] world time minus mission time, this period

    def set_traffic(self, order: Yield | None, standing: frozenset[str]) -> None:
        """What the traffic rules say now: where to wait for which robot (None: nowhere),
        and which robots may be treated as standing obstacles (bypassed)."""
        self.order = order
        self.standing = standing

    def start(self) -> None:
        """A new mission: no wait under way."""
        self.wait = None
        self.aside = None

    def tick(self, world_t_s: float, tau: float) -> None:
        """The clocks of this period: world time (the order's) and mission time [s]."""
        self._world_minus_tau = world_t_s - tau

    # ------------------------------------------------------------------ queries

    def hold_s(self, lp: LegPlan) -> float | None:
        """[m] along this leg: where the traffic order holds the robot; -inf when the hold
        is on a leg it has left (it stops at once: an authority passed is not a grant);
        None when the order holds it nowhere on this leg."""
        y = self.order
        if y is None or y.kind in ("rejoin", "clear") or not 1 <= y.hold.leg <= lp.index:
            return None  # (an order to make room is for a robot without a mission)
        return y.hold.s_m if y.hold.leg == lp.index else -math.inf

    def _on_leg(self, lp: LegPlan) -> float | None:
        """[m] along this leg: where the order holds the robot, when that is on this leg or
        where it ends (the next leg's start); None when it is elsewhere or there is none.
        (A robot sent aside from a leg's end, its order's hold on the next leg's start, took
        itself for no longer refused in its refuge and for not sent aside again on its way
        back: it drove back into another robot doing the same.)"""
        y = self.order
        if y is None:
            return None
        if y.hold.leg == lp.index:
            return y.hold.s_m
        if y.hold.leg == lp.index + 1 and y.hold.s_m <= LEG_END_M:
            return lp.distance_m
        return None

    def brake_room(self, v: float) -> float:
        """[m] room to stop from `v` at the recommended deceleration, and a little more."""
        return v * v / (2 * self.config.rec.d_mps2) + 0.3 * v + 0.3

    def due(self, lp: LegPlan, s: float, v: float) -> bool:
        """The traffic order holds the robot on this leg and it must begin to brake now to
        stop at the hold point (an order far ahead changes nothing yet)."""
        h = self.hold_s(lp)
        return h is not None and h - s <= self.brake_room(v)

    def held_short_of(self, lp: LegPlan, s_stop: float) -> bool:
        """Whether an order to wait for a robot already stops this one short of `s_stop`
        along the leg, where its lasers would stop it for a hit (the robot it follows):
        then the hit needs nothing."""
        y = self.order
        if y is None or not y.waits or y.hold.leg != lp.index:
            return False  # an authority alone (not asked for yet) never hides a hit
        return y.hold.s_m <= s_stop + 0.05

    def release_tau(self) -> float:
        """[s] mission time the robot it yields to is predicted to have left the stretch."""
        y = self.order
        return -math.inf if y is None else y.release_s - self._world_minus_tau

    def makes_room(self, lp: LegPlan) -> bool:
        """Whether the order sends the robot, stopped face to face with one that has the
        right of way, to a refuge from this leg."""
        y = self.order
        return y is not None and y.refuge is not None and self._on_leg(lp) is not None

    # ------------------------------------------------------------------ the wait

    def begin(
        self,
        run: MissionRun,
        lp: LegPlan,
        s: float,
        v: float,
        tau: float,
        events: list[NavEvent],
        here: bool = False,
    ) -> Profile:
        """The stop at the hold point the order gave, short of the shared stretch (at `s`
        itself when `here`), from (s, v) now; the wait begins."""
        y = self.order
        prof = run.leg_profile
        assert y is not None and prof is not None
        hold = self.hold_s(lp)
        target = s if here or hold is None else max(hold, s)
        stop = profiles.stop_at(s, v, target, self.config.rec, tau, self.config.nav.brake_mps2)
        enc = Encounter(tau, y.hold.s_m, 0.0, 0.0, prof, action="yield")
        self._began(run, lp, enc, stop.s_end - s, tau, events)
        return stop

    def end(self, tau: float, s: float, events: list[NavEvent]) -> None:
        """The wait is over at `s` along the leg: its delay, booked and told."""
        cur = self.wait
        if cur is None:
            return
        cur.delay_s = round(max(0.0, tau - cur.ref_profile.time_at(s)), 3)
        events.append(YieldEnded(tau, cur.robot, cur.delay_s))
        self.wait = None

    def step(
        self,
        run: MissionRun,
        lp: LegPlan,
        s: float,
        v: float,
        tau: float,
        line: Line,
        events: list[NavEvent],
    ) -> Drive:
        """One period of the wait on the leg at (s, v), `line` the reference in force: the
        stop follows the hold point as it moves, the robot goes on once the order releases
        it (or the hold moved far enough ahead), and goes aside when the order sends it to
        a refuge."""
        prof = run.leg_profile
        cur = self.wait
        assert prof is not None and cur is not None
        y = self.order
        h = self.hold_s(lp)
        if y is None or h is None or h - s > self.brake_room(v) + 1.0:
            self.end(tau, s, events)
            return Release(s, v)
        if y.for_robot and y.for_robot != cur.robot:
            if cur.robot is not None:
                self._switch(run, lp, s, v, tau, events)  # a wait of its own
            else:
                self._wait_for(cur, y.for_robot)  # whom it waits for is known now
        if y.refuge is not None and tau >= prof.t_end - 1e-9 and v < 1e-3:
            return self._go_aside(lp, s, y.refuge, tau, line, events)
        if abs(max(h, s) - prof.s_end) > 0.1:  # the hold moved: stop there instead
            nav = self.config.nav
            return profiles.stop_at(s, v, max(h, s), self.config.rec, tau, nav.brake_mps2)
        return None

    def step_aside(
        self, lp: LegPlan, tau: float, line: Line, events: list[NavEvent]
    ) -> Line | Release | None:
        """In or on the way to or from a refuge, on `line`: back onto the leg once the order
        lets it (where the order says), on along the leg from there."""
        a = self.aside
        assert a is not None
        if a.stage == "back":
            stop = self._hold_back(lp, tau, line)
            if stop is not None:
                return stop
            if a.held:
                return self._turn_aside(lp, tau, line, events)
        if a.held or tau < line.profile.t_end - 1e-9:
            return None
        if a.stage == "back":
            self.aside = None
            self.end(tau, a.s_back, events)
            return Release(a.s_back, 0.0)
        a.stage = "there"
        y = self.order
        at = self._on_leg(lp)
        if y is not None and y.waits and at is not None:
            return None  # still refused: it waits where it is
        s_back = a.s_from
        if y is not None and y.kind == "rejoin" and at is not None:
            s_back = min(max(at, 0.0), lp.distance_m)
        a.stage = "back"
        a.s_back = s_back
        back = self._off_leg(lp, a.s_at, a.e_at, s_back, 0.0, tau, line)
        events.append(RefugeLeft(tau, lp.index))
        return back

    def guard_aside(
        self,
        line: Line,
        tau: float,
        points: npt.NDArray[np.float64],
        half_along: float,
        half_across: float,
    ) -> Line | None:
        """On its way to or from a refuge the robot drives a line of its own, off the leg the
        rules' reservations cover: it brakes to rest on it when a hit of its lasers
        (`points`, world frame [m]) lies within its stopping distance and ASIDE_FIELD_M
        ahead of its chassis, across its width and the field, and drives the rest of the
        line once none does within ASIDE_RESUME_M more. The new line, or None to keep this one."""
        a = self.aside
        if a is None or a.stage == "there":
            return None
        s, v, _ = line.profile.at(tau)
        brake = self.config.nav.brake_mps2
        blocked = False
        left = line.length - s  # [m] of the line still to drive
        if len(points) and left > 0.02:
            cx, cy = line.ox + s * line.ux, line.oy + s * line.uy
            dx, dy = points[:, 0] - cx, points[:, 1] - cy
            ahead = dx * line.ux + dy * line.uy
            across = np.abs(dy * line.ux - dx * line.uy)
            # (and what it drives until the next scan)
            scan_s = 1.0 / self.config.sensors.laser_hz
            reach = half_along + v * v / (2 * brake) + ASIDE_FIELD_M + v * scan_s
            if a.held:  # it goes on only once the way is clear by ASIDE_RESUME_M more
                reach = max(reach, half_along + ASIDE_FIELD_M + ASIDE_RESUME_M)
            reach = min(reach, left + half_along + ASIDE_FIELD_M)
            blocked = bool(
                ((ahead > 0.0) & (ahead <= reach) & (across <= half_across + ASIDE_FIELD_M)).any()
            )
        if blocked and not a.held:
            a.held = True
            return self._rest(line, tau)
        if not blocked and a.held and not a.ordered and v < 1e-3:
            a.held = False
            rest = profiles.min_time(s, 0.0, line.length, self.config.rec, tau)
            return replace(line, profile=rest)
        return None

    # ------------------------------------------------------------------ its parts

    def _hold_back(self, lp: LegPlan, tau: float, line: Line) -> Line | None:
        """On its way back onto the leg: once the order makes it wait for a robot at or short
        of where it goes back, it brakes to rest where it is (held, as by its lasers: it
        may be sent aside again from there), and is let go on once the order no longer
        holds it there. (Driving on back until its lasers stopped it, a robot whose order
        had turned to waiting for one coming along the leg stopped 0.2 m from that one.)"""
        a = self.aside
        y = self.order
        assert a is not None
        at = self._on_leg(lp)
        holds = y is not None and y.waits and at is not None and at <= a.s_back + REAIM_M
        if holds and not a.ordered:
            a.ordered = True
            if not a.held or line.profile.at(tau)[1] > 1e-3:  # (at rest, it may turn aside)
                a.held = True
                return self._rest(line, tau)
        if not holds:
            a.ordered = False  # (its lasers' guard lets it go on once nothing stands ahead)
        return None

    def _rest(self, line: Line, tau: float) -> Line:
        """`line` braked to rest from where the robot is on it at `tau`, at the hardest
        braking for an obstacle."""
        s, v, _ = line.profile.at(tau)
        stop = profiles.stop_at(s, v, s, self.config.rec, tau, self.config.nav.brake_mps2)
        return replace(line, profile=stop)

    def _began(
        self,
        run: MissionRun,
        lp: LegPlan,
        enc: Encounter,
        hold_in_m: float,
        tau: float,
        events: list[NavEvent],
    ) -> None:
        """`enc` is the wait the order in force begins: booked to its robot, told."""
        y = self.order
        assert y is not None
        self._wait_for(enc, y.for_robot)
        self.wait = enc
        run.encounters.append(enc)
        events.append(
            YieldStarted(
                tau, lp.index, y.for_robot, y.kind, y.reason, hold_in_m, self.release_tau()
            )
        )

    @staticmethod
    def _wait_for(enc: Encounter, robot: str) -> None:
        """The encounter is a wait for `robot` ("" for none: the grant is not confirmed)."""
        enc.cause = Cause.of_robot(robot) if robot else None

    def _switch(
        self, run: MissionRun, lp: LegPlan, s: float, v: float, tau: float, events: list[NavEvent]
    ) -> None:
        """The robot now yields to another robot than before: the wait so far ends (its
        delay booked to the robot it was for) and a new one begins here, booked to the new
        one and measured against going on as it is now (a queue of robots at a mouth: each
        its own wait, not the whole wait booked to the last)."""
        self.end(tau, s, events)
        enc = Encounter(tau, s, 0.0, 0.0, Profile(tau, s, v, (), ()), action="yield")
        self._began(run, lp, enc, 0.0, tau, events)

    def _go_aside(
        self,
        lp: LegPlan,
        s: float,
        spot: tuple[float, float],
        tau: float,
        line: Line,
        events: list[NavEvent],
    ) -> Line | None:
        """From rest at `s` on the leg, straight to the refuge `spot` (world frame)."""
        c, n = math.cos(lp.heading_rad), math.sin(lp.heading_rad)
        dx, dy = spot[0] - lp.start.x, spot[1] - lp.start.y
        s_at, e_at = dx * c + dy * n, -dx * n + dy * c
        if not 0.05 <= math.hypot(s_at - s, e_at) <= REFUGE_REACH_M:
            return None  # there already, or an order for another place (a stale one)
        self.aside = Aside(s, s_at, e_at, "out")
        out = self._off_leg(lp, s, 0.0, s_at, e_at, tau, line)
        events.append(RefugeTaken(tau, lp.index, spot[0], spot[1]))
        return out

    def _turn_aside(
        self, lp: LegPlan, tau: float, line: Line, events: list[NavEvent]
    ) -> Line | None:
        """Stopped by its lasers on its way back onto the leg, at rest: back to a refuge
        when the order sends it to one (half way back it stood in the way of the robot it
        waits for, whose lasers stopped for it in turn); back onto the leg where the order
        now says, when that is elsewhere (the point it aimed at, chosen when it left the
        refuge, is in front of a robot that has come up behind it since); else it waits
        where it is."""
        a = self.aside
        y = self.order
        s, v, _ = line.profile.at(tau)
        at = self._on_leg(lp)
        if a is None or y is None or v > 1e-3 or at is None:
            return None
        c, n = math.cos(lp.heading_rad), math.sin(lp.heading_rad)
        dx, dy = line.ox + s * line.ux - lp.start.x, line.oy + s * line.uy - lp.start.y
        s0, e0 = dx * c + dy * n, -dx * n + dy * c
        if y.kind == "rejoin":
            s_back = min(max(at, 0.0), lp.distance_m)
            if abs(s_back - a.s_back) <= REAIM_M:
                return None
            a.s_back, a.held = s_back, False
            return self._off_leg(lp, s0, e0, s_back, 0.0, tau, line)
        if y.refuge is None or not y.waits:
            return None
        dx, dy = y.refuge[0] - lp.start.x, y.refuge[1] - lp.start.y
        s_at, e_at = dx * c + dy * n, -dx * n + dy * c
        if not 0.05 <= math.hypot(s_at - s0, e_at - e0) <= REFUGE_REACH_M:
            return None
        self.aside = Aside(a.s_from, s_at, e_at, "out")
        events.append(RefugeTaken(tau, lp.index, y.refuge[0], y.refuge[1]))
        return self._off_leg(lp, s0, e0, s_at, e_at, tau, line)

    def _off_leg(
        self, lp: LegPlan, s0: float, e0: float, s1: float, e1: float, tau: float, line: Line
    ) -> Line:
        """A straight line from (s0, e0) to (s1, e1) in the leg frame, from rest to rest at
        the recommended limits, the heading held where `line` has it now."""
        return Line.offset(lp, s0, e0, s1, e1, line.at(tau).theta, self.config.rec, tau)
