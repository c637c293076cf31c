"""One simulated robot, stepped one control period at a time: sensors → estimator →
navigator → control → plant.

Each step: the sensors measure the true state (y = C X + w), the Kalman filter updates
the estimate, the corner lasers scan (at their own rate), the navigator decides what to
do (follow the plan, stop for an obstacle, bypass it, wait, recover the delay) and sets
the reference line, the feedback-linearising controller turns the reference into wheel
torques from the *estimate*, and the plant is integrated over the period. Nothing here
reads a clock: time advances by `config.dt_s` per step.
"""

from __future__ import annotations

import math
import pickle
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from sim import model
from sim.control import Controller, Line, Reference
from sim.estimator import Estimator
from sim.events import NavEvent
from sim.fabmap import FabMap
from sim.mission import MissionRun
from sim.navigator import Navigator, NavInput
from sim.params import SimConfig
from sim.placement import disturbance_obstacle
from sim.planning import MissionPlan, PlanError, check_on_map, on_schedule, plan_mission
from sim.sensors import Sensors
from sim.shared import RobotState, eta_of, route_left
from sim.traffic import RouteLeg, Yield
from sim.types import START_TOL_M, MissionSpec, Mode, Obstacle, Pose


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

    events: list[NavEvent] = field(default_factory=list)
    spawned: list[Obstacle] = field(default_factory=list)


