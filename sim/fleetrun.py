"""Run a fleet offline: several robots and their queued missions in one shared world."""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from sim.causes import UNKNOWN
from sim.fabmap import FabMap
from sim.params import SimConfig
from sim.planning import PlanError, check_on_map, plan_mission
from sim.profiles import REC, t_min
from sim.robot import RobotSim
from sim.shared import (
    RobotState,
    SharedWorld,
    least_between_robots,
    least_clearance,
)
from sim.traffic import Traffic, TrafficParams
from sim.types import Disturbance, MissionSpec, Obstacle, Policy, Pose, Waypoint

CLEARANCE_CAP_M = 1e3  # [m] reported when nothing ever came closer
STALL_S = 120.0  # [s] no robot with a mission got on for this long: a deadlock left unbroken
PROGRESS_M = 0.5  # [m] further along its route than ever before in its mission: it got on


@dataclass(frozen=True, slots=True)
class FleetRobot:
    id: str
    start: Pose


@dataclass(frozen=True, slots=True)
class FleetMission:
    """A mission queued on a robot: it starts where the robot stands when its turn comes."""

    robot_id: str
    waypoints: tuple[Waypoint, ...]
    policy: Policy = "asap"
    disturbances: tuple[Disturbance, ...] = ()


@dataclass(frozen=True, slots=True)
class FleetSpec:
    robots: tuple[FleetRobot, ...]
    missions: tuple[FleetMission, ...]


@dataclass(slots=True)
class RobotOutcome:
    """One robot's run: its missions in order, their delays by cause, its timeline."""

    final_lateness_s: float = 0.0
    missions: list[dict[str, Any]] = field(default_factory=list)
    delays: list[dict[str, Any]] = field(default_factory=list)
    timeline: dict[str, list[Any]] = field(default_factory=dict)


@dataclass(slots=True)
class FleetResult:
    robots: dict[str, RobotOutcome]
    min_clearance_m: float  # [m] between a robot and anything: robot, fixture, obstacle
    collisions: list[dict[str, Any]]
    deadlocks: list[dict[str, Any]]
    t_end_s: float
    min_robot_gap_m: float = CLEARANCE_CAP_M  # [m] between two robots' chassis


_COLUMNS = ("t_s", "x", "y", "theta", "speed_mps", "v_ref_mps", "margin_s", "mode")


class Progress:
    """Whether any robot with a mission got on along its route since the last look: a
    leg or a mission further, or `PROGRESS_M` further along its leg than it has ever been
    in that mission. Moving is not getting on: a robot that goes to a refuge and back
    again and again moves all the time and never gets further."""

    def __init__(self) -> None:
        self._best: dict[str, tuple[int, int, float]] = {}

    def got_on(self, states: dict[str, RobotState], missions: dict[str, int]) -> bool:
        """`states`: the robots with a mission; `missions`: how many each has begun."""
        on = False
        for rid, s in states.items():
            mark = (missions[rid], -len(s.route))
            best = self._best.get(rid)
            if (
                best is None
                or mark > best[:2]
                or (mark == best[:2] and s.s_m > best[2] + PROGRESS_M)
            ):
                self._best[rid] = (*mark, s.s_m)
                on = True
        return on


def simulate_fleet(
    spec: FleetSpec,
    fab_map: FabMap,
    config: SimConfig | None = None,
    traffic_params: TrafficParams | None = None,
    seed: int = 0,
    sample_hz: float = 10.0,
    max_s: float | None = None,
) -> FleetResult:
    """Run every robot's missions, in order, to their end (or to `max_s` of world time)."""
    config = config or SimConfig()
    run = _FleetRun.start(spec, fab_map, config, traffic_params, seed)
    dt = config.dt_s
    scan_every = max(1, round(1.0 / (config.sensors.laser_hz * dt)))
    sample_every = max(1, round(1.0 / (sample_hz * dt)))
    k = 0
    t = 0.0
    while True:
        t = k * dt
        busy = run.start_missions()
        if not busy and not any(run.queues.values()):
            break
        if max_s is not None and t > max_s:
            break
        if k % scan_every == 0 and run.scan(t, busy):
            break
        run.step(t, k % sample_every == 0)
        k += 1
    return run.result(t)


