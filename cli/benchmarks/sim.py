"""Benchmarks of sim/: real-time factor of one robot, re-plan latency, where a step's time goes."""

from __future__ import annotations

import statistics
import time
from typing import Any

from sim import model, profiles
from sim.estimator import Estimator
from sim.fabmap import load_map
from sim.lasers import LaserRig
from sim.params import RobotParams
from sim.profiles import MAX, REC
from sim.robot import RobotSim
from sim.scenarios import paper_mission
from sim.types import Obstacle, Pose


def _scenario_4() -> tuple[float, float, int]:
    """Run the paper's scenario 4 end to end; (wall s, CPU s, control steps)."""
    fab_map = load_map("paper")
    spec = paper_mission(4)
    robot = RobotSim(spec.start, fab_map, seed=0)
    robot.start_mission(spec, "bench")
    world: list[Obstacle] = []
    k = 0
    w0, c0 = time.perf_counter(), time.process_time()
    while robot.mission_active:
        t = k * 0.01
        out = robot.step(world, t)
        if out.spawned:
            world.extend(out.spawned)
        k += 1
    return time.perf_counter() - w0, time.process_time() - c0, k


def profile_step(top: int = 12) -> list[tuple[str, float]]:
    """Where a control period's time goes: cProfile of scenario 4, (function, share)."""
    import cProfile
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    _scenario_4()
    prof.disable()
    stats = pstats.Stats(prof)
    raw: dict[Any, Any] = stats.stats  # type: ignore[attr-defined]
    total = sum(v[2] for v in raw.values())
    rows = sorted(raw.items(), key=lambda kv: kv[1][2], reverse=True)[:top]
    return [(f"{fn[0].split('/')[-1]}:{fn[2]}", round(100 * v[2] / total, 1)) for fn, v in rows]


def _median_us(fn: Any, n: int) -> float:
    samples = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        fn()
        samples.append((time.perf_counter_ns() - t0) / 1000)
    return statistics.median(samples)


def bench_sim(repeats: int = 3) -> dict[str, Any]:
    runs = [_scenario_4() for _ in range(repeats)]
    wall, cpu, steps = min(runs)
    sim_s = steps * 0.01
    plan = profiles.rest_to_rest(70.71, 60.0, REC)
    replan = _median_us(lambda: profiles.catch_up(plan, 30.0, 0.0, 40.0, 70.71, MAX), 20000)
    deadline = _median_us(lambda: profiles.fit_duration(30.0, 0.0, 70.71, 40.0, MAX), 20000)
    # where a control period goes, component by component
    p = RobotParams()
    x: model.State = (0.0, 0.0, 0.0, 1.0, 0.5, 0.01)
    u = model.torques_for(0.1, 0.2, 0.0, 0.0, p)
    est = Estimator.start((0.0, 0.0, 0.0), 0.01, 0.003, 0.05)
    fab_map = load_map("paper")
    rig = LaserRig(beams_per_scanner=28)
    import numpy as np

    rng = np.random.default_rng(0)
    plant_us = _median_us(lambda: model.step(x, u, 0.01, p), 20000)
    est_us = _median_us(lambda: est.step((0.1, 0.0, 0.0), (0.0, 0.0, 0.0), 0.01), 20000)
    ctrl_us = _median_us(lambda: model.torques_for(0.1, 0.2, 0.0, 0.3, p), 20000)
    scan_us = _median_us(lambda: rig.scan(Pose(30.0, 30.0, 0.0), fab_map.rects, rng), 3000)
    return {
        "single_robot_rtf": round(sim_s / wall, 1),
        "single_robot_rtf_cpu": round(sim_s / cpu, 1),
        "scenario4_sim_s": round(sim_s, 2),
        "scenario4_wall_s": round(wall, 3),
        "step_us_mean": round(wall / steps * 1e6, 1),
        "replan_us_median": round(replan, 2),
        "deadline_fit_us_median": round(deadline, 2),
        "plant_step_us_median": round(plant_us, 2),
        "estimator_step_us_median": round(est_us, 2),
        "controller_torques_us_median": round(ctrl_us, 2),
        "laser_scan_us_median": round(scan_us, 1),
        "laser_scans_per_step": 0.1,
    }
