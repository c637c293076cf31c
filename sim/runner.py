"""Run one mission offline, faster than real time, and keep what a report needs."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from sim.events import NavEvent
from sim.fabmap import FabMap
from sim.params import SimConfig
from sim.planning import MissionPlan
from sim.robot import RobotSim
from sim.types import MissionSpec, Obstacle


@dataclass(slots=True)
class RunResult:
    """A finished offline run. Timeline columns are sampled at `sample_hz` (true state)."""

    plan: MissionPlan
    status: str
    final_lateness_s: float
    legs: list[dict[str, Any]]
    obstacles: list[dict[str, Any]]
    timeline: dict[str, list[Any]]
    events: list[NavEvent]
    max_tracking_error_m: float
    peak_speed_mps: float
    path: dict[str, list[float]] = field(default_factory=dict)
    """Every control period: true x, y and reference x_ref, y_ref (for the path figures)."""


def simulate(
    spec: MissionSpec,
    fab_map: FabMap,
    config: SimConfig | None = None,
    seed: int = 0,
    sample_hz: float = 10.0,
    keep_path: bool = False,
    max_overrun_s: float = 1800.0,
    observe: Callable[[RobotSim, Sequence[Obstacle], float], None] | None = None,
) -> RunResult:
    """Run `spec` to its end on `fab_map` (its disturbances appear in the robot's world).

    `observe(robot, obstacles, t_s)`, when given, is called after every control period with
    the obstacles of the world during it (for checks that need every period)."""
    robot = RobotSim(spec.start, fab_map, config, seed)
    plan = robot.start_mission(spec, "offline")
    dt = robot.config.dt_s
    every = max(1, round(1.0 / (sample_hz * dt)))
    world: list[Obstacle] = []
    events: list[NavEvent] = []
    cols: dict[str, list[Any]] = {
        k: [] for k in ("t_s", "x", "y", "theta", "speed_mps", "v_ref_mps", "margin_s", "mode")
    }
    path: dict[str, list[float]] = {k: [] for k in ("t_s", "x", "y", "x_ref", "y_ref")}
    max_err = 0.0
    peak = 0.0
    limit_s = plan.deadline_s + max_overrun_s
    next_expiry = math.inf
    k = 0
    while robot.mission_active:
        t = k * dt
        if t > limit_s:
            raise RuntimeError(f"mission did not finish within {limit_s:.0f} s of sim time")
        if world and t >= next_expiry:
            world = [o for o in world if o.alive(t)]
            next_expiry = _next_expiry(world)
        out = robot.step(world, t)
        if out.spawned:
            next_expiry = min(next_expiry, _next_expiry(out.spawned))
        world.extend(out.spawned)
        events.extend(out.events)
        if observe is not None:
            observe(robot, world, t)
        x = robot.true_state()
        max_err = max(max_err, robot.tracking_error())
        speed = math.hypot(x[3], x[4])
        peak = max(peak, speed)
        if k % every == 0:
            tel = robot.telemetry()
            cols["t_s"].append(round(t, 3))
            cols["x"].append(round(x[0], 4))
            cols["y"].append(round(x[1], 4))
            cols["theta"].append(round(x[2], 5))
            cols["speed_mps"].append(round(speed, 4))
            cols["v_ref_mps"].append(round(tel.v_ref_mps, 4))
            cols["margin_s"].append(None if tel.margin_s is None else round(tel.margin_s, 3))
            cols["mode"].append(tel.mode)
        if keep_path:
            xr, yr = robot.reference_position()
            path["t_s"].append(t)
            path["x"].append(x[0])
            path["y"].append(x[1])
            path["x_ref"].append(xr)
            path["y_ref"].append(yr)
        k += 1
    final = robot.telemetry()
    return RunResult(
        plan=plan,
        status="completed",
        final_lateness_s=final.lateness_s or 0.0,
        legs=robot.leg_results(),
        obstacles=robot.obstacle_summary(),
        timeline=cols,
        events=events,
        max_tracking_error_m=max_err,
        peak_speed_mps=peak,
        path=path,
    )


def _next_expiry(obstacles: list[Obstacle]) -> float:
    ends = [o.appeared_s + o.lifetime_s for o in obstacles if o.lifetime_s is not None]
    return min(ends, default=math.inf)
