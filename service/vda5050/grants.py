"""A VDA 5050 vehicle in the traffic rules: its state as an agent's, and its base released
only as far as its traffic order lets it go.

The vehicle is an agent like a simulated robot: its reported pose, the route left of its
running order, its margin and its predictions at its own limits go into the shared world
(`sim.shared.RobotState`), so the rules decide for it and the simulated robots' lasers see
its chassis. Its traffic order (`sim.traffic.Yield`, or none) becomes the end of its base:
a node at the hold point short of a stretch it does not hold, the rest of the route as the
horizon; a grant further on is an order update that releases more. A base once released
is never taken back (VDA 5050 lets an update only extend it), and a vehicle cannot be sent
to a refuge (`RobotState.steerable` False).
"""

from __future__ import annotations

from service.vda5050.orders import Point
from service.vda5050.vehicle import RunningOrder, Vehicle
from service.workers.protocol import EventRec
from sim import profiles
from sim.profiles import Limits
from sim.shared import STILL_MPS, RobotState
from sim.traffic import RouteLeg, TrafficParams, Yield

MIN_STEP_M = 1.0  # [m] a hold moved on by less than this past the base's end waits
AT_NODE_M = 0.05  # [m] a hold this near a waypoint is that waypoint
AT_HOLD_M = 1.0  # [m] a vehicle standing this near its base's end waits there
# [m] the rules look this far along a route (`Traffic._sample`): a base goes no further
# ahead of the vehicle, since a stretch beyond is one they have not decided on
LOOK_M = TrafficParams().horizon_s * TrafficParams().cruise_mps
LOOK_STEP_M = 5.0  # [m] a base that far ahead is extended once it can gain this much


def _along(o: RunningOrder, key: tuple[int, float]) -> float:
    """[m] along the order's route from the mission's start to the place `key`."""
    legs_done, s_m = key
    return sum(leg.length_m for leg in o.legs[:legs_done]) + s_m


def _point_at(o: RunningOrder, along_m: float) -> Point:
    """The point on the way `along_m` [m] from the mission's start (within the route)."""
    for i, leg in enumerate(o.legs):
        if along_m < leg.length_m:
            f = along_m / leg.length_m if leg.length_m > 0 else 0.0
            x, y = leg.x0 + f * (leg.x1 - leg.x0), leg.y0 + f * (leg.y1 - leg.y0)
            return Point(x, y, None, i, along_m, hold=True)
        along_m -= leg.length_m
    return o.points[-1]


def extend(o: RunningOrder, y: Yield | None, here: tuple[int, float]) -> int | None:
    """Release `o`'s route as far as the traffic order `y` lets the vehicle go (None:
    to its end), and no further than LOOK_M ahead of the vehicle's place `here`: the
    points beyond the base up to there (the end a point of its own unless it is a
    waypoint) join the base. The index of the base's last point before (the update's
    first node), or None when nothing is released (no further than the base's end, by
    MIN_STEP_M for a hold, by LOOK_STEP_M for the look ahead, or a hold on no leg left)."""
    end = o.base[-1]
    rest = o.horizon()
    if not rest:
        return None
    target, point = rest[-1].key, None
    step = 0.0
    if y is not None:
        i = y.hold.leg - 1  # the mission's leg, 0-based (`RouteLeg.index` is from 1)
        if not 0 <= i < len(o.legs) or i < o.legs_done:
            return None
        length = o.legs[i].length_m
        s = min(max(y.hold.s_m, 0.0), length)
        if s >= length - AT_NODE_M:
            target = (i + 1, 0.0)
        elif s <= AT_NODE_M:
            target = (i, 0.0)
        else:
            target = (i, s)
            point = Point(y.hold.x, y.hold.y, None, i, s, hold=True)
            step = MIN_STEP_M
    look = _along(o, here) + LOOK_M
    if look < _along(o, target):
        point = _point_at(o, look)
        target, step = point.key, LOOK_STEP_M
    gained = _along(o, target) - _along(o, end.key)
    if gained <= 0.0 or gained < step:
        return None
    new = [p for p in rest if p.key <= target]
    if point is not None and (not new or new[-1].key < target):
        new.append(point)
    stitch = len(o.base) - 1
    o.base.extend(new)
    return stitch


