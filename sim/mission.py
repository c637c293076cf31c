"""A mission under way: its plan, the current leg, the delay recovery (paper section 4)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from sim import profiles
from sim.causes import Cause, text_of
from sim.events import ProfileReason, SpeedProfile
from sim.planning import MissionPlan
from sim.profiles import Limits, Profile
from sim.types import Action, Disturbance, MissionSpec

MARGIN_DECIMALS = 6  # [s] the margin is reported to the microsecond


@dataclass(slots=True)
class Encounter:
    """What the navigator knows of one obstacle it met on the way."""

    at_s: float  # [s] mission time it was seen
    s_near: float  # [m] along the leg, its nearest face
    e_lo: float  # [m] lateral extent seen, path frame (left positive)
    e_hi: float
    ref_profile: Profile  # the leg profile in force when it was seen (for its delay)
    action: Action | None = None
    delay_s: float | None = None
    cause: Cause | None = None  # what it is (a robot, an obstacle), if known
    standing_checked: bool = False  # looked at again once that robot stood for good
    seen: set[str] = field(default_factory=set)
    """The fab's obstacles (ids, robots aside) the lasers saw in the way while the robot
    dealt with this one, this one included: a cluster passed in one bypass is several."""

    @property
    def robot(self) -> str | None:
        """The robot it is, when it is one."""
        return None if self.cause is None else self.cause.robot_id


@dataclass(slots=True)
class MissionRun:
    """A mission under way, from its start to its end (completed or cancelled)."""

    id: str
    spec: MissionSpec
    plan: MissionPlan
    t0: float  # [s] robot clock at mission start
    max_limits: Limits  # the limits a delay is recovered with
    leg_i: int = 0
    leg_profile: Profile | None = None  # the current leg's profile in force
    leg_results: list[dict[str, Any]] = field(default_factory=list)
    encounters: list[Encounter] = field(default_factory=list)
    pending: list[tuple[int, Disturbance]] = field(default_factory=list)
    """The mission's scripted disturbances not yet appeared, by time: (index, disturbance)."""
    _margin: float = 0.0  # [s] `margin_s` as last computed or set
    end_s: float | None = None
    status: str = "running"  # running | completed | cancelled
    _margin_at: tuple[float, int, float, float] | None = None
    """(mission time [s], leg (0-based), position along it [m], speed [m/s]) of a margin
    not computed yet: `defer_margin`'s, until `margin_s` is read or set."""

    @property
    def margin_s(self) -> float:
        """[s] the compensable-delay margin (`MissionPlan.margin`) as the navigator last
        set it, to `MARGIN_DECIMALS`; computed when read after `defer_margin`."""
        at = self._margin_at
        if at is not None:
            self._margin = round(self.plan.margin(*at), MARGIN_DECIMALS) + 0.0
            self._margin_at = None
        return self._margin

    @margin_s.setter
    def margin_s(self, value: float) -> None:
        self._margin = value
        self._margin_at = None

    def defer_margin(self, tau: float, leg: int, s_m: float, v_mps: float) -> None:
        """The margin is now `plan.margin(tau, leg, s_m, v_mps)` to `MARGIN_DECIMALS`,
        computed only if it is read before it is set again (most periods it is not)."""
        self._margin_at = (tau, leg, s_m, v_mps)

    def __getstate__(self) -> tuple[None, dict[str, Any]]:
        # The state of a MissionRun whose margin was a plain field: the same checkpoint bytes.
        return None, {name: getattr(self, name) for name in _STATE_NAMES}

    def __setstate__(self, state: tuple[None, dict[str, Any]]) -> None:
        self._margin_at = None
        for name, value in state[1].items():
            setattr(self, name, value)

    @classmethod
    def start(
        cls, mission_id: str, spec: MissionSpec, plan: MissionPlan, t0: float, max_limits: Limits
    ) -> MissionRun:
        run = cls(mission_id, spec, plan, t0, max_limits)
        run.pending = sorted(enumerate(spec.disturbances), key=lambda p: p[1].at_s)
        run.margin_s = plan.margin_start_s
        return run

    @property
    def running(self) -> bool:
        return self.status == "running"

    def due_disturbances(self, tau: float, route_m: float = 0.0) -> list[tuple[int, Disturbance]]:
        """The scripted disturbances due by mission time `tau` with the robot `route_m`
        along its route, taken off the pending list (which is in `at_s` order)."""
        if not self.pending or self.pending[0][1].at_s > tau + 1e-9:
            return []
        due = [
            p
            for p in self.pending
            if p[1].at_s <= tau + 1e-9 and (p[1].at_m is None or p[1].at_m <= route_m + 1e-9)
        ]
        if due:
            taken = {i for i, _ in due}
            self.pending = [p for p in self.pending if p[0] not in taken]
        return due

    def route_m(self, x: float, y: float) -> float:
        """[m] how far along its route a robot at (x, y) is: the legs done, and its
        projection on the current leg's line."""
        lp = self.plan.legs[self.leg_i]
        done = sum(leg.distance_m for leg in self.plan.legs[: self.leg_i])
        ux, uy = math.cos(lp.heading_rad), math.sin(lp.heading_rad)
        s = (x - lp.start.x) * ux + (y - lp.start.y) * uy
        return done + min(max(s, 0.0), lp.distance_m)

    def lateness_s(self) -> float:
        """[s] final once ended, else predicted from the margin."""
        if self.end_s is not None:
            return max(0.0, self.end_s - self.plan.deadline_s)
        return max(0.0, -self.margin_s)

    def replan(
        self, leg_i: int, s0: float, v0: float, tau: float, late_start: bool = False
    ) -> Profile:
        """The profile that recovers a delay from (s0, v0) at tau, with the max limits.

        `deadline` spends the least speed on a delay met within a leg: it ends that leg at its
        planned end. A leg that starts late (the previous one could not absorb its delay even
        at the max limits) joins the plan as early as it can under both policies: coasting on
        the slack left would leave none for the next disturbance."""
        lp = self.plan.legs[leg_i]
        lim = self.max_limits
        if self.spec.policy == "asap" or late_start:
            return profiles.catch_up(lp.profile, s0, v0, tau, lp.distance_m, lim)
        remaining = lp.planned_end_s - tau
        if profiles.min_time_s(s0, v0, lp.distance_m, lim) < remaining:
            return profiles.fit_duration(s0, v0, lp.distance_m, remaining, lim, tau)
        return profiles.min_time(s0, v0, lp.distance_m, lim, tau)

    def predicted_profile(self, tau: float) -> tuple[list[float], list[float]]:
        """The reference speed from `tau` to the end if nothing else happens: breakpoints
        of a piecewise-linear v(t) (mission time)."""
        assert self.leg_profile is not None
        ts: list[float] = []
        vs: list[float] = []

        def add(p: Profile, t_from: float) -> None:
            tb, _, vb = p.boundaries
            if t_from > tb[0]:
                ts.append(t_from)
                vs.append(p.at(t_from)[1])
            for t, v in zip(tb, vb, strict=True):
                if t >= t_from:
                    ts.append(t)
                    vs.append(v)

        add(self.leg_profile, tau)
        t_end = self.leg_profile.t_end
        for j in range(self.leg_i + 1, len(self.plan.legs)):
            lp = self.plan.legs[j]
            if t_end <= lp.planned_start_s + 1e-6:
                p = lp.profile
            else:
                p = self.replan(j, 0.0, 0.0, t_end, late_start=True)
            add(p, p.t0)
            t_end = p.t_end
        return [round(t, 4) for t in ts], [round(max(v, 0.0), 4) for v in vs]

    def profile_event(self, tau: float, reason: ProfileReason) -> SpeedProfile:
        ts, vs = self.predicted_profile(tau)
        return SpeedProfile(tau, reason, tuple(ts), tuple(vs))

    def record_leg(self, end_s: float) -> dict[str, Any]:
        """The current leg ended at `end_s`: its result, kept."""
        lp = self.plan.legs[self.leg_i]
        result = {
            "index": lp.index,
            "planned_end_s": lp.planned_end_s,
            "actual_end_s": end_s,
            "lateness_s": max(0.0, end_s - lp.planned_end_s),
        }
        self.leg_results.append(result)
        return result

    def complete(self, end_s: float) -> None:
        self.status = "completed"
        self.end_s = end_s
        self.margin_s = self.plan.deadline_s - end_s

    def obstacle_summary(self) -> list[dict[str, Any]]:
        return [
            {"at_s": round(o.at_s, 3), "action": o.action, "delay_s": o.delay_s}
            for o in self.encounters
            if o.action != "yield"
        ]

    def delays(self) -> list[dict[str, Any]]:
        """Every delay met so far with its cause: obstacles and yields, in order."""
        return [
            {
                "cause": text_of(o.cause),
                "action": o.action,
                "at_s": round(o.at_s, 3),
                "delay_s": o.delay_s,
            }
            for o in self.encounters
            if o.delay_s is not None
        ]


_STATE_NAMES = tuple(
    "margin_s" if f.name == "_margin" else f.name
    for f in fields(MissionRun)
    if f.name != "_margin_at"
)
"""A MissionRun's pickled state, by name: its fields, the margin under its public name."""
