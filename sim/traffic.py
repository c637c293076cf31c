"""Traffic between robots on one fab map: conflicts on their routes, right of way by margin.

The lasers keep every robot clear of whatever they see, other robots included; these rules
make robots that would meet agree beforehand who goes first, so that neither has to stop
face to face in an aisle where neither can pass. docs/traffic.md gives the rules and why.

A conflict is a stretch where two robots' remaining routes come closer than two footprints
and a clearance, head-on or crossing (robots following each other on one line keep their
gap with the lasers). Where such a stretch lies in a narrow aisle (the map leaves no room
to bypass a robot standing on the route) it extends to the whole aisle. The robot with the
smaller margin goes first (ties by id); the other holds short of the stretch, and the
decision stands until the first has left it. A robot that stands still for another reason
(failed, cancelled, waiting for an obstacle) for `static_after_s` is no longer waited for:
the lasers treat it as any standing obstacle. A cycle of waits is broken at the next
decision, by letting the robot of the cycle with the smallest margin go.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from sim.fabmap import FabMap
from sim.lasers import lateral_clearance
from sim.params import NavParams, RobotParams

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class TrafficParams:
    """How far ahead the rules look, and how long a standing robot is waited for."""

    period_s: float = 0.1  # [s] decisions at the laser rate
    horizon_s: float = 30.0  # [s] a conflict is decided once a robot would reach it sooner
    step_m: float = 0.25  # [m] routes are sampled this finely
    pad_s: float = 5.0  # [s] predicted occupancy of a stretch, widened by this each side
    static_after_s: float = 10.0  # [s] a robot standing still this long is an obstacle
    cruise_mps: float = 1.0  # [m/s] for predicted times along a route: below the planned cruise
    near_m: float = 20.0  # [m] robots closer than this are looked at every decision
    far_every: int = 5  # robots farther apart, every this many decisions (in turn)

    def validate(self) -> None:
        if self.far_every < 1:
            raise ValueError(
                f"traffic parameter far_every must be at least 1, got {self.far_every}"
            )
        for name in (
            "period_s",
            "horizon_s",
            "step_m",
            "pad_s",
            "static_after_s",
            "cruise_mps",
            "near_m",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"traffic parameter {name} must be positive, got {value!r}")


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


@dataclass(frozen=True, slots=True)
class Hold:
    """Where a yielding robot waits: on leg `leg` (mission index), `s_m` along it."""

    leg: int
    s_m: float  # [m]
    x: float  # [m]
    y: float  # [m]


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
    reason: str  # smaller margin | already in the stretch | cycle broken


@dataclass(frozen=True, slots=True)
class Deadlock:
    """A cycle of waits found and broken."""

    robots: tuple[str, ...]
    t_s: float  # [s] world time
    released: str  # the robot let go


@dataclass
class _Samples:
    """A route sampled from the robot's position: points, their leg and place on it."""

    xy: FloatArray  # (n, 2)
    along_m: FloatArray  # (n,) distance along the route from the robot
    leg: npt.NDArray[np.int64]  # (n,) mission leg index
    s_on_leg: FloatArray  # (n,) [m] along that leg
    tangent: FloatArray  # (n, 2) unit direction of travel
    legs_sampled: tuple[RouteLeg, ...]  # the legs the samples lie on, in order
    narrow: BoolArray | None = None  # (n,) no room to bypass a robot there (once looked up)

    def __post_init__(self) -> None:
        # where a new leg begins (its corner), and the box the route lies in
        self.corners = np.flatnonzero(np.diff(self.leg) != 0) + 1
        if len(self.xy):
            self.lo, self.hi = self.xy.min(axis=0), self.xy.max(axis=0)
        else:
            self.lo = self.hi = np.zeros(2)


@dataclass(frozen=True, slots=True)
class _Stretch:
    """Where two routes meet: index ranges into each robot's samples."""

    kind: str
    a: tuple[int, int]
    b: tuple[int, int]


@dataclass(slots=True)
class TrafficView:
    """The rules' answer at one instant: the yields in force and the cycles broken."""

    yields: dict[str, Yield] = field(default_factory=dict)  # by yielding robot
    deadlocks: list[Deadlock] = field(default_factory=list)  # found at this decision
    standing: dict[str, frozenset[str]] = field(default_factory=dict)
    """Per robot, the robots it may treat as standing obstacles (bypass them where the map
    leaves room): those that yield to it, those standing still for a reason of their own
    for `static_after_s`, and the one its lasers wait for when that wait closed a ring."""