def eta(o: RunningOrder, s_m: float, v_mps: float, lim: Limits) -> tuple[tuple[float, float], ...]:
    """(along [m] from the vehicle, in [s] from now) at each node of the route left: the
    current leg from `s_m` [m] along it at `v_mps` [m/s], every later one from rest to
    rest, at `lim` (as its margin's T_rem)."""
    out = [(0.0, 0.0)]
    along, t = 0.0, 0.0
    for k, leg in enumerate(o.legs[o.legs_done :]):
        s0, v0 = (s_m, v_mps) if k == 0 else (0.0, 0.0)
        t += profiles.min_time_s(s0, v0, leg.length_m, lim)
        along += leg.length_m - s0
        if along > out[-1][0]:
            out.append((along, t))
    return tuple(out)


def _speed(v: Vehicle, now_world: float) -> float:
    """[m/s] as the rules take it: 0 when paused or stale."""
    moving = v.driving and not v.paused and not v.stale(now_world)
    return v.speed_mps if moving else 0.0


def _at_base_end(v: Vehicle, now_world: float) -> tuple[float, float] | None:
    """On a mission with legs left, after it said where it is: how far along its current
    leg it is [m], and how far short of its base's end [m] (negative past it)."""
    o, pose = v.order, v.pose
    if o is None or pose is None or o.legs_done >= len(o.legs):
        return None
    i = o.legs_done
    s_m = o.legs[i].along(pose.x, pose.y)
    return s_m, _along(o, o.base[-1].key) - _along(o, (i, s_m))


def _waits_at_end(v: Vehicle, to_end_m: float, speed: float) -> bool:
    """Whether it stands at the end of its base with the horizon left (`yielding`)."""
    o = v.order
    return o is not None and o.held and speed < STILL_MPS and abs(to_end_m) <= AT_HOLD_M


def robot_state(v: Vehicle, now_world: float) -> RobotState | None:
    """The vehicle as the shared world keeps a robot, at world time `now_world` [s]: its
    pose as reported, and on a mission the route left, its margin, its predictions and
    whether it waits at the end of its base for a grant. None before it said where it is."""
    pose = v.pose
    if pose is None:
        return None
    speed = _speed(v, now_world)
    o = v.order
    where = _at_base_end(v, now_world)
    if o is None or where is None:
        return RobotState(v.robot_id, pose.x, pose.y, pose.theta, speed, now_world, steerable=False)
    s_m, to_end = where
    i = o.legs_done
    route = tuple(
        RouteLeg(o.plan.legs[j].index, leg.x0, leg.y0, leg.x1, leg.y1)
        for j, leg in enumerate(o.legs)
        if j >= i
    )
    found = v.margin(now_world)
    lim, _ = v.limits
    lim = Limits(min(lim.v_mps, o.max_speed_mps), lim.a_mps2, lim.d_mps2)
    return RobotState(
        v.robot_id,
        pose.x,
        pose.y,
        pose.theta,
        speed,
        now_world,
        found[0] if found is not None else None,
        route,
        s_m,
        _waits_at_end(v, to_end, speed),
        None,
        eta(o, s_m, speed, lim),
        steerable=False,
    )


def wait_events(v: Vehicle, y: Yield | None, now_world: float) -> list[EventRec]:
    """The vehicle's waits for other robots as a simulated robot's worker reports its own:
    `yield_started` once it stands at the end of its base (`RobotState.yielding`) on an
    order to wait for a robot, `yield_ended` once that wait is over (it goes on, or waits
    for another), with the time it stood as its delay. The mission's lateness is then
    booked to that robot (`robot:<id>`), as for a simulated robot. Called at every relay:
    it reads where the vehicle stands, never its margin or predictions."""
    o = v.order
    if o is None:
        return []
    where = _at_base_end(v, now_world)
    to_end = where[1] if where is not None else 0.0
    standing = where is not None and _waits_at_end(v, to_end, _speed(v, now_world))
    other = y.for_robot if y is not None and y.waits and y.for_robot and standing else None
    if other == o.waiting_for:
        return []
    t_s = now_world - o.started_world
    out: list[EventRec] = []
    if o.waiting_for is not None:
        stood = round(now_world - o.waiting_since_world, 3)
        data: dict[str, object] = {"for_robot": o.waiting_for, "delay_s": stood}
        out.append(v.event(o, t_s, "yield_ended", data))
    if other is not None and y is not None:
        started: dict[str, object] = {
            "leg": o.plan.legs[o.legs_done].index,
            "for_robot": other,
            "kind": y.kind,
            "reason": y.reason,
            "hold_in_m": round(max(0.0, to_end), 3),
            "release_t_s": round(y.release_s - o.started_world, 3),
        }
        out.append(v.event(o, t_s, "yield_started", started))
    o.waiting_for = other
    o.waiting_since_world = now_world
    return out