@dataclass(slots=True)
class _FleetRun:
    """A fleet run under way: the robots, their queues and outcomes, the shared world
    and the traffic rules, and what the run watches (clearances, collisions, deadlocks,
    progress)."""

    fab_map: FabMap
    config: SimConfig
    robots: dict[str, RobotSim]
    queues: dict[str, deque[FleetMission]]
    outcome: dict[str, RobotOutcome]
    counts: dict[str, int]  # missions begun, by robot
    shared: SharedWorld
    traffic: Traffic
    world: list[Obstacle] = field(default_factory=list)  # the missions' own disturbances
    # the others' footprints each robot may see: they change only when the states do, at
    # the laser rate, so each robot looks them up once per scan
    views: dict[str, list[Obstacle]] = field(default_factory=dict)
    collisions: list[dict[str, Any]] = field(default_factory=list)
    deadlocks: list[dict[str, Any]] = field(default_factory=list)
    touching: set[tuple[str, str]] = field(default_factory=set)
    least_m: float = CLEARANCE_CAP_M  # [m] between a robot and anything, so far
    gap_m: float = CLEARANCE_CAP_M  # [m] between two robots' chassis, so far
    progress: Progress = field(default_factory=Progress)
    last_move_s: float = 0.0  # [s] world time some robot with a mission last got on

    @classmethod
    def start(
        cls,
        spec: FleetSpec,
        fab_map: FabMap,
        config: SimConfig,
        traffic_params: TrafficParams | None,
        seed: int,
    ) -> _FleetRun:
        """Every robot of `spec` at its start (seeded `seed` + its index), its missions
        queued, nothing run yet."""
        robots = {
            r.id: RobotSim(r.start, fab_map, config, seed + i) for i, r in enumerate(spec.robots)
        }
        queues: dict[str, deque[FleetMission]] = {r.id: deque() for r in spec.robots}
        for m in spec.missions:
            queues[m.robot_id].append(m)
        outcome = {rid: RobotOutcome(timeline={k: [] for k in _COLUMNS}) for rid in robots}
        r0 = config.robot
        diag = math.hypot(r0.length_m, r0.width_m)
        shared = SharedWorld(r0, config.sensors.laser_range_m + diag)
        traffic = Traffic(fab_map, r0, config.nav, traffic_params)
        counts = dict.fromkeys(robots, 0)
        return cls(fab_map, config, robots, queues, outcome, counts, shared, traffic)

    def start_missions(self) -> list[str]:
        """Start the next mission of every idle robot that has one queued; the robots with
        a mission now."""
        for rid, robot in self.robots.items():
            if not robot.mission_active and self.queues[rid]:
                _start_next(
                    robot, rid, self.queues[rid], self.counts, self.outcome[rid], self.fab_map
                )
        return [rid for rid, r in self.robots.items() if r.mission_active]

    def scan(self, t: float, busy: list[str]) -> bool:
        """At the laser rate: share the states, follow the traffic rules, watch the
        clearances; True when the `busy` robots have not got on for `STALL_S`."""
        self._share_and_order(t)
        self._watch_clearance(t)
        if self.progress.got_on({rid: self.shared.states[rid] for rid in busy}, self.counts):
            self.last_move_s = t
        elif t - self.last_move_s > STALL_S:
            self.deadlocks.append(
                {
                    "t_s": round(t, 2),
                    "robots": sorted(busy),
                    "released": None,
                    "broken": False,
                }
            )
            return True
        return False

    def _share_and_order(self, t: float) -> None:
        """Every robot's state into the shared world, and the traffic rules' order to each;
        the deadlocks the rules broke noted."""
        self.world = [o for o in self.world if o.alive(t)]
        for rid, robot in self.robots.items():
            self.shared.update(robot.shared_state(rid, t))
        self.views.clear()
        view = self.traffic.update(self.shared.agents(), t)
        for rid, robot in self.robots.items():
            robot.set_traffic(view.yields.get(rid), view.standing.get(rid, frozenset()))
        for d in view.deadlocks:
            self.deadlocks.append(
                {
                    "t_s": round(t, 2),
                    "robots": list(d.robots),
                    "released": d.released,
                    "broken": True,
                }
            )

    def _watch_clearance(self, t: float) -> None:
        """The least clearances so far, and a collision for each robot that touches
        something it did not touch at the last scan."""
        r0 = self.config.robot
        feet = {rid: s.footprint(r0) for rid, s in self.shared.states.items()}
        missions = {r.mission_id: rid for rid, r in self.robots.items() if r.mission_id}
        world = self.world
        d_min, touch = least_clearance(
            feet,
            self.fab_map.rects,
            [o.rect for o in world],
            self.least_m,
            [None if o.owner is None else missions.get(o.owner, "") for o in world],
        )
        self.least_m = min(self.least_m, d_min)
        self.gap_m = least_between_robots(feet, self.gap_m)
        for a, b in touch:
            if (a, b) not in self.touching:
                self.collisions.append({"t_s": round(t, 2), "robot_id": a, "with": b})
        self.touching = set(touch)

    def step(self, t: float, sample: bool) -> None:
        """One control period of every robot at world time `t`; its state sampled into its
        timeline when `sample`."""
        for rid, robot in self.robots.items():
            was = robot.mission_active
            others = self.views.get(rid)
            if others is None:
                others = self.views[rid] = self.shared.view(rid)
            out = robot.step([*self.world, *others], t)
            self.world.extend(out.spawned)
            if sample:
                _sample(self.outcome[rid].timeline, robot, t)
            if was and not robot.mission_active:
                _ended(robot, self.outcome[rid])

    def result(self, t: float) -> FleetResult:
        """The run ended at world time `t` [s]; a mission still under way is unfinished."""
        for rid, robot in self.robots.items():
            if robot.mission_active:
                _ended(robot, self.outcome[rid], status="unfinished")
        return FleetResult(
            self.outcome, self.least_m, self.collisions, self.deadlocks, t, self.gap_m
        )


