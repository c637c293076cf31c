"""One simulated robot, stepped one control period at a time.

Each step: the sensors measure the true state (y = C X + w), the Kalman filter updates
the estimate, the corner lasers scan (at their own rate), the navigator decides what to
do (follow the plan, stop for an obstacle, bypass it, wait, recover the delay), the
reference of the current straight line is evaluated, the feedback-linearising controller
turns it into wheel torques from the *estimate*, and the plant is integrated over the
period. Nothing here reads a clock: time advances by `config.dt_s` per step.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim import model, profiles
from sim.estimator import Estimator
from sim.params import SimConfig
from sim.placement import ahead_of_robot, half_extents
from sim.planning import (
    LegPlan,
    MissionPlan,
    PlanError,
    check_on_map,
    on_schedule,
    plan_mission,
)
from sim.profiles import Profile
from sim.types import Action, Disturbance, Event, MissionSpec, Mode, Obstacle, Pose, Rect
from sim.world import FabMap, LaserRig, LaserScan, RectSet, lateral_clearance, unexplained_hits

ASSUMED_DEPTH_M = 1.5  # [m] depth of an obstacle assumed for the map check before its side is seen
NOISE_BLOCK = 512  # sensor noise is drawn this many periods at a time
CULL_SLACK_M = 1.0  # [m] the lasers' scene is re-culled after this much travel
MAX_BYPASS_DEPTH_M = 5.0  # [m] hits farther behind the near face belong to something else
MARGIN_DECIMALS = 6  # [s] the margin is reported to the microsecond
RESTOP_M = 0.05  # [m] a near face seen this much closer than before re-plans the approach


@dataclass(frozen=True, slots=True)
class Telemetry:
    """What a robot reports each control period (estimated state, as a real robot would)."""

    mission_id: str | None
    t_s: float | None  # [s] since mission start
    x: float  # [m]
    y: float  # [m]
    theta: float  # [rad]
    vx: float  # [m/s] world frame
    vy: float  # [m/s]
    omega: float  # [rad/s]
    speed_mps: float
    v_ref_mps: float
    mode: Mode
    leg: int | None  # 1-based
    margin_s: float | None
    lateness_s: float | None  # predicted while running, final once done


@dataclass(slots=True)
class StepOutput:
    """What one control period produced besides the motion: events, and the mission's own
    disturbances that appeared (the caller adds them to the shared world)."""

    events: list[Event] = field(default_factory=list)
    spawned: list[Obstacle] = field(default_factory=list)


@dataclass(slots=True)
class _Line:
    """A straight-line reference: origin + s(t) · u, heading θ0 + Δθ · s / length."""

    ox: float
    oy: float
    ux: float
    uy: float
    length: float
    theta0: float
    dtheta: float
    profile: Profile

    def ref(self, t: float) -> tuple[float, ...]:
        s, v, a = self.profile.at(t)
        k = self.dtheta / self.length if self.length > 0 else 0.0
        return (
            self.ox + s * self.ux,
            self.oy + s * self.uy,
            self.theta0 + k * s,
            v * self.ux,
            v * self.uy,
            k * v,
            a * self.ux,
            a * self.uy,
            k * a,
            v,
        )


@dataclass(slots=True)
class _Obstacle:
    """What the navigator knows of the obstacle it is dealing with."""

    at_s: float
    s_near: float  # [m] along the leg, its nearest face
    e_lo: float  # [m] lateral extent seen, path frame (left positive)
    e_hi: float
    ref_profile: Profile  # the leg profile in force when it was seen (for its delay)
    action: Action | None = None
    delay_s: float | None = None


@dataclass(slots=True)
class _Bypass:
    side: int  # +1 left, -1 right
    e_target: float  # [m] lateral offset of the robot's centre while passing
    s_start: float  # [m] along the leg where the robot stepped aside
    s_pass: float  # [m] along the leg where it steps back
    stage: str  # "aside" | "forward" | "back"
    held: bool = False  # stopped on the current line: something stepped into it
    end_blocked: bool = False  # beside the waypoint, which something unexpected occupies


@dataclass(slots=True)
class _Run:
    """A mission under way."""

    id: str
    spec: MissionSpec
    plan: MissionPlan
    t0: float  # [s] robot clock at mission start
    leg_i: int = 0
    mode: Mode = "following"
    leg_profile: Profile | None = None
    leg_results: list[dict[str, Any]] = field(default_factory=list)
    obstacles: list[_Obstacle] = field(default_factory=list)
    current: _Obstacle | None = None
    bypass: _Bypass | None = None
    pending: list[tuple[int, Disturbance]] = field(default_factory=list)
    s_hold: float = 0.0
    clear_since: float | None = None  # [s] since when the lasers have seen the way clear
    margin_s: float = 0.0
    end_s: float | None = None
    status: str = "running"


class RobotSim:
    """A robot on a fab map: plant, sensors, estimator, controller and navigator."""

    def __init__(
        self, pose: Pose, fab_map: FabMap, config: SimConfig | None = None, seed: int = 0
    ) -> None:
        self.config = config or SimConfig()
        self.config.validate()
        c = self.config
        self._rng = np.random.default_rng(seed)
        self._x: model.State = (pose.x, pose.y, pose.theta, 0.0, 0.0, 0.0)
        self._est = Estimator.start(
            (pose.x, pose.y, pose.theta),
            c.sensors.sigma_xy_m,
            c.sensors.sigma_theta_rad,
            c.controller.accel_process_sigma,
        )
        self._acc_cmd: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._t = 0.0
        self._k = 0  # steps taken
        self._gains = c.controller.gains()
        self._scan_every = max(1, round(1.0 / (c.sensors.laser_hz * c.dt_s)))
        self._noise: list[list[float]] = []
        self._noise_state: Mapping[str, Any] | None = None
        self._noise_i = 0
        self._line = self._hold_line(pose.x, pose.y, pose.theta)
        self._ref: tuple[float, ...] = self._line.ref(0.0)
        self._track_err = 0.0
        self._run: _Run | None = None
        self._last_scan: tuple[LaserScan, np.ndarray] | None = None
        self._attach(fab_map)

    # ------------------------------------------------------------------ lifecycle

    def _attach(self, fab_map: FabMap) -> None:
        c = self.config
        self.fab_map = fab_map
        self._map_rects: RectSet = fab_map.rects
        self._rig = LaserRig(
            chassis_length_m=c.robot.length_m,
            chassis_width_m=c.robot.width_m,
            beams_per_scanner=c.sensors.laser_beams,
            max_range_m=c.sensors.laser_range_m,
            range_sigma_m=c.sensors.laser_sigma_m,
        )
        self._scene_key: tuple[str, ...] | None = None
        self._scene: RectSet = self._map_rects
        self._near_map: RectSet = self._map_rects
        self._cull_xy = (math.inf, math.inf)

    def checkpoint(self) -> bytes:
        """The whole state, to resume exactly where it is (the map is not included)."""
        state = {k: getattr(self, k) for k in self.__dict__ if k not in _UNSAVED}
        del state["_noise"]  # more than half the size: redrawn from `_noise_state` instead
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @classmethod
    def restore(cls, blob: bytes, fab_map: FabMap) -> RobotSim:
        robot = cls.__new__(cls)
        robot.__dict__.update(pickle.loads(blob))
        robot._noise = []
        if robot._noise_state is not None:
            again = np.random.default_rng()
            again.bit_generator.state = robot._noise_state
            robot._noise = again.standard_normal((NOISE_BLOCK, 3)).tolist()
        robot._attach(fab_map)
        return robot

    # ------------------------------------------------------------------ queries

    def pose(self) -> Pose:
        """The estimated pose, as the robot knows it."""
        x = self._est.x
        return Pose(x[0], x[1], x[2])

    def reference_position(self) -> tuple[float, float]:
        """Where the reference wanted the robot at the last step [m]."""
        return self._ref[0], self._ref[1]

    def tracking_error(self) -> float:
        """[m] distance of the true position from the reference at the last step."""
        return self._track_err

    def true_state(self) -> model.State:
        """The plant's true state X (for evaluation; the robot itself never sees it)."""
        return self._x

    @property
    def mission_active(self) -> bool:
        return self._run is not None and self._run.status == "running"

    @property
    def mission_id(self) -> str | None:
        return self._run.id if self._run is not None else None

    @property
    def plan(self) -> MissionPlan | None:
        return self._run.plan if self._run is not None else None

    def mission_time(self) -> float | None:
        return self._t - self._run.t0 if self._run is not None else None

    def telemetry(self) -> Telemetry:
        x = self._est.x
        run = self._run
        ref = self._ref
        active = run is not None
        margin = run.margin_s if run else None
        lateness: float | None = None
        if run is not None:
            if run.end_s is not None:
                lateness = max(0.0, run.end_s - run.plan.deadline_s)
            else:
                lateness = max(0.0, -run.margin_s)
        return Telemetry(
            mission_id=run.id if run else None,
            t_s=(self._t - run.t0) if run else None,
            x=x[0],
            y=x[1],
            theta=x[2],
            vx=x[3],
            vy=x[4],
            omega=x[5],
            speed_mps=math.hypot(x[3], x[4]),
            v_ref_mps=abs(ref[9]),
            mode=run.mode if active and run else "idle",
            leg=(run.leg_i + 1) if run and run.leg_i < len(run.plan.legs) else None,
            margin_s=margin,
            lateness_s=lateness,
        )

    # ------------------------------------------------------------------ missions

    def start_mission(
        self,
        spec: MissionSpec,
        mission_id: str,
        plan: MissionPlan | None = None,
        deadline_s: float | None = None,
    ) -> MissionPlan:
        """Plan `spec` and start it now. Raises PlanError when a leg is shorter than its
        t_min or crosses the map's fixtures; `spec.start` is overridden by nothing: it must
        be where the robot is (within 0.1 m). `plan`: the plan of `spec` made and checked
        on this map already (by the API, at this robot's limits), used as it is.
        `deadline_s` [s from now]: when the mission must end, if not at its planned end
        (`sim.planning.on_schedule`: a late start is recovered like any delay)."""
        if plan is None:
            plan = plan_mission(spec, self.config.rec, self.config.max)
            problems = check_on_map(spec, self.fab_map)
            if problems:
                raise PlanError(problems)
        if deadline_s is not None:
            plan = on_schedule(plan, deadline_s)
        here = self.pose()
        if math.hypot(spec.start.x - here.x, spec.start.y - here.y) > 0.1:
            raise ValueError(
                f"the mission starts at ({spec.start.x:g}, {spec.start.y:g}) but the robot is "
                f"at ({here.x:.2f}, {here.y:.2f})"
            )
        run = _Run(id=mission_id, spec=spec, plan=plan, t0=self._t)
        run.pending = sorted(enumerate(spec.disturbances), key=lambda p: p[1].at_s)
        run.margin_s = plan.margin_start_s
        self._run = run
        self._begin_leg(0, 0.0, [])
        return plan

    def cancel(self) -> None:
        """Brake to rest where it is; the mission ends as cancelled."""
        run = self._run
        if run is None or run.status != "running":
            return
        tau = self._t - run.t0
        s, v, _ = self._line.profile.at(tau)
        brake = self.config.max.d_mps2
        self._line.profile = profiles.min_time(
            s, v, s + v * v / (2 * brake), profiles.Limits(max(v, 1e-3), brake, brake), tau
        )
        run.status = "cancelled"
        run.mode = "done"
        run.end_s = tau

    # ------------------------------------------------------------------ the step

    def step(self, obstacles: Sequence[Obstacle] = (), world_t_s: float = 0.0) -> StepOutput:
        """Advance one control period. `obstacles`: the shared world's dynamic obstacles."""
        c = self.config
        dt = c.dt_s
        events: list[Event] = []
        spawned: list[Obstacle] = []
        run = self._run
        tau = self._t - run.t0 if run else self._t

        if run is not None and run.status == "running":
            while run.pending and run.pending[0][1].at_s <= tau + 1e-9:
                i, d = run.pending.pop(0)
                spawned.append(self._spawn(run, i, d, world_t_s))

        # measure and estimate
        n = self._next_noise()
        y = (
            self._x[0] + n[0] * c.sensors.sigma_xy_m,
            self._x[1] + n[1] * c.sensors.sigma_xy_m,
            self._x[2] + n[2] * c.sensors.sigma_theta_rad,
        )
        if self._k > 0:
            self._est.step(self._acc_cmd, y, dt)

        # lasers, at their own rate
        scan_now = self._k % self._scan_every == 0 and run is not None and run.status == "running"
        if scan_now:
            self._last_scan = self._scan([*obstacles, *spawned], world_t_s)

        if run is not None and run.status == "running":
            self._navigate(run, tau, scan_now, events)

        # control: feedback linearisation on the estimate, eq. (6)
        ref = self._line.ref(tau)
        a0, a1 = self._gains
        est = self._est.x
        eth = math.atan2(math.sin(ref[2] - est[2]), math.cos(ref[2] - est[2]))
        acc = (
            ref[6] + a1 * (ref[3] - est[3]) + a0 * (ref[0] - est[0]),
            ref[7] + a1 * (ref[4] - est[4]) + a0 * (ref[1] - est[1]),
            ref[8] + a1 * (ref[5] - est[5]) + a0 * eth,
        )
        u = model.torques_for(acc[0], acc[1], acc[2], est[2], c.robot)
        x = self._x
        self._track_err = math.hypot(x[0] - ref[0], x[1] - ref[1])
        self._x = model.step(x, u, dt, c.robot)
        self._acc_cmd = acc
        self._ref = ref
        self._t += dt
        self._k += 1
        return StepOutput(events, spawned)

    # ------------------------------------------------------------------ internals

    def _next_noise(self) -> list[float]:
        """Three standard normal draws (x, y, θ sensors), from a block drawn 512 at a time."""
        if self._noise_i >= len(self._noise):
            self._noise_state = self._rng.bit_generator.state  # to redraw it on restore
            self._noise = self._rng.standard_normal((NOISE_BLOCK, 3)).tolist()
            self._noise_i = 0
        row: list[float] = self._noise[self._noise_i]
        self._noise_i += 1
        return row

    def _hold_line(self, x: float, y: float, theta: float, t: float = 0.0) -> _Line:
        return _Line(x, y, 1.0, 0.0, 0.0, theta, 0.0, Profile(t, 0.0, 0.0, (), ()))

    def _scan(
        self, obstacles: Sequence[Obstacle], world_t_s: float
    ) -> tuple[LaserScan, np.ndarray]:
        mission = self._run.id if self._run is not None else None
        alive = [o for o in obstacles if o.alive(world_t_s) and o.seen_by(mission)]
        key = tuple(o.id for o in alive)
        x = self._x
        moved = math.hypot(x[0] - self._cull_xy[0], x[1] - self._cull_xy[1])
        if key != self._scene_key or moved > CULL_SLACK_M:
            # Only what the lasers can reach matters: cull once per metre of travel.
            r = self.config.robot
            reach = self.config.sensors.laser_range_m + math.hypot(r.length_m, r.width_m) / 2
            near_map = self._map_rects.near(x[0], x[1], reach + CULL_SLACK_M)
            self._near_map = near_map
            self._scene = (
                near_map.merged(RectSet.from_rects([o.rect for o in alive])) if alive else near_map
            )
            self._scene_key = key
            self._cull_xy = (x[0], x[1])
        # The beams travel from the true pose; the robot places what they hit from where
        # it believes it is (its estimate), as a real robot does.
        scan = self._rig.scan(Pose(x[0], x[1], x[2]), self._scene, self._rng)
        est = self._est.x
        c, s = math.cos(est[2]), math.sin(est[2])
        rot_t = np.array([[c, s], [-s, c]])
        origins = self._rig.origins_robot @ rot_t + (est[0], est[1])
        points = origins + scan.ranges_m[:, None] * (self._rig.directions_robot @ rot_t)
        scan = dataclasses.replace(scan, origins=origins, points=points)
        return scan, unexplained_hits(scan, self._near_map, self.config.nav.map_tol_m)

    def _footprint(self, heading: float, theta: float) -> tuple[float, float]:
        """Half extents of the chassis (along, across) a direction of travel [m]."""
        return half_extents(self.config.robot, heading, theta)

    def _leg_frame_points(self, lp: LegPlan) -> tuple[np.ndarray, np.ndarray] | None:
        """Unexplained hit points of the last scan in the leg's path frame: (s, e)."""
        return self._hits_in_frame(
            lp.start.x, lp.start.y, math.cos(lp.heading_rad), math.sin(lp.heading_rad)
        )

    def _beam_gaps(self) -> np.ndarray:
        """[m] per unexplained hit of the last scan (as `_hits_in_frame` orders them): the
        gap to the next beam of its scanner at its range, how far an edge may lie beyond it."""
        assert self._last_scan is not None
        scan, mask = self._last_scan
        sensors = self.config.sensors
        step = self._rig.fov_rad / max(sensors.laser_beams - 1, 1)
        gaps: np.ndarray = scan.ranges_m[mask] * step
        return gaps

    def _hits_in_frame(
        self, ox: float, oy: float, ux: float, uy: float
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Unexplained hit points of the last scan in the frame with origin (ox, oy) and unit
        x axis (ux, uy): (along, to the left), or None when there are none."""
        if self._last_scan is None:
            return None
        scan, mask = self._last_scan
        if not mask.any():
            return None
        pts = scan.points[mask]
        dx, dy = pts[:, 0] - ox, pts[:, 1] - oy
        return ux * dx + uy * dy, -uy * dx + ux * dy

    def _spawn(self, run: _Run, i: int, d: Disturbance, world_t_s: float) -> Obstacle:
        """Place a mission disturbance: at its point, or `ahead_m` in front of the robot
        along its route (into the next legs when the current one ends sooner)."""
        name = f"disturbance {i}"
        if d.ahead_m is None:
            assert d.x is not None and d.y is not None
            rect = Rect(d.x, d.y, d.depth_m, d.width_m, d.yaw_rad, "obstacle", name)
            return Obstacle(f"{run.id}-d{i}", rect, world_t_s, d.lifetime_s, run.id)
        x = self._x
        cx, cy, yaw = ahead_of_robot(
            self.config.robot,
            x[0],
            x[1],
            x[2],
            run.plan.legs,
            run.leg_i,
            d.ahead_m,
            d.depth_m,
            d.offset_m,
        )
        rect = Rect(cx, cy, d.depth_m, d.width_m, yaw, "obstacle", name)
        return Obstacle(f"{run.id}-d{i}", rect, world_t_s, d.lifetime_s, run.id)

    def _leg_line(self, lp: LegPlan, profile: Profile) -> _Line:
        dth = math.atan2(
            math.sin(lp.end.theta - lp.start.theta), math.cos(lp.end.theta - lp.start.theta)
        )
        return _Line(
            lp.start.x,
            lp.start.y,
            math.cos(lp.heading_rad),
            math.sin(lp.heading_rad),
            lp.distance_m,
            lp.start.theta,
            dth,
            profile,
        )

    def _replan(self, run: _Run, leg_i: int, s0: float, v0: float, tau: float) -> Profile:
        """The profile that recovers a delay from (s0, v0) at tau, with the max limits."""
        lp = run.plan.legs[leg_i]
        lim = self.config.max
        if run.spec.policy == "asap":
            return profiles.catch_up(lp.profile, s0, v0, tau, lp.distance_m, lim)
        remaining = lp.planned_end_s - tau
        if profiles.min_time_s(s0, v0, lp.distance_m, lim) < remaining:
            return profiles.fit_duration(s0, v0, lp.distance_m, remaining, lim, tau)
        return profiles.min_time(s0, v0, lp.distance_m, lim, tau)

    def _begin_leg(self, leg_i: int, tau: float, events: list[Event]) -> None:
        run = self._run
        assert run is not None
        lp = run.plan.legs[leg_i]
        run.leg_i = leg_i
        if tau <= lp.planned_start_s + 1e-6:
            prof = lp.profile
            run.mode = "following"
        else:  # the previous leg ended late: start this one on a recovery profile
            prof = self._replan(run, leg_i, 0.0, 0.0, tau)
            run.mode = "recovering"
            events.append(Event(tau, "replanned", {"leg": lp.index, "reason": "late_start"}))
        run.leg_profile = prof
        self._line = self._leg_line(lp, prof)
        if leg_i == 0:
            events.append(self._profile_event(tau, "planned"))

    def _set_leg_profile(
        self, run: _Run, prof: Profile, tau: float, events: list[Event], why: str
    ) -> None:
        lp = run.plan.legs[run.leg_i]
        run.leg_profile = prof
        run.mode = "recovering"
        self._line = self._leg_line(lp, prof)
        events.append(Event(tau, "replanned", {"leg": lp.index, "reason": why}))
        events.append(self._profile_event(tau, "reconfigured"))

    def _profile_event(self, tau: float, reason: str) -> Event:
        ts, vs = self.predicted_profile(tau)
        return Event(tau, "profile", {"reason": reason, "t_s": ts, "v_mps": vs})

    def predicted_profile(self, tau: float) -> tuple[list[float], list[float]]:
        """The reference speed from `tau` to the end if nothing else happens: breakpoints
        of a piecewise-linear v(t) (mission time)."""
        run = self._run
        assert run is not None and run.leg_profile is not None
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

        add(run.leg_profile, tau)
        t_end = run.leg_profile.t_end
        for j in range(run.leg_i + 1, len(run.plan.legs)):
            lp = run.plan.legs[j]
            if t_end <= lp.planned_start_s + 1e-6:
                p = lp.profile
            else:
                p = self._replan(run, j, 0.0, 0.0, t_end)
            add(p, p.t0)
            t_end = p.t_end
        return [round(t, 4) for t in ts], [round(max(v, 0.0), 4) for v in vs]

    def _finish_leg(self, run: _Run, tau: float, end_s: float, events: list[Event]) -> None:
        lp = run.plan.legs[run.leg_i]
        lateness = max(0.0, end_s - lp.planned_end_s)
        result = {
            "index": lp.index,
            "planned_end_s": lp.planned_end_s,
            "actual_end_s": end_s,
            "lateness_s": lateness,
        }
        run.leg_results.append(result)
        events.append(Event(tau, "leg_completed", dict(result)))
        if run.leg_i + 1 < len(run.plan.legs):
            nxt = run.plan.legs[run.leg_i + 1]
            self._begin_leg(run.leg_i + 1, max(end_s, nxt.planned_start_s), events)
            if run.mode == "recovering":
                events.append(self._profile_event(tau, "reconfigured"))
        else:
            run.status = "completed"
            run.mode = "done"
            run.end_s = end_s
            run.margin_s = run.plan.deadline_s - end_s
            wp = lp.end
            self._line = self._hold_line(wp.x, wp.y, wp.theta, tau)
            events.append(
                Event(
                    tau,
                    "mission_completed",
                    {
                        "final_lateness_s": max(0.0, end_s - run.plan.deadline_s),
                        "legs": [dict(r) for r in run.leg_results],
                        "obstacles": self.obstacle_summary(),
                    },
                )
            )

    def obstacle_summary(self) -> list[dict[str, Any]]:
        run = self._run
        if run is None:
            return []
        return [
            {"at_s": round(o.at_s, 3), "action": o.action, "delay_s": o.delay_s}
            for o in run.obstacles
        ]

    def leg_results(self) -> list[dict[str, Any]]:
        return [dict(r) for r in self._run.leg_results] if self._run else []

    # ------------------------------------------------------------------ navigator

    def _navigate(self, run: _Run, tau: float, scanned: bool, events: list[Event]) -> None:
        nav = self.config.nav
        lp = run.plan.legs[run.leg_i]
        mode = run.mode
        if mode in ("following", "recovering"):
            prof = run.leg_profile
            assert prof is not None
            s, v, _ = prof.at(tau)
            if scanned and (hit := self._obstacle_ahead(lp, s)) is not None:
                run.current = _Obstacle(tau, hit, 0.0, 0.0, prof)
                run.obstacles.append(run.current)
                run.mode = "stopping"
                stop = self._approach(run, lp, s, v, hit, tau)
                events.append(
                    Event(
                        tau,
                        "obstacle_detected",
                        {
                            "leg": lp.index,
                            "distance_m": round(hit - s, 3),
                            "speed_mps": round(v, 4),
                            "stop_in_m": round(stop.s_end - s, 4),
                        },
                    )
                )
                self._update_margin(run, tau)
                return
            if mode == "recovering":
                sp, vp, _ = lp.profile.at(tau)
                if abs(sp - s) < 1e-6 and abs(vp - v) < 1e-6 and tau > lp.profile.t0:
                    run.mode = "following"
            if tau >= prof.t_end - 1e-9:
                est = self._est.x
                if math.hypot(est[0] - lp.end.x, est[1] - lp.end.y) <= nav.arrive_tol_m:
                    end_s = prof.t_end if tau - prof.t_end < 2 * self.config.dt_s else tau
                    self._finish_leg(run, tau, end_s, events)
                    if run.status != "running":
                        return
        elif mode == "stopping":
            prof = run.leg_profile
            assert prof is not None and run.current is not None
            s, v, _ = prof.at(tau)
            if scanned:
                hit = self._obstacle_ahead(lp, s)
                if hit is None:  # it left before the robot stopped: go on at once
                    self._obstacle_cleared(run, tau, s, events)
                    self._set_leg_profile(
                        run, self._replan(run, run.leg_i, s, v, tau), tau, events, "obstacle_left"
                    )
                    return
                if hit < run.current.s_near - RESTOP_M:  # its near face is closer than seen
                    self._approach(run, lp, s, v, hit, tau)
                run.current.s_near = min(run.current.s_near, hit)
            if tau >= prof.t_end and scanned:
                self._decide(run, lp, prof.s_end, tau, events)
        elif mode == "waiting":
            if scanned and self._seen_clear(run, tau, self._obstacle_ahead(lp, run.s_hold)):
                self._obstacle_cleared(run, tau, run.s_hold, events)
                self._set_leg_profile(
                    run,
                    self._replan(run, run.leg_i, run.s_hold, 0.0, tau),
                    tau,
                    events,
                    "obstacle_left",
                )
                return
        elif mode == "bypassing":
            self._bypass_step(run, lp, tau, scanned, events)
        self._update_margin(run, tau)

    def _approach(
        self, run: _Run, lp: LegPlan, s: float, v: float, hit: float, tau: float
    ) -> Profile:
        """Head for the stop point short of an obstacle whose near face is at `hit`: the
        time-optimal approach at the recommended limits from (s, v), braking harder only
        when the stop point is closer than the stopping distance."""
        nav = self.config.nav
        half_along, _ = self._footprint(lp.heading_rad, self._line.theta0)
        s_stop = min(hit - nav.protection_m - half_along, lp.distance_m)
        stop = profiles.stop_at(s, v, max(s_stop, s), self.config.rec, tau, nav.brake_mps2)
        run.leg_profile = stop
        self._line = self._leg_line(lp, stop)
        return stop

    def _obstacle_ahead(self, lp: LegPlan, s_robot: float) -> float | None:
        """Along-leg position [m] of the nearest unexpected hit in the robot's corridor ahead,
        up to the protection distance beyond the footprint on the waypoint."""
        pts = self._leg_frame_points(lp)
        if pts is None:
            return None
        s_hits, e_hits = pts
        nav = self.config.nav
        half_along, half_across = self._footprint(lp.heading_rad, self._line.theta0)
        front = s_robot + half_along
        sel = (
            (s_hits > front - 0.05)
            & (s_hits < front + nav.detect_m)
            & (np.abs(e_hits) < half_across + nav.corridor_margin_m)
            & (s_hits < lp.distance_m + half_along + nav.protection_m)
        )
        if not sel.any():
            return None
        return float(s_hits[sel].min())

    def _decide(
        self, run: _Run, lp: LegPlan, s_robot: float, tau: float, events: list[Event]
    ) -> None:
        """Stopped before an obstacle: bypass on the left if it fits, else on the right,
        else wait (paper section 3.3)."""
        nav = self.config.nav
        obs = run.current
        assert obs is not None
        pts = self._leg_frame_points(lp)
        half_along, half_across = self._footprint(lp.heading_rad, self._line.theta0)
        side_reach = nav.max_bypass_offset_m + half_across + 1.0
        action: Action = "wait"
        target = 0.0
        if pts is not None:
            s_hits, e_hits = pts
            body = (
                (s_hits >= obs.s_near - 0.05)
                & (s_hits <= obs.s_near + ASSUMED_DEPTH_M)
                & (np.abs(e_hits) <= side_reach)
            )
            if body.any():
                # the edge lies at most one beam gap beyond the outermost hit on it
                gaps = self._beam_gaps()[body]
                e_body = e_hits[body]
                lo, hi = int(np.argmin(e_body)), int(np.argmax(e_body))
                obs.e_lo = float(e_body[lo] - gaps[lo])
                obs.e_hi = float(e_body[hi] + gaps[hi])
            # Near the leg's end the bypass rejoins at the waypoint: the room it needs
            # ends there, however far the obstacle may reach beyond it.
            s_far = min(
                obs.s_near + ASSUMED_DEPTH_M + nav.clearance_m + 2 * half_along,
                lp.distance_m + half_along,
            )
            if s_far > s_robot:
                for side, edge in ((1, obs.e_hi), (-1, obs.e_lo)):
                    e_target = edge + side * (nav.clearance_m + half_across)
                    if abs(e_target) > nav.max_bypass_offset_m:
                        continue
                    outer = abs(e_target) + half_across + nav.clearance_m
                    room = lateral_clearance(
                        self.fab_map,
                        (lp.start.x, lp.start.y),
                        lp.heading_rad,
                        s_robot - half_along,
                        s_far,
                        0.0,
                        side,
                    )
                    # lasers: anything else unexpected in the strip the robot would use
                    strip = (
                        (s_hits >= s_robot - half_along)
                        & (s_hits <= s_far)
                        & (side * e_hits > side * edge + 0.05)
                        & (side * e_hits <= outer)
                    )
                    if room >= outer and not strip.any():
                        action = "bypass_left" if side > 0 else "bypass_right"
                        target = e_target
                        break
        obs.action = action
        events.append(Event(tau, "obstacle_action", {"leg": lp.index, "action": action}))
        if action == "wait":
            run.mode = "waiting"
            run.s_hold = s_robot
            self._line = self._leg_line(lp, Profile(tau, s_robot, 0.0, (), ()))
            return
        side = 1 if action == "bypass_left" else -1
        run.bypass = _Bypass(side, target, s_robot, s_robot, "aside")
        run.mode = "bypassing"
        self._bypass_line(lp, s_robot, 0.0, s_robot, target, tau)

    def _bypass_line(
        self,
        lp: LegPlan,
        s0: float,
        e0: float,
        s1: float,
        e1: float,
        tau: float,
        v0: float = 0.0,
    ) -> None:
        """A straight bypass segment from (s0, e0) to (s1, e1) in the leg frame, at the
        recommended limits."""
        c, s = math.cos(lp.heading_rad), math.sin(lp.heading_rad)
        ox, oy = lp.start.x + c * s0 - s * e0, lp.start.y + s * s0 + c * e0
        ds, de = s1 - s0, e1 - e0
        length = math.hypot(ds, de)
        ux, uy = (c * ds - s * de) / length, (s * ds + c * de) / length
        prof = profiles.min_time(0.0, v0, length, self.config.rec, tau)
        theta_now = self._line.ref(tau)[2]
        self._line = _Line(ox, oy, ux, uy, length, theta_now, 0.0, prof)

    def _bypass_step(
        self, run: _Run, lp: LegPlan, tau: float, scanned: bool, events: list[Event]
    ) -> None:
        nav = self.config.nav
        bp = run.bypass
        obs = run.current
        assert bp is not None and obs is not None
        half_along, _ = self._footprint(lp.heading_rad, self._line.theta0)
        line = self._line
        if scanned and self._hold_for_blocker(line, bp, tau, events):
            return
        if bp.held:
            return
        if bp.stage == "forward" and scanned:
            pts = self._leg_frame_points(lp)
            if pts is not None:
                s_hits, e_hits = pts
                side_face = (
                    (s_hits >= obs.s_near - 0.05)
                    & (e_hits >= obs.e_lo - 0.1)
                    & (e_hits <= obs.e_hi + 0.1)
                    & (s_hits <= obs.s_near + MAX_BYPASS_DEPTH_M)
                )
                if side_face.any():
                    s_side = s_hits[side_face]
                    far = int(np.argmax(s_side))  # the far side: one beam gap beyond at most
                    s_far = float(s_side[far] + self._beam_gaps()[side_face][far])
                    s_pass = s_far + nav.clearance_m + half_along
                    s_pass = min(s_pass, lp.distance_m)
                    if s_pass > bp.s_pass + 0.02:
                        s_now, v_now, _ = line.profile.at(tau)
                        bp.s_pass = s_pass
                        self._bypass_line(
                            lp,
                            bp.s_start + s_now,
                            bp.e_target,
                            s_pass,
                            bp.e_target,
                            tau,
                            v_now,
                        )
                        line = self._line
                        bp.s_start = bp.s_start + s_now
        if tau < line.profile.t_end:
            return
        if bp.stage == "aside":
            bp.stage = "forward"
            s_pass = min(obs.s_near + 0.3 + nav.clearance_m + half_along, lp.distance_m)
            bp.s_pass = s_pass
            self._bypass_line(lp, bp.s_start, bp.e_target, s_pass, bp.e_target, tau)
        elif bp.stage == "forward":
            if bp.s_pass >= lp.distance_m - 1e-6 and not self._rejoin_waypoint(
                run, lp, bp, tau, scanned, events
            ):
                return
            bp.stage = "back"
            self._bypass_line(lp, bp.s_pass, bp.e_target, bp.s_pass, 0.0, tau)
        else:
            run.bypass = None
            self._obstacle_cleared(run, tau, bp.s_pass, events)
            self._set_leg_profile(
                run, self._replan(run, run.leg_i, bp.s_pass, 0.0, tau), tau, events, "bypassed"
            )

    def _rejoin_waypoint(
        self, run: _Run, lp: LegPlan, bp: _Bypass, tau: float, scanned: bool, events: list[Event]
    ) -> bool:
        """Beside the waypoint at the end of a bypass: whether the robot may step back onto
        it. It stays aside while anything unexpected stands within the clearance of the
        robot's footprint on the waypoint, or within the protection distance ahead of it
        (stepping back that close would stop it at once), and goes on once the way has been
        seen clear."""
        if not scanned:
            return False
        nav = self.config.nav
        half_along, half_across = self._footprint(lp.heading_rad, self._line.theta0)
        blocked = False
        pts = self._leg_frame_points(lp)
        if pts is not None:
            s_hits, e_hits = pts
            ds = s_hits - lp.distance_m
            behind_m = half_along + nav.clearance_m
            ahead_m = half_along + max(nav.clearance_m, nav.protection_m)
            reach_e = half_across + nav.clearance_m
            blocked = bool(
                ((ds >= -behind_m) & (ds <= ahead_m) & (np.abs(e_hits) <= reach_e)).any()
            )
        if not bp.end_blocked and not blocked:
            return True
        if not bp.end_blocked:
            bp.end_blocked = True
            run.clear_since = None
            events.append(Event(tau, "bypass_held", {"stage": "back", "distance_m": 0.0}))
            return False
        if self._seen_clear(run, tau, 0.0 if blocked else None):
            bp.end_blocked = False
            events.append(Event(tau, "bypass_resumed", {"stage": "back"}))
            return True
        return False

    def _seen_clear(self, run: _Run, tau: float, hit: float | None) -> bool:
        """Whether the way has been seen clear for `nav.clear_s` (a person may fall between
        two beams for one scan: one clear scan is not enough to go on)."""
        if hit is not None:
            run.clear_since = None
            return False
        if run.clear_since is None:
            run.clear_since = tau
        if tau - run.clear_since >= self.config.nav.clear_s - 1e-9:
            run.clear_since = None
            return True
        return False

    def _hold_for_blocker(self, line: _Line, bp: _Bypass, tau: float, events: list[Event]) -> bool:
        """Someone stepped into the bypass line the robot is on: stop short of them, and go
        on along the same line once the lasers see it clear. True while held."""
        nav = self.config.nav
        s_now, v_now, _ = line.profile.at(tau)
        hit = self._line_ahead(line, s_now)
        run = self._run
        assert run is not None
        if hit is not None and not bp.held:
            half_along, _ = self._footprint(math.atan2(line.uy, line.ux), line.theta0)
            # stop now at the recommended deceleration, harder if that would come too close
            rec = self.config.rec
            soon = s_now + v_now * v_now / (2 * rec.d_mps2)
            s_stop = max(min(hit - nav.protection_m - half_along, soon), s_now)
            line.profile = profiles.stop_at(s_now, v_now, s_stop, rec, tau, nav.brake_mps2)
            bp.held = True
            events.append(
                Event(tau, "bypass_held", {"stage": bp.stage, "distance_m": round(hit - s_now, 3)})
            )
        elif bp.held and self._seen_clear(run, tau, hit) and tau >= line.profile.t_end:
            line.profile = profiles.min_time(s_now, 0.0, line.length, self.config.rec, tau)
            bp.held = False
            events.append(Event(tau, "bypass_resumed", {"stage": bp.stage}))
        return bp.held

    def _line_ahead(self, line: _Line, s_robot: float) -> float | None:
        """Position along `line` [m] of the nearest unexpected hit in the corridor the robot
        will still sweep on it."""
        pts = self._hits_in_frame(line.ox, line.oy, line.ux, line.uy)
        if pts is None:
            return None
        along, across = pts
        nav = self.config.nav
        half_along, half_across = self._footprint(math.atan2(line.uy, line.ux), line.theta0)
        front = s_robot + half_along
        sel = (
            (along > front - 0.05)
            & (along < min(front + nav.detect_m, line.length + half_along))
            & (np.abs(across) < half_across + nav.corridor_margin_m)
        )
        return float(along[sel].min()) if sel.any() else None

    def _obstacle_cleared(self, run: _Run, tau: float, s: float, events: list[Event]) -> None:
        obs = run.current
        if obs is None:
            return
        obs.delay_s = round(max(0.0, tau - obs.ref_profile.time_at(s)), 3)
        if obs.action is None:
            obs.action = "wait"
        events.append(
            Event(tau, "obstacle_cleared", {"action": obs.action, "delay_s": obs.delay_s})
        )
        run.current = None

    def _update_margin(self, run: _Run, tau: float) -> None:
        plan = run.plan
        i = run.leg_i
        mode = run.mode
        if mode in ("following", "recovering"):
            assert run.leg_profile is not None
            s, v, _ = run.leg_profile.at(tau)
            run.margin_s = plan.margin(tau, i, s, v)
        elif mode == "stopping":
            assert run.leg_profile is not None
            t_stop = max(run.leg_profile.t_end, tau)
            run.margin_s = plan.margin(t_stop, i, run.leg_profile.s_end, 0.0)
        elif mode == "waiting":
            run.margin_s = plan.margin(tau, i, run.s_hold, 0.0)
        elif mode == "bypassing" and run.bypass is not None:
            bp = run.bypass
            rest = max(self._line.profile.t_end - tau, 0.0)
            rec = self.config.rec
            if bp.stage == "aside":
                rest += profiles.t_min(max(bp.s_pass - bp.s_start, 0.3), rec)
            if bp.stage in ("aside", "forward"):
                rest += profiles.t_min(abs(bp.e_target), rec)
            run.margin_s = plan.margin(tau + rest, i, bp.s_pass, 0.0)
        # A recovery that ends exactly on time has no margin left in its last deceleration
        # at d_max: zero, which rounding error must not turn into "late".
        run.margin_s = round(run.margin_s, MARGIN_DECIMALS) + 0.0


_UNSAVED = frozenset(
    {"fab_map", "_map_rects", "_rig", "_scene", "_scene_key", "_near_map", "_cull_xy"}
)
