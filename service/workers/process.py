"""A worker: steps its robots' simulations on the world clock, one period at a time.

`Worker` is the loop's state and logic, free of pipes (the in-process backend drives it
directly); `service.workers.loop.worker_main` is the process around it. Commands and
records are the types of `service.workers.protocol`. `k` counts a robot's control
periods; after a restart from a checkpoint the robot repeats the steps past it, and the
API drops every record whose `k` it has already seen.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

from service.clock import Clock
from service.workers.backend import SimBackend, SimRobot
from service.workers.obstacles import KnownObstacles
from service.workers.protocol import (
    HISTORY,
    PUBLISH,
    AddRobot,
    CancelMission,
    Checkpoint,
    CheckpointRec,
    Command,
    EventRec,
    ObstaclesChanged,
    ProfileRec,
    Record,
    RemoveRobot,
    ResetRobot,
    RestoreRobot,
    RobotStateRec,
    SpawnRec,
    StartedRec,
    StartFailedRec,
    StartMission,
    StatsRec,
    Stop,
    TelemetryRec,
    TelemetrySample,
    WorldShared,
)
from service.workers.stepping import MIN_BATCH, Batched, OneByOne, Stepper
from sim.events import SpeedProfile, wire
from sim.params import SimConfig
from sim.shared import SharedWorld
from sim.traffic import Hold, Yield
from sim.types import START_TOL_M

if TYPE_CHECKING:
    from service.workers.protocol import TrafficOrder
    from sim.fabmap import FabMap
    from sim.robot import StepOutput, Telemetry
    from sim.shared import RobotState
    from sim.types import Obstacle

log = logging.getLogger(__name__)

# rounds per loop turn at most: a worker far behind still reads its commands between them
MAX_CATCHUP_STEPS = 500
MARGIN_CHECK_EVERY = 5  # control periods: a margin crossing is seen within 50 ms of sim time
ETA_EVERY = 5  # states: a robot's predictions are made again every 0.5 s of world time
_TELEMETRY_FIELDS = TelemetrySample.__struct_fields__


@dataclass(frozen=True, slots=True)
class WorkerConfig:
    index: int
    map_name: str
    clock: Clock
    telemetry_hz: float  # [Hz] wall
    history_hz: float  # [Hz] sim
    checkpoint_s: float  # [s] sim
    margin_thresholds: tuple[float, ...]  # [s] crossing one publishes at once
    # robots due together from which they are stepped as one batch (0: one by one)
    batch_min_robots: int = MIN_BATCH


def sample_of(tel: Telemetry) -> TelemetrySample:
    """The sim's Telemetry as the pipe's record (the same fields, in the same order)."""
    return TelemetrySample(*[getattr(tel, f) for f in _TELEMETRY_FIELDS])


class _Robot:
    __slots__ = (
        "band",
        "eta",
        "eta_t",
        "id",
        "k",
        "last_ckpt_t",
        "last_hist_t",
        "last_mode",
        "last_pub_wall",
        "mission_id",
        "moving",
        "sim",
        "started_t",
        "unseen",
        "view",
        "world_t",
    )

    def __init__(self, robot_id: str, sim: SimRobot, k: int, world_t: float) -> None:
        self.id = robot_id
        self.sim = sim
        self.k = k  # control periods stepped
        self.world_t = world_t  # [s] world time at the end of step k
        self.moving = sim.moving  # as of its last step or the last command (`Worker._due`)
        self.last_pub_wall = -math.inf
        self.last_hist_t = -math.inf
        self.last_ckpt_t = -math.inf
        self.last_mode: str | None = None
        self.band: int | None = None
        self.mission_id: str | None = None  # the latest mission started on it
        self.started_t = -math.inf  # [s] world time it began
        # the order in force until the traffic rules have seen its route: wait where it
        # began (None once they have, or before any mission)
        self.unseen: Yield | None = None
        self.view: list[Obstacle] | None = None  # what its lasers see; None: to look up
        self.eta: tuple[tuple[float, float], ...] | None = None  # its last predictions
        self.eta_t = 0.0  # [s] world time they were made


class Worker:
    """The robots of one worker and the shared obstacles it was last told about."""

    def __init__(self, config: WorkerConfig, sim: SimBackend, fab_map: FabMap) -> None:
        self.config = config
        self._sim = sim
        self.fab_map = fab_map
        self.robots: dict[str, _Robot] = {}
        self.known = KnownObstacles()
        # Every robot's latest true footprint: this worker's own at the laser rate, the
        # others' as the API process last relayed them (at most a fleet tick behind).
        c = SimConfig()
        self.world = SharedWorld(c.robot, c.sensors.laser_range_m + 2.0)
        self.elsewhere = 0  # robots on the other workers, near these or not (as last relayed)
        self._scan_every = max(1, round(1.0 / (c.sensors.laser_hz * c.dt_s)))
        self.next_prune_wall = 0.0
        self.out: list[Record] = []
        self.steps = 0
        self.late_steps = 0
        self.running = True
        self._moving_known = False  # every robot's `moving` is its sim's (a command may change any)
        self.stepper: Stepper = (
            Batched(config.batch_min_robots) if config.batch_min_robots > 0 else OneByOne()
        )

    def _wall(self) -> float:
        """[s] wall seconds on the world clock's own scale (publish rates are wall rates)."""
        return self.config.clock.now() / self.config.clock.speed

    # --- commands ------------------------------------------------------------------

    def handle(self, cmd: Command) -> None:
        self._moving_known = False
        match cmd:
            case AddRobot(robot_id, pose):
                self._add(robot_id, self._sim.new_robot(pose, self.fab_map), 0)
            case RestoreRobot(robot_id, ckpt, mission_id):
                sim = self._sim.restore_robot(ckpt.blob, self.fab_map)
                r = _Robot(robot_id, sim, ckpt.k, ckpt.world_t_s)
                r.mission_id = mission_id
                r.last_ckpt_t = self._sim_t(r)
                self.robots[robot_id] = r
            case ResetRobot(robot_id, pose):
                old = self.robots.get(robot_id)
                # it keeps its clock too: it has stood idle since, and may start from then
                self._add(
                    robot_id,
                    self._sim.new_robot(pose, self.fab_map),
                    old.k if old else 0,
                    old.world_t if old else None,
                )
            case RemoveRobot(robot_id):
                self.robots.pop(robot_id, None)
                self.world.remove(robot_id)
            case StartMission():
                self._start(cmd)
            case CancelMission(robot_id, _):
                robot = self.robots.get(robot_id)
                if robot is not None and robot.sim.mission_active:
                    robot.sim.cancel()
                    self._emit_telemetry(robot, PUBLISH | HISTORY, self._wall())
            case ObstaclesChanged(added, removed):
                self.known.change(added, removed)
                self._forget_views()
            case WorldShared(states, orders, elsewhere):
                self.elsewhere = elsewhere
                self._share(states, orders)
            case Stop():
                self.running = False
            case _:
                raise ValueError(f"Unknown worker command {cmd!r}.")

    def _add(self, robot_id: str, sim: SimRobot, k: int, world_t: float | None = None) -> None:
        r = _Robot(robot_id, sim, k, self._aligned_now() if world_t is None else world_t)
        self.robots[robot_id] = r
        self._emit_telemetry(r, PUBLISH | HISTORY, self._wall())
        self._checkpoint(r)
        self._share_state(r)

    def _share(self, states: tuple[RobotState, ...], orders: tuple[TrafficOrder, ...]) -> None:
        """The API's relay of the shared world: the other workers' robots near those here
        (one that is no longer relayed has gone out of reach, or away), and the traffic
        rules' orders for the robots here."""
        for state in states:
            if state.id not in self.robots:
                self.world.update(state)
        known = {st.id for st in states} | set(self.robots)
        for rid in [rid for rid in self.world.states if rid not in known]:
            self.world.remove(rid)
        for o in orders:
            r = self.robots.get(o.robot_id)
            if r is not None:
                idle = not r.sim.moving
                if r.unseen is not None and (o.seen_s > r.started_t or not r.sim.mission_active):
                    r.unseen = None  # a decision that saw the route (or the mission is over)
                r.sim.set_traffic(r.unseen or o.order, frozenset(o.standing))
                if idle and r.sim.moving:
                    # sent to a refuge from rest: it has stood still until now, so its steps
                    # begin now (an idle robot is not stepped)
                    r.world_t = max(r.world_t, self._aligned_now(r.sim.config.dt_s))

    def _share_state(self, r: _Robot) -> None:
        """This robot's true state, for its neighbours here and, through the API, there."""
        # the predictions (a re-plan) every ETA_EVERY states; shifted to now in between
        n = r.k // self._scan_every
        eta = None
        if r.eta is not None and n % ETA_EVERY and r.sim.mission_active:
            age = r.world_t - r.eta_t
            eta = tuple([(s, t - age) for s, t in r.eta])
        state = r.sim.shared_state(r.id, r.world_t, eta)
        if eta is None:
            r.eta, r.eta_t = state.eta, r.world_t
        self.world.update(state)
        self.out.append(RobotStateRec(r.id, r.k, state))

    def _start(self, cmd: StartMission) -> None:
        r = self.robots.get(cmd.robot_id)
        if r is None:
            self.out.append(StartFailedRec(cmd.robot_id, cmd.mission_id, "the robot is gone"))
            return
        here = r.sim.pose()
        start = cmd.spec.start
        reuse = math.hypot(here.x - start.x, here.y - start.y) <= START_TOL_M
        # From where the API planned it, the API's plan is the plan; from anywhere else
        # (a cancel left the robot elsewhere) it is planned again, from the robot's pose.
        spec = dataclasses.replace(cmd.spec, start=here)
        dt = r.sim.config.dt_s
        start_world = min(
            self._aligned_now(dt), max(math.floor(cmd.at_world_s / dt) * dt, r.world_t)
        )
        try:
            plan = r.sim.start_mission(
                spec,
                cmd.mission_id,
                cmd.plan if reuse else None,
                cmd.deadline_world_s - start_world,
            )
        except ValueError as exc:  # PlanError is a ValueError
            problems = tuple(getattr(exc, "problems", ()))
            self.out.append(StartFailedRec(cmd.robot_id, cmd.mission_id, str(exc), problems))
            return
        r.world_t = start_world
        r.mission_id = cmd.mission_id
        # no grant, no entry from the first period: until a decision has seen its route,
        # the robot's authority ends where it stands (a robot alone needs no grant: alone
        # in the fleet as the API knew it, and as this worker hears of it)
        r.started_t = start_world
        alone = (
            cmd.alone
            and self.elsewhere == 0
            and all(rid == r.id for rid in (*self.robots, *self.world.states))
        )
        r.unseen = (
            None
            if alone
            else Yield(
                r.id,
                "",
                Hold(1, 0.0, here.x, here.y),
                ((here.x, here.y), (here.x, here.y)),
                "reserve",
                start_world,
                start_world,
                "the traffic rules have not seen its route yet",
            )
        )
        if r.unseen is not None:
            r.sim.set_traffic(r.unseen, frozenset())
        r.eta = None  # the last mission's predictions are not this one's
        r.last_hist_t = -math.inf
        r.band = None
        self.out.append(
            StartedRec(r.id, cmd.mission_id, r.world_t, r.k, here, None if reuse else plan)
        )
        self._emit_telemetry(r, PUBLISH | HISTORY, self._wall())
        self._checkpoint(r)
        # Robots started together would all checkpoint in the same period (a pickle costs
        # about a millisecond): spread their next ones over the interval.
        r.last_ckpt_t -= self.config.checkpoint_s * (zlib.crc32(r.id.encode()) % 997) / 997

    # --- stepping ------------------------------------------------------------------

    def _aligned_now(self, dt: float = 0.01) -> float:
        """The world time now, down to a whole control period: every robot then steps on
        the same grid, so the worker wakes once per period for all of them."""
        return math.floor(self.config.clock.now() / dt) * dt

    def _sim_t(self, r: _Robot) -> float:
        t = r.sim.mission_time()
        return float(t) if t is not None else -math.inf

    def _forget_views(self) -> None:
        """The known obstacles changed: each robot's lasers look them up again."""
        for r in self.robots.values():
            r.view = None

    def _view(self, r: _Robot) -> list[Obstacle]:
        """The obstacles and the other robots the lasers of `r` may see. The robots are
        looked up at the laser rate, when its lasers scan; the list is kept in between."""
        if r.view is None or r.k % self._scan_every == 0:
            base = self.known.seen_in(r.mission_id)
            others = self.world.view(r.id)
            r.view = [*base, *others] if others else base
        return r.view

    def prune_obstacles(self) -> None:
        """Forget the obstacles whose lifetime has passed for every robot of this worker."""
        if not self.robots:
            t_min = self.config.clock.now()
        else:
            t_min = min(r.world_t for r in self.robots.values())
        if self.known.prune(t_min):
            self._forget_views()

    def step_due(self) -> float | None:
        """Step every robot whose next period has come, in rounds of one period each (every
        robot due steps in a round, with the view of the world from before the round), until
        none is due or `MAX_CATCHUP_STEPS` rounds have run; return the world time next due."""
        clock = self.config.clock
        for _ in range(MAX_CATCHUP_STEPS):
            due, next_t = self._due(clock.now())
            if not due:
                return next_t
            self._round(due)
        return clock.now()  # still behind: due at once, once commands have been read

    def _due(self, now: float) -> tuple[list[_Robot], float | None]:
        """The robots whose next period ends by world time `now` [s] and that are furthest
        behind (those a period or more ahead of them wait for the next round), and when
        the first of the others is due (None: no other robot moves). Robots started
        while others were late thus come to step in the same periods as those: the same
        robots in every round, which a batch keeps (`service.workers.stepping`)."""
        due: list[_Robot] = []
        next_t: float | None = None
        lo = math.inf
        if not self._moving_known:
            for r in self.robots.values():
                r.moving = r.sim.moving
            self._moving_known = True
        for r in self.robots.values():
            if r.moving:
                t = r.world_t + r.sim.config.dt_s
                if t <= now:
                    due.append(r)
                    lo = min(lo, r.world_t)
                elif next_t is None or t < next_t:
                    next_t = t
        if due:
            half = due[0].sim.config.dt_s / 2
            behind = [r for r in due if r.world_t - lo < half]
            if len(behind) < len(due):
                return behind, now  # the others are due at once, after this round
        return due, next_t

    def _round(self, due: list[_Robot]) -> None:
        """One period of each robot in `due`."""
        views = [self._view(r) for r in due]
        ends = [r.world_t + r.sim.config.dt_s for r in due]
        outs = self.stepper.step([r.sim for r in due], views, ends)
        now = self.config.clock.now()  # the round's periods ended (late or not) by now
        for r, t_world, out in zip(due, ends, outs, strict=True):
            self._after_step(r, t_world, out, now)

    def _after_step(self, r: _Robot, t_world: float, out: StepOutput, now: float) -> None:
        """The bookkeeping of robot `r`'s period ending at `t_world` [s], stepped by world
        time `now` [s]: its state shared, what it spawned, its events, telemetry and
        checkpoint."""
        cfg = self.config
        dt = r.sim.config.dt_s
        r.world_t = t_world
        r.k += 1
        active = r.sim.mission_active
        r.moving = moving = active or r.sim.moving  # false: its mission or refuge move ended
        if r.k % self._scan_every == 0 or not moving:
            self._share_state(r)
        self.steps += 1
        if now - t_world > dt:
            self.late_steps += 1
        wall = now / cfg.clock.speed
        for obstacle in out.spawned:
            if self.known.spawned(obstacle):
                self.out.append(SpawnRec(r.id, r.k, obstacle))
                self._forget_views()
        flags = 0
        for ev in out.events:
            if isinstance(ev, SpeedProfile):  # typed across the pipe: the stream's, not a row
                self.out.append(ProfileRec(r.id, r.k, r.mission_id, ev))
            else:
                kind, data = wire(ev)
                self.out.append(EventRec(r.id, r.k, r.mission_id, ev.t_s, kind, data, time.time()))
            flags = PUBLISH | HISTORY
        t = r.sim.mission_time()
        if wall - r.last_pub_wall >= 1.0 / cfg.telemetry_hz:
            flags |= PUBLISH
        if active and t is not None and t - r.last_hist_t >= 1.0 / cfg.history_hz:
            flags |= HISTORY
        # The full telemetry costs a third of a step: build it when something is due, and
        # every few periods to catch a margin crossing or a change of mode at once.
        if flags or not moving or r.k % MARGIN_CHECK_EVERY == 0:
            tel = r.sim.telemetry()
            band = _band(tel.margin_s, cfg.margin_thresholds)
            if band != r.band or tel.mode != r.last_mode or not moving:
                flags |= PUBLISH
            if flags:
                self._emit_telemetry(r, flags, wall, tel, band)
        if t is not None and (t - r.last_ckpt_t >= cfg.checkpoint_s or not moving):
            self._checkpoint(r)

    def _emit_telemetry(
        self,
        r: _Robot,
        flags: int,
        wall: float,
        tel: Telemetry | None = None,
        band: int | None = None,
    ) -> None:
        tel = tel if tel is not None else r.sim.telemetry()
        if flags & PUBLISH:
            r.last_pub_wall = wall
            r.last_mode = tel.mode
            r.band = (
                band if band is not None else _band(tel.margin_s, self.config.margin_thresholds)
            )
        if flags & HISTORY and tel.t_s is not None:
            r.last_hist_t = tel.t_s
        self.out.append(TelemetryRec(r.id, r.k, sample_of(tel), flags, time.time()))

    def _checkpoint(self, r: _Robot) -> None:
        self.stepper.settle(r.sim)
        t = r.sim.mission_time()
        r.last_ckpt_t = t if t is not None else -math.inf
        self.out.append(CheckpointRec(r.id, Checkpoint(r.k, r.world_t, r.sim.checkpoint())))

    def stats(self, send_blocked_s: float = 0.0) -> StatsRec:
        return StatsRec(self.steps, self.late_steps, send_blocked_s)

    def take_output(self) -> list[Record]:
        out, self.out = self.out, []
        return out


def _band(margin_s: float | None, thresholds: tuple[float, ...]) -> int | None:
    """How many thresholds the margin is at or above: a change is a crossing."""
    if margin_s is None:
        return None
    return sum([margin_s >= th for th in thresholds])  # a list: faster than a generator
