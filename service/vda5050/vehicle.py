"""One VDA 5050 vehicle as ontime follows it: its messages become the workers' records.

Its `state` and `visualization` give the pose and the velocity; the order ontime sent it
gives the route, so the position is projected on the current edge and the margin is the
paper's, `deadline - (t + T_rem)`, T_rem the least time to finish the route from there at
the vehicle's own limits (its factsheet's, each edge's maxSpeed a cap). Between two
messages the position is extrapolated at the reported speed; once the vehicle has been
silent longer than it said it would be, it is `stale` and counted as standing still, so
its margin keeps falling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from service.vda5050.ids import VehicleId
from service.vda5050.messages import (
    AgvPosition,
    Factsheet,
    State,
    VehicleVelocity,
    Visualization,
)
from service.vda5050.orders import Point, waypoints
from service.workers.protocol import (
    HISTORY,
    PUBLISH,
    EventRec,
    Record,
    StartedRec,
    StartFailedRec,
    TelemetryRec,
    TelemetrySample,
)
from sim import profiles
from sim.planning import MissionPlan, on_schedule
from sim.profiles import MAX, Limits
from sim.types import Mode, Pose

DEFAULT_STALE_S = 3.0  # [s] silence that makes a vehicle stale when it stated no interval
STALE_VISUALIZATIONS = 3  # visualization intervals of silence that make a vehicle stale
# the error types with which a vehicle refuses an order (VDA 5050 2.0, section 6.10.6)
ORDER_REFUSALS = frozenset({"orderError", "orderUpdateError", "noRouteError", "validationError"})
LimitsSource = Literal["factsheet", "default"]


@dataclass(frozen=True, slots=True)
class Leg:
    """One edge of the route as ontime sent it, world frame."""

    x0: float  # [m] start
    y0: float  # [m]
    x1: float  # [m] end
    y1: float  # [m]
    length_m: float

    def along(self, x: float, y: float) -> float:
        """[m] the point (x, y) projected on the leg, from its start, within [0, length]."""
        if self.length_m <= 0:
            return 0.0
        s = ((x - self.x0) * (self.x1 - self.x0) + (y - self.y0) * (self.y1 - self.y0)) / (
            self.length_m
        )
        return min(max(s, 0.0), self.length_m)


@dataclass(slots=True)
class RunningOrder:
    """The order of the mission the vehicle runs: ids, route and schedule."""

    mission_id: str
    order_id: str
    order_update_id: int
    plan: MissionPlan  # on the mission's schedule from `started_world`
    legs: tuple[Leg, ...]
    started_world: float  # [s] world time of t_s = 0: when the order went out
    max_speed_mps: float  # [m/s] the edges' maxSpeed
    accepted: bool = False  # the vehicle reported the order as its own
    legs_done: int = 0
    from_leg: int = 0  # the mission's leg (0-based) the order's first edge drives
    sent: int = 1  # orders sent for the mission (another when the vehicle lost one)
    leg_ends_s: list[float] = field(default_factory=list)  # [s] mission time of each end
    # the order's points from its start: the route's, then the base as released so far
    # (the i-th has sequenceId 2 i; a hold short of a stretch is a point of its own)
    points: list[Point] = field(default_factory=list)
    base: list[Point] = field(default_factory=list)
    routed_world: float = -math.inf  # [s] world time its route was last set (sent anew)
    # the robot it stands waiting for at the end of its base (a yield), and since when
    waiting_for: str | None = None
    waiting_since_world: float = 0.0  # [s] world time

    def horizon(self) -> list[Point]:
        """The route's points beyond the base: not released yet."""
        end = self.base[-1].key
        return [p for p in self.points if p.key > end]

    @property
    def held(self) -> bool:
        """Its base ends short of the route's end: it waits there for a grant."""
        return bool(self.horizon())

    def reached(self, sequence_id: int) -> int:
        """The mission's legs done once the vehicle has reached the base node
        `sequence_id`."""
        i = sequence_id // 2
        if sequence_id < 0 or i >= len(self.base):
            return self.legs_done
        return self.base[i].legs_done

    @property
    def deadline_s(self) -> float:
        return self.plan.deadline_s

    @classmethod
    def of_plan(
        cls,
        mission_id: str,
        plan: MissionPlan,
        deadline_world_s: float,
        now_world: float,
        max_speed_mps: float,
    ) -> RunningOrder:
        """The order of a mission that starts now, due by world time `deadline_world_s`:
        its plan on that schedule (`sim.planning.on_schedule`, as the fleet runs it)."""
        scheduled = on_schedule(plan, deadline_world_s - now_world)
        legs = tuple(
            Leg(leg.start.x, leg.start.y, leg.end.x, leg.end.y, leg.distance_m)
            for leg in scheduled.legs
        )
        points = waypoints(scheduled)
        return cls(
            mission_id,
            mission_id,
            0,
            scheduled,
            legs,
            now_world,
            max_speed_mps,
            points=points,
            base=points[:1],
            routed_world=now_world,
        )