def _start_next(
    robot: RobotSim,
    rid: str,
    queue: deque[FleetMission],
    counts: dict[str, int],
    out: RobotOutcome,
    fab_map: FabMap,
) -> None:
    """Start the robot's next mission from where it stands; one that no longer fits the
    map from there fails with its reason, and the next is tried."""
    while queue:
        m = queue.popleft()
        counts[rid] += 1
        mission_id = f"{rid}-{counts[rid]}"
        spec = MissionSpec(robot.pose(), m.waypoints, m.policy, m.disturbances)
        problems = check_on_map(spec, fab_map)
        try:
            if problems:
                raise PlanError(problems)
            robot.start_mission(spec, mission_id)
            return
        except (PlanError, ValueError) as exc:
            out.missions.append({"id": mission_id, "status": "failed", "reason": str(exc)})


def _sample(cols: dict[str, list[Any]], robot: RobotSim, t: float) -> None:
    x = robot.true_state()
    tel = robot.telemetry()
    cols["t_s"].append(round(t, 3))
    cols["x"].append(round(x[0], 4))
    cols["y"].append(round(x[1], 4))
    cols["theta"].append(round(x[2], 5))
    cols["speed_mps"].append(round(math.hypot(x[3], x[4]), 4))
    cols["v_ref_mps"].append(round(tel.v_ref_mps, 4))
    cols["margin_s"].append(None if tel.margin_s is None else round(tel.margin_s, 3))
    cols["mode"].append(tel.mode)


def _ended(robot: RobotSim, out: RobotOutcome, status: str = "completed") -> None:
    tel = robot.telemetry()
    lateness = tel.lateness_s or 0.0
    delays = robot.delays()
    shares = lateness_shares(lateness, [d["delay_s"] for d in delays])
    causes = [
        {"cause": d["cause"], "delay_s": d["delay_s"], "lateness_share_s": share}
        for d, share in zip(delays, shares, strict=True)
    ]
    if lateness > 0 and not delays:
        causes.append({"cause": UNKNOWN, "delay_s": 0.0, "lateness_share_s": round(lateness, 3)})
    out.missions.append(
        {
            "id": robot.mission_id,
            "status": status,
            "final_lateness_s": round(lateness, 3),
            "legs": robot.leg_results(),
            "delays": causes,
        }
    )
    out.delays.extend(causes)
    out.final_lateness_s = round(lateness, 3)


def lateness_shares(lateness_s: float, delays_s: Sequence[float]) -> list[float]:
    """The final lateness split over the delays that caused it, in proportion to each
    delay (what the recovery absorbed is absorbed from all alike); sums to the lateness."""
    total = sum(delays_s)
    if lateness_s <= 0 or total <= 0:
        return [0.0 for _ in delays_s]
    shares = [round(lateness_s * d / total, 3) for d in delays_s]
    if shares:  # rounding: the largest share takes the last millisecond
        i = max(range(len(shares)), key=lambda j: delays_s[j])
        shares[i] = round(shares[i] + round(lateness_s, 3) - sum(shares), 3)
    return shares


def random_free_point(fab_map: FabMap, rng: random.Random) -> tuple[float, float]:
    """A point drawn uniformly on `fab_map`, 2 m inside its bounds, with a robot's room
    (0.9 m) free of every fixture."""
    xmin, ymin, xmax, ymax = fab_map.bounds
    while True:
        x, y = rng.uniform(xmin + 2, xmax - 2), rng.uniform(ymin + 2, ymax - 2)
        if fab_map.is_free(x, y, 0.9):
            return x, y