class RobotSim:
    """A robot on a fab map: plant, sensors, estimator, navigator and controller."""

    def __init__(
        self, pose: Pose, fab_map: FabMap, config: SimConfig | None = None, seed: int = 0
    ) -> None:
        self.config = config or SimConfig()
        self.config.validate()
        c = self.config
        self.fab_map = fab_map
        self._plant = model.Plant((pose.x, pose.y, pose.theta, 0.0, 0.0, 0.0), c.robot)
        self._sensors = Sensors(c, fab_map, seed)
        self._est = Estimator.start(
            (pose.x, pose.y, pose.theta),
            c.sensors.sigma_xy_m,
            c.sensors.sigma_theta_rad,
            c.controller.accel_process_sigma,
        )
        self._nav = Navigator(c, fab_map, Line.hold(pose.x, pose.y, pose.theta))
        self._controller = Controller.from_params(c.controller, c.robot)
        self._acc_cmd: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._t = 0.0
        self._k = 0  # steps taken
        self._scan_every = max(1, round(1.0 / (c.sensors.laser_hz * c.dt_s)))
        self._ref: Reference = self._nav.line.at(0.0)
        self._track_err = 0.0

    # ------------------------------------------------------------------ lifecycle

    def checkpoint(self) -> bytes:
        """The whole state, to resume exactly where it is (the map is not included)."""
        state = {k: v for k, v in self.__dict__.items() if k != "fab_map"}
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @classmethod
    def restore(cls, blob: bytes, fab_map: FabMap) -> RobotSim:
        robot = cls.__new__(cls)
        robot.__dict__.update(pickle.loads(blob))
        robot.fab_map = fab_map
        robot._sensors.attach(fab_map)
        robot._nav.attach(fab_map)
        return robot

    # ------------------------------------------------------------------ queries

    def pose(self) -> Pose:
        """The estimated pose, as the robot knows it."""
        x = self._est.x
        return Pose(x[0], x[1], x[2])

    def reference_position(self) -> tuple[float, float]:
        """Where the reference wanted the robot at the last step [m]."""
        return self._ref.x, self._ref.y

    def tracking_error(self) -> float:
        """[m] distance of the true position from the reference at the last step."""
        return self._track_err

    def true_state(self) -> model.State:
        """The plant's true state X (for evaluation; the robot itself never sees it)."""
        return self._plant.state

    @property
    def mission_active(self) -> bool:
        run = self._nav.run
        return run is not None and run.running

    @property
    def moving(self) -> bool:
        """Whether stepping it changes anything: it runs a mission, or it drives without one
        to a refuge the traffic rules sent it to (until its line's profile ends)."""
        if self.mission_active:
            return True
        run = self._nav.run
        tau = self._t - run.t0 if run is not None else self._t
        return tau < self._nav.line.profile.t_end

    @property
    def mission_id(self) -> str | None:
        run = self._nav.run
        return run.id if run is not None else None

    @property
    def plan(self) -> MissionPlan | None:
        run = self._nav.run
        return run.plan if run is not None else None

    def mission_time(self) -> float | None:
        run = self._nav.run
        return self._t - run.t0 if run is not None else None

    def telemetry(self) -> Telemetry:
        x = self._est.x
        run = self._nav.run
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
            v_ref_mps=abs(self._ref.speed_mps),
            mode=self._nav.state.value if run else "idle",
            leg=(run.leg_i + 1) if run and run.leg_i < len(run.plan.legs) else None,
            margin_s=run.margin_s if run else None,
            lateness_s=run.lateness_s() if run else None,
        )

    def predicted_profile(self, tau: float) -> tuple[list[float], list[float]]:
        """The reference speed from mission time `tau` to the end if nothing else happens:
        breakpoints of a piecewise-linear v(t)."""
        run = self._nav.run
        assert run is not None
        return run.predicted_profile(tau)

    def obstacle_summary(self) -> list[dict[str, Any]]:
        run = self._nav.run
        return run.obstacle_summary() if run is not None else []

    def delays(self) -> list[dict[str, Any]]:
        """The delays of the current (or last) mission so far, each with its cause."""
        run = self._nav.run
        return run.delays() if run is not None else []

    @property
    def waiting_for(self) -> str | None:
        """The robot this one's lasers stopped it for, while it waits for that robot."""
        return self._nav.waiting_for if self.mission_active else None

    def shared_state(
        self, robot_id: str, world_t_s: float, eta: tuple[tuple[float, float], ...] | None = None
    ) -> RobotState:
        """What the shared world keeps of this robot at world time `world_t_s` (true pose,
        route left); `eta`: its predictions if the caller has them (else computed, which
        costs a re-plan)."""
        x = self.true_state()
        tel = self.telemetry()
        plan = self.plan
        route: tuple[RouteLeg, ...] = ()
        s_m = 0.0
        if self.mission_active and plan is not None and tel.leg is not None:
            route, s_m = route_left(plan, tel.leg - 1, x[0], x[1])
            if eta is None and tel.t_s is not None:
                eta = eta_of(*self.predicted_profile(tel.t_s), tel.t_s)
        if eta is None or not route:
            eta = ()
        return RobotState(
            robot_id,
            x[0],
            x[1],
            x[2],
            math.hypot(x[3], x[4]),
            world_t_s,
            tel.margin_s if self.mission_active else None,
            route,
            s_m,
            tel.mode == "yielding",
            self.waiting_for,
            eta,
        )

    def set_traffic(self, order: Yield | None, standing: frozenset[str] = frozenset()) -> None:
        """The traffic rules' word for this robot (`sim.traffic`): where to wait for whom,
        and which robots it may treat as standing obstacles. Without a mission, an order
        with a refuge moves it there, out of the way of a robot that has one."""
        self._nav.yielder.set_traffic(order, standing)
        if order is None or order.refuge is None or self.mission_active:
            return
        line = self._nav.line
        run = self._nav.run
        tau = self._t - run.t0 if run is not None else self._t
        end = line.at(line.profile.t_end)
        if math.hypot(end.x - order.refuge[0], end.y - order.refuge[1]) < 0.05:
            return  # on its way there already
        if tau < line.profile.t_end:
            return  # still moving: the next order finds it at rest
        x = self._plant.state
        if math.hypot(order.hold.x - x[0], order.hold.y - x[1]) > 1.0:
            return  # decided for where it stood before (it was put elsewhere since)
        self._nav.line = Line.between(
            (float(x[0]), float(x[1])), order.refuge, float(x[2]), self.config.rec, tau
        )

    def leg_results(self) -> list[dict[str, Any]]:
        run = self._nav.run
        return [dict(r) for r in run.leg_results] if run is not None else []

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
        if math.hypot(spec.start.x - here.x, spec.start.y - here.y) > START_TOL_M:
            raise ValueError(
                f"the mission starts at ({spec.start.x:g}, {spec.start.y:g}) but the robot is "
                f"at ({here.x:.2f}, {here.y:.2f})"
            )
        self._nav.start(MissionRun.start(mission_id, spec, plan, self._t, self.config.max))
        return plan

    def cancel(self) -> None:
        """Brake to rest where it is; the mission ends as cancelled."""
        run = self._nav.run
        if run is None or not run.running:
            return
        self._nav.cancel(self._t - run.t0)

    # ------------------------------------------------------------------ the step

    def step(self, obstacles: Sequence[Obstacle] = (), world_t_s: float = 0.0) -> StepOutput:
        """Advance one control period. `obstacles`: the shared world's dynamic obstacles."""
        c = self.config
        dt = c.dt_s
        events: list[NavEvent] = []
        spawned: list[Obstacle] = []
        run = self._nav.run
        tau = self._t - run.t0 if run else self._t
        running = run is not None and run.running

        if run is not None and running and run.pending:
            spawned = self._spawn_due(run, tau, world_t_s)

        # measure and estimate
        y = self._sensors.measure(self._plant.state)
        if self._k > 0:
            self._est.step(self._acc_cmd, y, dt)

        if run is not None and running:
            events = self._navigate(run, tau, obstacles, spawned, world_t_s)

        # control: feedback linearisation on the estimate, eq. (6); then the plant
        ref = self._nav.line.at(tau)
        cmd = self._controller.update(ref, self._est.x)
        x = self._plant.state
        self._track_err = math.hypot(x[0] - ref.x, x[1] - ref.y)
        self._plant.step(cmd.torques, dt)
        self._acc_cmd = cmd.accel
        self._ref = ref
        self._t += dt
        self._k += 1
        return StepOutput(events, spawned)

    # The two parts of a period around the measurement, estimate, control and plant: `step`
    # runs them between its own, `sim.batch` between its array kernels; both only while
    # `run` runs (the first only while it has disturbances pending).

    def _spawn_due(self, run: MissionRun, tau: float, world_t_s: float) -> list[Obstacle]:
        """The mission's disturbances due at mission time `tau` [s], placed."""
        spawned: list[Obstacle] = []
        x_est = self._est.x
        x = self._plant.state
        robot = self.config.robot
        for i, d in run.due_disturbances(tau, run.route_m(x_est[0], x_est[1])):
            spawned.append(
                disturbance_obstacle(robot, x, run.plan.legs, run.leg_i, run.id, i, d, world_t_s)
            )
        return spawned

    def _navigate(
        self,
        run: MissionRun,
        tau: float,
        obstacles: Sequence[Obstacle],
        spawned: list[Obstacle],
        world_t_s: float,
    ) -> list[NavEvent]:
        """The lasers, at their own rate, and the navigator, on the estimate of this period."""
        hits = None
        if self._k % self._scan_every == 0:
            hits = self._sensors.scan(
                self._plant.state, self._est.x, [*obstacles, *spawned], run.id, world_t_s
            )
        return self._nav.step(NavInput(tau, self._est.x, hits, world_t_s))