class Vehicle:
    """What ontime knows of one vehicle, and the records its messages make."""

    def __init__(self, robot_id: str, vehicle: VehicleId, map_id: str) -> None:
        self.robot_id = robot_id
        self.id = vehicle
        self.map_id = map_id
        self.version = "2.0.0"  # the vehicle's, once it has spoken; ontime answers in it
        self.k = 0  # records made, the `k` of each (as a worker's step count)
        self.pose: Pose | None = None
        self.velocity = (0.0, 0.0, 0.0)  # [m/s, m/s, rad/s] world frame
        self.speed_mps = 0.0
        self.heard_world: float | None = None  # [s] world time of its last message
        self.moved_world: float | None = None  # [s] world time of its last position
        self.driving = False
        self.paused = False
        self.connection: str | None = None
        self.fatal: tuple[str, ...] = ()  # its FATAL errors' types
        self.factsheet: Factsheet | None = None
        self.order: RunningOrder | None = None
        self.order_header_id: int | None = None  # the headerId of the last order sent
        self.lost_order = False  # its last state has not the order it had accepted

    # --- what it can do -----------------------------------------------------------

    @property
    def limits(self) -> tuple[Limits, LimitsSource]:
        """Its motion limits: the factsheet's, or ontime's max limits until one came."""
        pp = self.factsheet.physical_parameters if self.factsheet is not None else None
        if pp is not None and all(
            math.isfinite(v) and v > 0
            for v in (pp.speed_max, pp.acceleration_max, pp.deceleration_max)
        ):
            return Limits(pp.speed_max, pp.acceleration_max, pp.deceleration_max), "factsheet"
        return MAX, "default"

    @property
    def stale_after_s(self) -> float:
        """[s] silence after which it is stale: its stated state interval, or three of its
        visualization intervals, whichever is shorter."""
        t = self.factsheet.protocol_limits if self.factsheet is not None else None
        timing = t.timing if t is not None else None
        bounds = []
        if timing is not None and timing.default_state_interval:
            bounds.append(timing.default_state_interval)
        if timing is not None and timing.visualization_interval:
            bounds.append(STALE_VISUALIZATIONS * timing.visualization_interval)
        bounds = [b for b in bounds if math.isfinite(b) and b > 0]
        return min(bounds) if bounds else DEFAULT_STALE_S

    def stale(self, now_world: float) -> bool:
        return self.heard_world is None or now_world - self.heard_world > self.stale_after_s

    # --- what it says ---------------------------------------------------------------

    def heard(self, version: str, now_world: float) -> None:
        self.version = version
        self.heard_world = now_world

    def on_motion(
        self, pos: AgvPosition | None, vel: VehicleVelocity | None, now_world: float
    ) -> None:
        if pos is not None and pos.position_initialized:
            self.pose = Pose(pos.x, pos.y, pos.theta)
            self.moved_world = now_world
        if vel is not None and self.pose is not None:
            vx, vy = vel.vx or 0.0, vel.vy or 0.0  # vehicle frame
            c, s = math.cos(self.pose.theta), math.sin(self.pose.theta)
            self.velocity = (c * vx - s * vy, s * vx + c * vy, vel.omega or 0.0)
            self.speed_mps = math.hypot(vx, vy)

    def on_visualization(self, msg: Visualization, now_world: float) -> list[Record]:
        self.heard(msg.version, now_world)
        self.on_motion(msg.agv_position, msg.velocity, now_world)
        return self.telemetry(now_world)

    def on_factsheet(self, msg: Factsheet, now_world: float) -> None:
        self.heard(msg.version, now_world)
        self.factsheet = msg

    def on_state(self, msg: State, now_world: float) -> list[Record]:
        self.heard(msg.version, now_world)
        self.on_motion(msg.agv_position, msg.velocity, now_world)
        self.driving = msg.driving
        self.paused = bool(msg.paused)
        self.fatal = tuple(e.error_type for e in msg.errors if e.error_level == "FATAL")
        if not msg.driving:
            self.speed_mps = 0.0
            self.velocity = (0.0, 0.0, 0.0)
        out: list[Record] = []
        o = self.order
        self.lost_order = False
        if o is not None and msg.order_id == o.order_id:
            o.accepted = True
            out += self._progress(o, msg, now_world)
        elif o is not None and o.accepted and not msg.driving:
            self.lost_order = True  # it came back without it (its process restarted, say)
        elif o is not None and not o.accepted:
            refusal = [e for e in msg.errors if e.error_type in ORDER_REFUSALS]
            if refusal:
                self.order = None
                why = "; ".join(f"{e.error_type}: {e.error_description or ''}" for e in refusal)
                out.append(
                    StartFailedRec(self.robot_id, o.mission_id, f"the vehicle refused it ({why})")
                )
        return out + self.telemetry(now_world)

    def _progress(self, o: RunningOrder, msg: State, now_world: float) -> list[Record]:
        out: list[Record] = []
        done = min(max(o.reached(msg.last_node_sequence_id), o.legs_done), len(o.legs))
        t_s = now_world - o.started_world
        while o.legs_done < done:
            leg = o.plan.legs[o.legs_done]
            o.legs_done += 1
            o.leg_ends_s.append(t_s)
            out.append(
                self.event(
                    o,
                    t_s,
                    "leg_completed",
                    {
                        "index": leg.index,
                        "actual_end_s": t_s,
                        "lateness_s": t_s - leg.planned_end_s,
                    },
                )
            )
        pending = any(n.released for n in msg.node_states)
        if o.legs_done == len(o.legs) and not msg.driving and not pending:
            legs = [
                {"actual_end_s": end, "lateness_s": end - leg.planned_end_s}
                for end, leg in zip(o.leg_ends_s, o.plan.legs, strict=True)
            ]
            out.append(
                self.event(
                    o,
                    t_s,
                    "mission_completed",
                    {"final_lateness_s": max(0.0, t_s - o.deadline_s), "legs": legs},
                )
            )
            self.order = None
        return out

    def event(self, o: RunningOrder, t_s: float, kind: str, data: dict[str, object]) -> EventRec:
        """An event of the mission `o` at its time `t_s` [s]."""
        self.k += 1
        return EventRec(self.robot_id, self.k, o.mission_id, t_s, kind, data)

    # --- what ontime tells it -------------------------------------------------------

    def started(self, order: RunningOrder, start: Pose) -> StartedRec:
        self.order = order
        self.k += 1
        return StartedRec(self.robot_id, order.mission_id, order.started_world, self.k, start, None)

    def cancelled(self) -> None:
        self.order = None

    def resend(self) -> str | None:
        """The rest of the route as a new order, after the vehicle lost its own: the new
        orderId, from where the vehicle stands, its base that point alone (the traffic
        rules release the rest); None without a position or an order."""
        o = self.order
        if o is None or self.pose is None or o.legs_done >= len(o.legs):
            return None
        o.sent += 1
        o.order_id = f"{o.mission_id}-{o.sent}"
        o.order_update_id = 0
        o.accepted = False
        o.from_leg = o.legs_done
        leg = o.legs[o.legs_done]
        dx, dy = leg.x1 - self.pose.x, leg.y1 - self.pose.y
        o.legs = (
            *o.legs[: o.legs_done],
            Leg(self.pose.x, self.pose.y, leg.x1, leg.y1, math.hypot(dx, dy)),
            *o.legs[o.legs_done + 1 :],
        )
        o.points = waypoints(o.plan, o.from_leg, self.pose)
        o.base = o.points[:1]
        self.lost_order = False
        return o.order_id

    # --- the margin -----------------------------------------------------------------

    def margin(self, now_world: float) -> tuple[float, int, float] | None:
        """(margin [s], leg (1-based), position along it [m]) now, or None without an
        order or a position."""
        o = self.order
        if o is None or self.pose is None:
            return None
        t_s = now_world - o.started_world
        i = min(o.legs_done, len(o.legs) - 1)
        leg = o.legs[i]
        s = leg.along(self.pose.x, self.pose.y) if o.legs_done < len(o.legs) else leg.length_m
        moving = self.driving and not self.paused and not self.stale(now_world)
        v = self.speed_mps if moving else 0.0
        if moving and self.moved_world is not None:  # extrapolated since the last position
            s = min(s + v * max(0.0, now_world - self.moved_world), leg.length_m)
        lim, _ = self.limits
        lim = Limits(min(lim.v_mps, o.max_speed_mps), lim.a_mps2, lim.d_mps2)
        t_rem = profiles.min_time_s(s, v, leg.length_m, lim) + sum(
            profiles.min_time_s(0.0, 0.0, later.length_m, lim) for later in o.legs[i + 1 :]
        )
        return o.deadline_s - (t_s + t_rem), i + 1, s

    def telemetry(self, now_world: float, keep: bool = True) -> list[Record]:
        """A telemetry record now (kept in the history when `keep`); none before the
        vehicle has said where it is."""
        if self.pose is None:
            return []
        o = self.order
        found = self.margin(now_world)
        mode: Mode = "idle"
        if o is not None:
            mode = "following" if self.driving and not self.paused else "waiting"
        margin = found[0] if found is not None else None
        sample = TelemetrySample(
            mission_id=o.mission_id if o is not None else None,
            t_s=now_world - o.started_world if o is not None else None,
            x=self.pose.x,
            y=self.pose.y,
            theta=self.pose.theta,
            vx=self.velocity[0],
            vy=self.velocity[1],
            omega=self.velocity[2],
            speed_mps=self.speed_mps if not self.stale(now_world) else 0.0,
            v_ref_mps=o.max_speed_mps if o is not None else 0.0,
            mode=mode,
            leg=found[1] if found is not None else None,
            margin_s=margin,
            lateness_s=None if margin is None else max(0.0, -margin),
        )
        self.k += 1
        return [TelemetryRec(self.robot_id, self.k, sample, PUBLISH | (HISTORY if keep else 0))]