def random_fleet(
    fab_map: FabMap, n: int, seed: int, missions_each: int, half_width_m: float = 0.3
) -> FleetSpec:
    """`n` robots at free starts at least 3 m apart on `fab_map`, each with
    `missions_each` missions of 1-3 legs (each leg at least 3 m, a mission at most 90 m)
    that the map and the recommended limits allow, each leg planned at 1.3-2 times its
    t_min; no mission ends within 3 m of a robot's start; every leg `half_width_m` clear of
    the fixtures. Seeded: the same fleet each time."""
    rng = random.Random(seed)

    def free_point() -> tuple[float, float]:
        return random_free_point(fab_map, rng)

    starts: list[tuple[float, float]] = []
    while len(starts) < n:
        p = free_point()
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) > 3.0 for q in starts):
            starts.append(p)
    robots = tuple(FleetRobot(f"r{i:02d}", Pose(*p, 0.0)) for i, p in enumerate(starts))
    missions: list[FleetMission] = []
    for robot, start in zip(robots, starts, strict=True):
        here = start
        for _ in range(missions_each):
            for _attempt in range(200):
                legs = rng.randint(1, 3)
                pts = [free_point() for _ in range(legs)]
                # a mission's end must not be another robot's start
                if any(math.hypot(pts[-1][0] - s[0], pts[-1][1] - s[1]) < 3.0 for s in starts):
                    continue
                chain = [here, *pts]
                lengths = [math.dist(chain[i], chain[i + 1]) for i in range(legs)]
                if min(lengths) < 3.0 or sum(lengths) > 90.0:
                    continue
                wps = tuple(
                    Waypoint(x, y, 0.0, round(t_min(d, REC) * rng.uniform(1.3, 2.0), 2))
                    for (x, y), d in zip(pts, lengths, strict=True)
                )
                spec = MissionSpec(Pose(*here, 0.0), wps)
                if check_on_map(spec, fab_map, half_width_m):
                    continue
                plan_mission(spec)
                missions.append(FleetMission(robot.id, wps))
                here = pts[-1]
                break
    return FleetSpec(robots, tuple(missions))


# [m] half the chassis diagonal (0.80 x 0.55 m) and 5 cm: a leg this clear of the fixtures
# on either side is clear of the chassis whatever the robot's heading on it
CHASSIS_REACH_M = 0.54


def crowded_fleet(fab_map: FabMap, n: int, seed: int, swaps: int, shared: int) -> FleetSpec:
    """`random_fleet` (two missions each) where `swaps` pairs of robots first drive to each
    other's start (a swap) and `shared` groups of three first drive to one goal each (the
    first to arrive must make room for the next): the cases where robots' own starts and
    goals stand in each other's way. Pairs and groups are drawn among robots a free straight
    leg of 3-60 m apart. Every leg keeps the chassis clear of the fixtures whatever its
    heading (`CHASSIS_REACH_M` to either side). Seeded: the same fleet each time."""
    base = random_fleet(fab_map, n, seed, missions_each=2, half_width_m=CHASSIS_REACH_M)
    rng = random.Random(seed + 1)
    starts = {r.id: (r.start.x, r.start.y) for r in base.robots}
    first: dict[str, tuple[float, float]] = {}

    def reach(a: tuple[float, float], b: tuple[float, float]) -> bool:
        return 3.0 <= math.dist(a, b) <= 60.0 and fab_map.segment_is_free(a, b, CHASSIS_REACH_M)

    ids = sorted(starts)
    rng.shuffle(ids)
    for _ in range(swaps):
        free = [r for r in ids if r not in first]
        pair = next(
            ((a, b) for a in free for b in free if a < b and reach(starts[a], starts[b])), None
        )
        if pair is None:
            break
        a, b = pair
        first[a], first[b] = starts[b], starts[a]
    for _ in range(shared):
        free = [r for r in ids if r not in first]
        for _attempt in range(200):
            goal = random_free_point(fab_map, rng)
            if any(math.dist(goal, s) < 3.0 for s in starts.values()):
                continue
            group = [r for r in free if reach(starts[r], goal)][:3]
            if len(group) == 3:
                first.update((r, goal) for r in group)
                break
    missions: list[FleetMission] = []
    for robot in base.robots:
        if robot.id in first:
            goal = first[robot.id]
            d = math.dist(starts[robot.id], goal)
            duration = round(t_min(d, REC) * rng.uniform(1.3, 2.0), 2)
            missions.append(FleetMission(robot.id, (Waypoint(*goal, 0.0, duration),)))
        else:
            missions.extend(m for m in base.missions if m.robot_id == robot.id)
    return FleetSpec(base.robots, tuple(missions))
