"""Mission planning: feasibility of every leg (t_min), planned profiles, and the margin.

The margin of the paper's section 4 is `deadline - (t + T_rem)`, T_rem the least time to
finish every remaining leg from the current state at the max limits. `remaining_time`
computes T_rem in O(1) from the precomputed suffix sums.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from sim import profiles
from sim.pickling import fast_state
from sim.profiles import MAX, REC, Limits, Profile
from sim.types import Disturbance, MissionSpec, Pose, Waypoint

MAX_WAYPOINTS = 1000
MIN_LEG_M = 0.01  # [m] a shorter leg is a zero-length leg: a mistake in the plan
MAX_LEG_S = 7000.0  # [s] a longer leg is absurd in a fab (and beyond ruckig's range)
MAX_OBSTACLE_M = 20.0  # [m] largest side of a disturbance
MAX_AHEAD_M = 100.0  # [m] farthest a disturbance may appear ahead of the robot
AT_M_TOL_M = 1e-3  # [m] a disturbance's at_m may pass the route's end by this (rounding)


@dataclass(frozen=True, slots=True)
class LegProblem:
    """One thing wrong with a plan, said so that a person can fix it."""

    index: int | None  # 1-based leg (None: the whole mission)
    field: str  # where, e.g. "waypoints[1].duration_s"
    message: str
    t_min_s: float | None = None
    duration_s: float | None = None


class PlanError(ValueError):
    """A mission that cannot be planned; `problems` lists every reason."""

    def __init__(self, problems: list[LegProblem]) -> None:
        super().__init__("; ".join(p.message for p in problems))
        self.problems = problems


@fast_state
@dataclass(frozen=True, slots=True)
class LegPlan:
    """One straight leg of a mission as planned, times in seconds since mission start."""

    index: int  # 1-based
    start: Pose
    end: Waypoint
    distance_m: float
    heading_rad: float  # [rad] direction of travel φ
    duration_s: float
    t_min_s: float  # at the recommended limits
    t_min_max_s: float  # at the max limits
    planned_start_s: float
    planned_end_s: float
    profile: Profile  # the planned profile, absolute mission time


@fast_state
@dataclass(frozen=True, slots=True)
class MissionPlan:
    """Every leg planned; `deadline_s` is when the mission must end (the planned end of
    the last leg, unless `on_schedule` gave it a deadline of its own)."""

    legs: tuple[LegPlan, ...]
    deadline_s: float
    margin_start_s: float
    max_limits: Limits = MAX
    _suffix_max_s: tuple[float, ...] = field(default=(), repr=False, compare=False)

    def remaining_time(self, leg: int, s_m: float, v_mps: float) -> float:
        """T_rem [s]: least time to finish leg `leg` (0-based) from position `s_m` along it
        at speed `v_mps`, then every later leg, at the max limits."""
        lp = self.legs[leg]
        here = profiles.min_time_s(s_m, v_mps, lp.distance_m, self.max_limits)
        return here + self._suffix_max_s[leg + 1]

    @property
    def min_duration_s(self) -> float:
        """[s] least time for every leg at the max limits, each from rest to rest."""
        return self._suffix_max_s[0]

    def remaining_after(self, leg: int) -> float:
        """[s] least time for the legs after `leg` (0-based) at the max limits."""
        return self._suffix_max_s[leg + 1]

    def margin(self, t_s: float, leg: int, s_m: float, v_mps: float) -> float:
        """margin(t) = deadline - (t + T_rem(t)) [s]."""
        return self.deadline_s - (t_s + self.remaining_time(leg, s_m, v_mps))


def on_schedule(plan: MissionPlan, deadline_s: float) -> MissionPlan:
    """The plan of a mission that must end by `deadline_s` [s since its start].

    The margin and the lateness count from `deadline_s`. When it falls before the last
    leg's planned end, the mission starts behind its schedule: every leg is planned that
    much earlier, so that the robot recovers the late start at the max limits as it
    recovers any delay. When it falls after, the legs keep their planned times (the robot
    does not wait for its schedule to come). Idempotent.
    """
    late_s = plan.legs[-1].planned_end_s - deadline_s
    legs = plan.legs
    if late_s > 0:
        legs = tuple(
            replace(
                leg,
                planned_start_s=leg.planned_start_s - late_s,
                planned_end_s=leg.planned_end_s - late_s,
                profile=replace(leg.profile, t0=leg.profile.t0 - late_s),
            )
            for leg in plan.legs
        )
    if late_s <= 0 and deadline_s == plan.deadline_s:
        return plan
    return replace(
        plan, legs=legs, deadline_s=deadline_s, margin_start_s=deadline_s - plan.min_duration_s
    )


def _finite(value: float, where: str, problems: list[LegProblem], index: int | None) -> bool:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        problems.append(LegProblem(index, where, f"{where} must be a finite number, got {value!r}"))
        return False
    return True


def _check_disturbance(i: int, d: Disturbance, problems: list[LegProblem]) -> None:
    where = f"disturbances[{i}]"
    ok = all(
        _finite(getattr(d, name), f"{where}.{name}", problems, None)
        for name in ("at_s", "width_m", "depth_m", "offset_m", "yaw_rad")
    )
    for name in ("lifetime_s", "ahead_m", "x", "y", "at_m"):
        value = getattr(d, name)
        if value is not None:
            ok = _finite(value, f"{where}.{name}", problems, None) and ok
    if not ok:
        return
    if d.at_s < 0:
        problems.append(LegProblem(None, f"{where}.at_s", f"{where}.at_s must be >= 0 s"))
    for name in ("width_m", "depth_m"):
        value = getattr(d, name)
        if not 0 < value <= MAX_OBSTACLE_M:
            problems.append(
                LegProblem(
                    None, f"{where}.{name}", f"{where}.{name} must be in (0, {MAX_OBSTACLE_M}] m"
                )
            )
    if d.lifetime_s is not None and d.lifetime_s <= 0:
        problems.append(
            LegProblem(None, f"{where}.lifetime_s", f"{where}.lifetime_s must be > 0 s or null")
        )
    placed_ahead = d.ahead_m is not None
    placed_at = d.x is not None and d.y is not None
    if placed_ahead == placed_at or (not placed_at and (d.x is not None or d.y is not None)):
        problems.append(
            LegProblem(None, where, f"{where} needs either ahead_m, or both x and y (not both)")
        )
    if d.at_m is not None and (d.at_m < 0 or d.ahead_m is None):
        problems.append(
            LegProblem(None, f"{where}.at_m", f"{where}.at_m must be >= 0 m, and goes with ahead_m")
        )
    if d.ahead_m is not None and not 0 <= d.ahead_m <= MAX_AHEAD_M:
        problems.append(
            LegProblem(
                None, f"{where}.ahead_m", f"{where}.ahead_m must be in [0, {MAX_AHEAD_M:g}] m"
            )
        )


def plan_mission(spec: MissionSpec, rec: Limits = REC, max_: Limits = MAX) -> MissionPlan:
    """Check every leg and plan it; raise PlanError listing every problem at once."""
    problems = _input_problems(spec)
    if problems:
        raise PlanError(problems)
    legs, route_m = _plan_legs(spec, rec, max_, problems)
    problems.extend(_beyond_route(spec, route_m))
    if problems:
        raise PlanError(problems)
    suffix = [0.0] * (len(legs) + 1)
    for j in range(len(legs) - 1, -1, -1):
        suffix[j] = suffix[j + 1] + legs[j].t_min_max_s
    deadline = legs[-1].planned_end_s
    return MissionPlan(
        legs=tuple(legs),
        deadline_s=deadline,
        margin_start_s=deadline - suffix[0],
        max_limits=max_,
        _suffix_max_s=tuple(suffix),
    )


def _input_problems(spec: MissionSpec) -> list[LegProblem]:
    """Every number of `spec` that is not finite, and every disturbance out of its bounds;
    raises PlanError at once for a mission without 1 to `MAX_WAYPOINTS` waypoints."""
    n = len(spec.waypoints)
    if not 1 <= n <= MAX_WAYPOINTS:
        raise PlanError(
            [
                LegProblem(
                    None,
                    "waypoints",
                    f"a mission needs 1 to {MAX_WAYPOINTS} waypoints, got {n}",
                )
            ]
        )
    problems: list[LegProblem] = []
    for name in ("x", "y", "theta"):
        _finite(getattr(spec.start, name), f"start.{name}", problems, None)
    for i, wp in enumerate(spec.waypoints):
        for name in ("x", "y", "theta", "duration_s"):
            _finite(getattr(wp, name), f"waypoints[{i}].{name}", problems, i + 1)
    for i, d in enumerate(spec.disturbances):
        _check_disturbance(i, d, problems)
    return problems


def _plan_legs(
    spec: MissionSpec, rec: Limits, max_: Limits, problems: list[LegProblem]
) -> tuple[list[LegPlan], float]:
    """Every feasible leg planned one after the other, the others' problems added to
    `problems`; and [m] the route's length, the legs' lengths summed."""
    legs: list[LegPlan] = []
    start = spec.start
    t = 0.0
    route_m = 0.0  # [m] the legs' lengths summed, for the disturbances' at_m
    for i, wp in enumerate(spec.waypoints):
        leg = _plan_leg(i, start, wp, t, rec, max_)
        if isinstance(leg, LegPlan):
            legs.append(leg)
        else:
            problems.append(leg)
        t += wp.duration_s if math.isfinite(wp.duration_s) else 0.0
        route_m += math.hypot(wp.x - start.x, wp.y - start.y)
        start = Pose(wp.x, wp.y, wp.theta)
    return legs, route_m


def _plan_leg(
    i: int, start: Pose, wp: Waypoint, t: float, rec: Limits, max_: Limits
) -> LegPlan | LegProblem:
    """Leg `i` (0-based) from `start` to `wp`, to start at `t` [s]: planned, or what is
    wrong with it."""
    index = i + 1
    dx, dy = wp.x - start.x, wp.y - start.y
    dist = math.hypot(dx, dy)
    where = f"waypoints[{i}]"
    tmin = profiles.t_min(dist, rec)
    tmax = profiles.t_min(dist, max_)
    if dist < MIN_LEG_M:
        return LegProblem(
            index,
            where,
            f"leg {index} has zero length: waypoint {i} is where the robot already is "
            f"({wp.x:g}, {wp.y:g}); remove it or move it",
        )
    if not 0 < wp.duration_s <= MAX_LEG_S:
        return LegProblem(
            index,
            f"{where}.duration_s",
            f"leg {index}: duration_s must be in (0, {MAX_LEG_S:.0f}] s, got {wp.duration_s:g}",
            tmin,
            wp.duration_s,
        )
    if wp.duration_s < tmin - 1e-9:
        return LegProblem(
            index,
            f"{where}.duration_s",
            f"leg {index} needs at least {tmin:.2f} s at the recommended limits; "
            f"{wp.duration_s:g} s was planned",
            tmin,
            wp.duration_s,
        )
    return LegPlan(
        index=index,
        start=start,
        end=wp,
        distance_m=dist,
        heading_rad=math.atan2(dy, dx),
        duration_s=wp.duration_s,
        t_min_s=tmin,
        t_min_max_s=tmax,
        planned_start_s=t,
        planned_end_s=t + wp.duration_s,
        profile=profiles.rest_to_rest(dist, wp.duration_s, rec, t0=t),
    )


def _beyond_route(spec: MissionSpec, route_m: float) -> list[LegProblem]:
    """The disturbances whose `at_m` lies beyond the end of the route, `route_m` [m] long."""
    problems: list[LegProblem] = []
    at_most_m = math.floor(route_m * 100) / 100  # [m] to the centimetre, never beyond
    for i, d in enumerate(spec.disturbances):
        if d.at_m is not None and d.at_m > route_m + AT_M_TOL_M:
            where = f"disturbances[{i}].at_m"
            problems.append(
                LegProblem(
                    None,
                    where,
                    f"{where} is {d.at_m:g} m, beyond the end of the route: it is {route_m:.3f} m "
                    f"long from where the mission starts ({spec.start.x:.2f}, "
                    f"{spec.start.y:.2f}), its legs' lengths summed; give at most "
                    f"{at_most_m:.2f} m",
                )
            )
    return problems


def check_on_map(spec: MissionSpec, fab_map: Any, half_width_m: float = 0.3) -> list[LegProblem]:
    """Problems with where the mission goes on `fab_map` (a `sim.fabmap.FabMap`): the start
    and every waypoint on free floor, every leg clear of the equipment."""
    problems: list[LegProblem] = []
    if not fab_map.is_free(spec.start.x, spec.start.y, 0.0):
        problems.append(
            LegProblem(
                None,
                "start",
                f"the start ({spec.start.x:g}, {spec.start.y:g}) is not on free floor of map "
                f"{fab_map.name!r}",
            )
        )
    prev = (spec.start.x, spec.start.y)
    for i, wp in enumerate(spec.waypoints):
        here = (wp.x, wp.y)
        if not fab_map.is_free(wp.x, wp.y, 0.0):
            problems.append(
                LegProblem(
                    i + 1,
                    f"waypoints[{i}]",
                    f"waypoint {i} ({wp.x:g}, {wp.y:g}) is outside map {fab_map.name!r} or "
                    "inside a fixture",
                )
            )
        elif not fab_map.segment_is_free(prev, here, half_width_m):
            problems.append(
                LegProblem(
                    i + 1,
                    f"waypoints[{i}]",
                    f"leg {i + 1} from ({prev[0]:g}, {prev[1]:g}) to ({wp.x:g}, {wp.y:g}) runs "
                    f"through equipment or a wall of map {fab_map.name!r}",
                )
            )
        prev = here
    return problems
