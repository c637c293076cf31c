"""The traffic rules' parameters and the values they take and give: the robots as the rules
see them (`Agent`, `RouteLeg`), and their word (`Yield`, `Hold`, `Deadlock`, `TrafficView`)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field

from sim.pickling import fast_state


@dataclass(frozen=True, slots=True)
class TrafficParams:
    """How far ahead the rules look, how fine the floor is cut, how much room they keep."""

    period_s: float = 0.1  # [s] decisions at the laser rate
    horizon_s: float = 30.0  # [s] routes are looked at this far ahead (at `cruise_mps`)
    step_m: float = 0.25  # [m] routes are sampled this finely
    cell_m: float = 0.5  # [m] the side of a reserved cell
    field_m: float = 0.3  # [m] the protective field: no two chassis ever closer
    request_s: float = 8.0  # [s] a robot asks for a stretch once it would reach it this soon
    crossing_deg: float = 60.0  # [deg] routes this far apart in direction conflict
    static_after_s: float = 10.0  # [s] a robot standing still this long is an obstacle
    cruise_mps: float = 1.0  # [m/s] for predicted times along a route: below the planned cruise
    refuge_m: float = 3.5  # [m] a refuge is looked for this far from the robot at most
    reorder_s: float = 5.0  # [s] a grant is taken back only for a margin this much smaller
    starve_s: float = 20.0  # [s] a robot that has waited this long goes before the margins

    def validate(self) -> None:
        for name in (
            "period_s",
            "horizon_s",
            "step_m",
            "cell_m",
            "field_m",
            "request_s",
            "crossing_deg",
            "static_after_s",
            "cruise_mps",
            "refuge_m",
            "reorder_s",
            "starve_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"traffic parameter {name} must be positive, got {value!r}")
        if self.crossing_deg >= 180:
            raise ValueError(
                f"traffic parameter crossing_deg must be below 180, got {self.crossing_deg!r}"
            )


@dataclass(frozen=True, slots=True)
class RouteLeg:
    """A straight leg a robot still has to drive: its mission leg index (from 1) and ends."""

    index: int
    x0: float  # [m]
    y0: float  # [m]
    x1: float  # [m]
    y1: float  # [m]

    @property
    def length_m(self) -> float:
        return math.hypot(self.x1 - self.x0, self.y1 - self.y0)


@dataclass(frozen=True, slots=True)
class Agent:
    """What the traffic rules know of one robot at one instant (world time)."""

    id: str
    x: float  # [m] true position
    y: float  # [m]
    route: tuple[RouteLeg, ...] = ()  # the legs left, the current one first; () when idle
    s_m: float = 0.0  # [m] how far along the first leg of `route` it is
    margin_s: float | None = None  # its mission's margin; None without a mission
    speed_mps: float = 0.0
    still_since_s: float | None = None  # [s] standing still since then; None while moving
    yielding: bool = False  # standing still because it yields (never a static obstacle)
    waiting_for: str | None = None  # the robot its lasers stopped it for, if one did
    eta: tuple[tuple[float, float], ...] = ()
    """When it will have driven how far along `route` if nothing else happens: (along [m],
    in [s] from now) breakpoints, increasing; () when unknown (`cruise_mps` stands in)."""
    steerable: bool = True
    """The rules may change its way: send it to a refuge, take back a grant before it
    enters it. False: a VDA 5050 vehicle, whose released base an order update can only
    extend: the rules find it no refuge (as on a map without one) and never take back
    what it holds."""

    def time_to(self, along_m: float, cruise_mps: float) -> float:
        """[s] from now until it has driven `along_m` along its route."""
        eta = self.eta
        if not eta or along_m <= 0.0:
            return max(along_m, 0.0) / cruise_mps
        for (s0, t0), (s1, t1) in itertools.pairwise(eta):
            if along_m <= s1:
                return t0 + (t1 - t0) * (along_m - s0) / (s1 - s0) if s1 > s0 else t1
        s_end, t_end = eta[-1]
        return t_end + (along_m - s_end) / cruise_mps

    def priority(self) -> tuple[float, str]:
        """Who goes first: the smaller margin, then the smaller id. No mission: last."""
        return (self.margin_s if self.margin_s is not None else math.inf, self.id)


@fast_state
@dataclass(frozen=True, slots=True)
class Hold:
    """Where a yielding robot waits: on leg `leg` (mission index), `s_m` along it."""

    leg: int
    s_m: float  # [m]
    x: float  # [m]
    y: float  # [m]


@fast_state
@dataclass(frozen=True, slots=True)
class Yield:
    """A right-of-way decision in force: `robot_id` holds at `hold` until `for_robot`
    has left the stretch `zone` (world points of the stretch on the yielder's route)."""

    robot_id: str
    for_robot: str
    hold: Hold
    zone: tuple[tuple[float, float], tuple[float, float]]  # [m] its ends, world frame
    kind: str  # head_on | crossing
    decided_s: float  # [s] world time
    release_s: float  # [s] world time the other is predicted to have left the stretch
    reason: str  # why it waits, in words
    refuge: tuple[float, float] | None = None
    """[m] a free spot off the others' way where it waits instead (a swap), if one is due."""

    @property
    def waits(self) -> bool:
        """Whether it waits for a robot (not only for its grant to be confirmed)."""
        return bool(self.for_robot)


@dataclass(frozen=True, slots=True)
class Deadlock:
    """A cycle of waits found and broken."""

    robots: tuple[str, ...]
    t_s: float  # [s] world time
    released: str  # the robot let go


@dataclass(slots=True)
class TrafficView:
    """The rules' answer at one instant: every robot's order, the cycles found, the cells
    held."""

    yields: dict[str, Yield] = field(default_factory=dict)  # by robot: where it must stop
    deadlocks: list[Deadlock] = field(default_factory=list)  # found at this decision
    standing: dict[str, frozenset[str]] = field(default_factory=dict)
    """Per robot, the robots it may treat as standing obstacles (bypass them where the map
    leaves room): those without a mission, and those standing still for a reason of their
    own for `static_after_s`."""
    held: dict[str, int] = field(default_factory=dict)  # by robot: how many cells it holds
    reserved: dict[str, tuple[tuple[float, float], ...]] = field(default_factory=dict)
    """By robot: the stretch of its route it holds, ahead of it (where it stands now, not
    included): the corners it will pass, then the farthest point it may reach [m]."""

    def waits(self) -> dict[str, Yield]:
        """The orders that make a robot wait for another (the streams show these)."""
        return {rid: y for rid, y in self.yields.items() if y.waits}


def route_of(legs: Iterable[RouteLeg]) -> tuple[RouteLeg, ...]:
    """The legs as a route, the empty ones dropped."""
    return tuple(leg for leg in legs if leg.length_m > 1e-9)