class Traffic:
    """Right-of-way decisions for the robots of one map, made every `params.period_s`."""

    def __init__(
        self,
        fab_map: FabMap,
        robot: RobotParams | None = None,
        nav: NavParams | None = None,
        params: TrafficParams | None = None,
    ) -> None:
        self.fab_map = fab_map
        self.robot = robot or RobotParams()
        self.nav = nav or NavParams()
        self.params = params or TrafficParams()
        self.params.validate()
        r = self.robot
        self.radius_m = math.hypot(r.length_m, r.width_m) / 2
        # two routes closer than two footprints (each in its circle) and the clearance:
        # their robots cannot pass each other, side by side or across (1.27 m)
        self.reach_m = 2 * self.radius_m + self.nav.clearance_m
        # a yield is over once the other's route keeps farther than this from the waiting
        # robot's: two footprints in their circles, the clearance and the protection
        # distance (1.87 m), so that the waiting robot's lasers do not stop it at once
        self.clear_m = 2 * self.radius_m + self.nav.clearance_m + self.nav.protection_m
        # room a bypass of a robot standing on the route needs on one side of it
        self.bypass_room_m = r.width_m / 2 + 2 * self.nav.clearance_m + r.width_m
        self._narrow: dict[tuple[float, float, float, float], FloatArray] = {}
        self.yields: dict[str, Yield] = {}
        self.deadlocks: list[Deadlock] = []
        self._ring_broken: dict[str, str] = {}
        self._tick = 0
        # far pairs: the next decision that looks at them
        self._next_look: dict[tuple[str, str], int] = {}

    # ------------------------------------------------------------------ the decision

    def update(self, agents: Sequence[Agent], t_s: float) -> TrafficView:
        """Decide at world time `t_s`: release what is over, decide new conflicts, break
        cycles. Returns the yields in force (the same object answers until the next call)."""
        by_id = {a.id: a for a in agents}
        samples = {a.id: self._sample(a) for a in agents if a.route}
        self._release(by_id, samples, t_s)
        active = [a for a in agents if a.route and not self._is_static(a, t_s)]
        active.sort(key=lambda a: a.id)
        reach = self.reach_m
        self._tick += 1
        near2 = self.params.near_m**2
        k = 0
        for i, a in enumerate(active):
            sa = samples[a.id]
            for b in active[i + 1 :]:
                k += 1
                sb = samples[b.id]
                # robots far apart are looked at every `far_every` decisions, in turn
                if (a.x - b.x) ** 2 + (a.y - b.y) ** 2 > near2:
                    pair = (a.id, b.id)
                    if self._tick < self._next_look.get(pair, 0):
                        continue
                    self._next_look[pair] = self._tick + 1 + k % self.params.far_every
                # routes whose boxes lie farther apart than the reach cannot meet
                if (sa.lo > sb.hi + reach).any() or (sb.lo > sa.hi + reach).any():
                    continue
                if not self._pair_decided(a.id, b.id):
                    self._consider(a, b, sa, sb, t_s)
        found = self._break_cycles(by_id, t_s)
        self.deadlocks.extend(found)
        return TrafficView(dict(self.yields), found, self._standing(agents, t_s))

    def _standing(self, agents: Sequence[Agent], t_s: float) -> dict[str, frozenset[str]]:
        # without a mission a robot stands until it gets one: not worth waiting for
        static = {a.id for a in agents if not a.route or self._is_static(a, t_s)}
        out: dict[str, frozenset[str]] = {}
        for a in agents:
            mine = {y.robot_id for y in self.yields.values() if y.for_robot == a.id}
            broken = self._ring_broken.get(a.id)
            if broken is not None and a.waiting_for == broken:
                mine.add(broken)
            elif broken is not None:
                del self._ring_broken[a.id]
            out[a.id] = frozenset((mine | static) - {a.id})
        return out

    def _pair_decided(self, a: str, b: str) -> bool:
        ya, yb = self.yields.get(a), self.yields.get(b)
        return (ya is not None and ya.for_robot == b) or (yb is not None and yb.for_robot == a)

    def _is_static(self, a: Agent, t_s: float) -> bool:
        """Standing still for a reason of its own long enough to be an obstacle."""
        return (
            not a.yielding
            and a.still_since_s is not None
            and t_s - a.still_since_s >= self.params.static_after_s
        )

    def _consider(self, a: Agent, b: Agent, sa: _Samples, sb: _Samples, t_s: float) -> None:
        """A new conflict between `a` and `b`: decide it if either would reach it within
        the horizon and their predicted times there overlap."""
        if a.id in self.yields and b.id in self.yields:
            return  # both already wait for others: decided again once one is released
        stretch = self.conflict(sa, sb)
        if stretch is None:
            return
        p = self.params
        v = p.cruise_mps
        span = 2 * self.radius_m
        a_in, a_out = (float(sa.along_m[stretch.a[0]]), float(sa.along_m[stretch.a[1]]))
        b_in, b_out = (float(sb.along_m[stretch.b[0]]), float(sb.along_m[stretch.b[1]]))
        ta_in, tb_in = a.time_to(a_in, v), b.time_to(b_in, v)
        if min(ta_in, tb_in) > p.horizon_s:
            return
        ta_out, tb_out = a.time_to(a_out + span, v), b.time_to(b_out + span, v)
        if ta_out + p.pad_s < tb_in - p.pad_s or tb_out + p.pad_s < ta_in - p.pad_s:
            return  # one will have left before the other arrives
        inside_a = a_in <= self.radius_m
        inside_b = b_in <= self.radius_m
        if inside_a and inside_b:
            return  # both in it already: the lasers keep them apart
        if inside_a or inside_b:
            order = [(a, sa, stretch.a), (b, sb, stretch.b)]
            if inside_b:
                order.reverse()
            reason = "already in the stretch"
        else:
            order = sorted([(a, sa, stretch.a), (b, sb, stretch.b)], key=lambda o: _priority(o[0]))
            reason = "smaller margin"
        (first, s_first, r_first), (then, s_then, r_then) = order
        hold = self._hold(then, s_then, r_then[0])
        if hold is None and not (inside_a or inside_b):
            # too close to stop short of it: the other one waits instead, if it can
            (then, s_then, r_then), (first, s_first, r_first) = order
            hold = self._hold(then, s_then, r_then[0])
            reason = "the other could not stop short of it"
        if hold is None or then.id in self.yields:
            return
        release = t_s + first.time_to(float(s_first.along_m[r_first[1]]) + span, v)
        i0, i1 = r_then
        zone = (
            (float(s_then.xy[i0, 0]), float(s_then.xy[i0, 1])),
            (float(s_then.xy[i1, 0]), float(s_then.xy[i1, 1])),
        )
        self.yields[then.id] = Yield(
            then.id, first.id, hold, zone, stretch.kind, t_s, release, reason
        )

    def _hold(self, agent: Agent, s: _Samples, i_in: int) -> Hold | None:
        """The point short of sample `i_in` where the robot can wait: its front the
        protection distance before the stretch; None when it cannot stop there any more."""
        back = self.robot.length_m / 2 + self.nav.protection_m
        target = s.along_m[i_in] - back
        if target < agent.speed_mps**2 / (2 * self.nav.brake_mps2):
            return None
        j = max(int(np.searchsorted(s.along_m, target, side="right") - 1), 0)
        return Hold(int(s.leg[j]), float(s.s_on_leg[j]), float(s.xy[j, 0]), float(s.xy[j, 1]))

    def _release(
        self, by_id: Mapping[str, Agent], samples: Mapping[str, _Samples], t_s: float
    ) -> None:
        """End the yields whose conflict is over: the robot gone first has left the
        stretch (its route no longer meets the yielder's), ended, or stands still."""
        for rid, y in list(self.yields.items()):
            me, other = by_id.get(rid), by_id.get(y.for_robot)
            if me is None or not me.route:
                del self.yields[rid]
                continue
            if other is None or not other.route or self._is_static(other, t_s):
                del self.yields[rid]
                continue
            s_other = samples[other.id]
            stretch = self.conflict(samples[rid], s_other, self.clear_m)
            if stretch is None:
                del self.yields[rid]
                continue
            # the other's prediction moves (it may be stopped itself): so does the release
            out_m = float(s_other.along_m[stretch.b[1]]) + 2 * self.radius_m
            release = t_s + other.time_to(out_m, self.params.cruise_mps)
            if abs(release - y.release_s) > 0.05:
                self.yields[rid] = dataclasses.replace(y, release_s=release)

    def _break_cycles(self, by_id: Mapping[str, Agent], t_s: float) -> list[Deadlock]:
        """Robots waiting for each other in a ring: let the one with the smallest margin go."""
        found: list[Deadlock] = []
        lasers = {
            a.id: a.waiting_for
            for a in by_id.values()
            if a.waiting_for is not None and self._ring_broken.get(a.id) != a.waiting_for
        }
        while True:
            waits = {**lasers, **{k: y.for_robot for k, y in self.yields.items()}}
            ring = _cycle(waits)
            if ring is None:
                return found
            agents = [by_id[r] for r in ring if r in by_id]
            go = min(agents, key=_priority).id if agents else ring[0]
            if go in self.yields:
                del self.yields[go]
            else:  # its lasers wait for a robot of the ring: it may bypass that one
                self._ring_broken[go] = lasers.pop(go)
            found.append(Deadlock(tuple(ring), t_s, go))

    # ------------------------------------------------------------------ geometry

    def conflict(self, sa: _Samples, sb: _Samples, reach_m: float | None = None) -> _Stretch | None:
        """The first stretch where the two routes come within `reach_m` (by default the
        traffic's own), unless they run
        the same way there; in a narrow aisle, head-on, the whole aisle."""
        if len(sa.xy) == 0 or len(sb.xy) == 0:
            return None
        reach = self.reach_m if reach_m is None else reach_m
        near_a = _near(sa.xy, _polyline(sb), reach)
        if not near_a.any():
            return None
        a0, a1 = _first_run(near_a)
        near_b = _near(sb.xy, _polyline(sa, a0, a1), reach)
        if not near_b.any():
            return None
        b0, b1 = _first_run(near_b)
        # the direction of each at the middle of the stretch
        ta = sa.tangent[(a0 + a1) // 2]
        tb = sb.tangent[(b0 + b1) // 2]
        dot = float(ta @ tb)
        if dot > 0.5:
            return None  # following: the lasers keep the gap
        kind = "head_on" if dot < -0.5 else "crossing"
        if kind == "head_on":
            a0, a1 = _widen(self.narrow_of(sa), a0, a1)
            b0, b1 = _widen(self.narrow_of(sb), b0, b1)
        return _Stretch(kind, (a0, a1), (b0, b1))

    def _sample(self, agent: Agent) -> _Samples:
        """The agent's remaining route from where it is, every `step_m`, as far as it
        goes within the horizon (at `cruise_mps`, and at least 5 m past the next stop)."""
        p = self.params
        reach = p.horizon_s * p.cruise_mps + 2 * self.radius_m + p.pad_s * p.cruise_mps
        pts: list[FloatArray] = []
        along: list[FloatArray] = []
        legs: list[npt.NDArray[np.int64]] = []
        s_on: list[FloatArray] = []
        tan: list[FloatArray] = []
        sampled: list[RouteLeg] = []
        done = 0.0
        for k, leg in enumerate(agent.route):
            length = leg.length_m
            s0 = min(max(agent.s_m, 0.0), length) if k == 0 else 0.0
            if length <= 1e-9:
                continue
            ux, uy = (leg.x1 - leg.x0) / length, (leg.y1 - leg.y0) / length
            s = np.arange(s0, length, p.step_m)
            s = np.append(s, length)
            pts.append(np.column_stack((leg.x0 + s * ux, leg.y0 + s * uy)))
            along.append(done + (s - s0))
            legs.append(np.full(len(s), leg.index, dtype=np.int64))
            s_on.append(s)
            tan.append(np.tile((ux, uy), (len(s), 1)))
            sampled.append(leg)
            done += length - s0
            if done > reach:
                break
        if not pts:
            empty = np.zeros((0, 2))
            return _Samples(empty, np.zeros(0), np.zeros(0, np.int64), np.zeros(0), empty, ())
        return _Samples(
            np.concatenate(pts),
            np.concatenate(along),
            np.concatenate(legs),
            np.concatenate(s_on),
            np.concatenate(tan),
            tuple(sampled),
        )

    def narrow_of(self, samples: _Samples) -> BoolArray:
        """(n,) whether each sample is in a narrow stretch (looked up once per sampling: it
        costs a look at the map per leg the first time, so only head-on meetings ask)."""
        if samples.narrow is None:
            out = np.zeros(len(samples.xy), dtype=bool)
            for leg in samples.legs_sampled:
                mask = samples.leg == leg.index
                out[mask] = self._narrow_at(leg, samples.s_on_leg[mask])
            samples.narrow = out
        return samples.narrow

    def _narrow_at(self, leg: RouteLeg, s: FloatArray) -> BoolArray:
        """Whether, at each `s` along `leg`, neither side leaves room to bypass a robot
        standing on the route (computed once per leg, from the map)."""
        key = (leg.x0, leg.y0, leg.x1, leg.y1)
        table = self._narrow.get(key)
        step = self.params.step_m
        if table is None:
            length = leg.length_m
            heading = math.atan2(leg.y1 - leg.y0, leg.x1 - leg.x0)
            half = self.robot.length_m / 2
            grid = np.arange(0.0, length + step, step)
            room = np.array(
                [
                    max(
                        lateral_clearance(
                            self.fab_map, (leg.x0, leg.y0), heading, g - half, g + half, 0.0, side
                        )
                        for side in (1, -1)
                    )
                    for g in grid
                ]
            )
            table = room
            self._narrow[key] = table
        i = np.clip(np.rint(s / step).astype(int), 0, len(table) - 1)
        out: BoolArray = table[i] < self.bypass_room_m
        return out


def _priority(a: Agent) -> tuple[float, str]:
    """Who goes first: the smaller margin, then the smaller id. No mission: last."""
    return (a.margin_s if a.margin_s is not None else math.inf, a.id)


def _polyline(s: _Samples, i0: int = 0, i1: int | None = None) -> FloatArray:
    """(k, 2) the corners of the route between samples i0 and i1: its ends and every
    start of a new leg in between (a leg's first sample is its corner)."""
    i1 = len(s.xy) - 1 if i1 is None else i1
    inner = s.corners[(s.corners > i0) & (s.corners <= i1)]
    return s.xy[np.concatenate(([i0], inner, [i1]))]


def _near(points: FloatArray, corners: FloatArray, reach_m: float) -> BoolArray:
    """(n,) whether each point lies within `reach_m` of the polyline through `corners`."""
    if len(corners) == 0 or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    if len(corners) == 1:
        corners = np.vstack((corners, corners))
    p0, d = corners[:-1], np.diff(corners, axis=0)  # (k, 2)
    dd = np.maximum((d * d).sum(axis=1), 1e-12)
    rel = points[:, None, :] - p0[None, :, :]  # (n, k, 2)
    t = np.clip((rel * d[None]).sum(axis=2) / dd, 0.0, 1.0)
    gap = rel - t[:, :, None] * d[None]
    out: BoolArray = (gap * gap).sum(axis=2).min(axis=1) <= reach_m * reach_m
    return out


def _first_run(mask: BoolArray) -> tuple[int, int]:
    """Index range of the first run of True in `mask` (which has one)."""
    i0 = int(np.argmax(mask))
    rest = mask[i0:]
    i1 = i0 + (int(np.argmin(rest)) - 1 if not rest.all() else len(rest) - 1)
    return i0, i1


def _widen(narrow: BoolArray, i0: int, i1: int) -> tuple[int, int]:
    """Grow the range [i0, i1] over the narrow samples that adjoin it."""
    while i0 > 0 and narrow[i0 - 1]:
        i0 -= 1
    n = len(narrow)
    while i1 < n - 1 and narrow[i1 + 1]:
        i1 += 1
    return i0, i1


def _cycle(waits: Mapping[str, str]) -> list[str] | None:
    """A ring in the graph robot → the robot it waits for, or None."""
    for start in sorted(waits):
        seen: list[str] = []
        node: str | None = start
        while node is not None and node not in seen:
            seen.append(node)
            node = waits.get(node)
        if node is not None:
            return seen[seen.index(node) :]
    return None


def route_of(legs: Iterable[RouteLeg]) -> tuple[RouteLeg, ...]:
    """The legs as a route, the empty ones dropped."""
    return tuple(leg for leg in legs if leg.length_m > 1e-9)
