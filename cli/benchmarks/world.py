"""The shared world's cost per robot and control period, in process: who is in view (the
grid against the scan of every robot it replaced), the lasers' scene built from it and
the whole laser scan cast against that scene."""

from __future__ import annotations

import statistics
import time
from typing import Any

from cli.benchmarks.traffic import crossing_fleet

LASER_PERIODS = 10  # control periods per laser scan (10 Hz lasers, 100 Hz control)
SPREAD_ROBOTS = 50
SPREAD_GAP_M = 20.0  # [m] between neighbours: farther than the view radius
CROSS_ROBOTS = (100, 1000)
ROUNDS = {f"spread_{SPREAD_ROBOTS}": 200, "crossing_100": 60, "crossing_1000": 11}  # scans


def _layouts() -> dict[str, list[tuple[str, float, float, float, float]]]:
    """Per layout: (id, x [m], y [m], vx, vy [m/s]) of each robot on the open map."""
    spread = [
        (f"s{i:02d}", SPREAD_GAP_M * (i % 10) - 90.0, SPREAD_GAP_M * (i // 10) - 40.0, 1.0, 0.0)
        for i in range(SPREAD_ROBOTS)
    ]
    out = {f"spread_{SPREAD_ROBOTS}": spread}
    for n in CROSS_ROBOTS:
        cross = []
        for rid, pose, waypoints in crossing_fleet(n):
            east = waypoints[0]["y"] == pose["y"]
            cross.append((rid, pose["x"], pose["y"], 1.0 if east else 0.0, 0.0 if east else 1.0))
        out[f"crossing_{n}"] = cross
    return out


def _run(robots: list[tuple[str, float, float, float, float]], rounds: int) -> dict[str, float]:
    """Each round: every robot 0.1 s further, its state into the world, then for each
    robot the others in view (grid and scan) and the scene its lasers are cast against;
    then, with sensors of their own (their scenes built anew from the same footprints),
    each robot's whole laser scan (`Sensors.scan`: scene, ray cast, hits placed and
    checked against the map). Microseconds per robot and control period (of the median
    round), and the robots in view per scan."""
    from sim.fabmap import load_map
    from sim.params import SimConfig
    from sim.sensors import Sensors
    from sim.shared import RobotState, SharedWorld

    config = SimConfig()
    fab_map = load_map("open")
    world = SharedWorld(config.robot, config.sensors.laser_range_m + 2.0)  # as the workers
    sensors = [Sensors(config, fab_map, i) for i in range(len(robots))]
    scanning = [Sensors(config, fab_map, i) for i in range(len(robots))]
    pos = [[x, y] for _, x, y, _, _ in robots]
    keys = ("update", "grid", "scan", "scene", "laser_scan")
    rounds_s: dict[str, list[float]] = {key: [] for key in keys}  # [s] per round
    seen = 0
    dt = config.dt_s * LASER_PERIODS
    clock = time.perf_counter
    for k in range(rounds):
        t = k * dt
        spent = dict.fromkeys(keys, 0.0)
        began = clock()
        for i, (rid, _, _, vx, vy) in enumerate(robots):
            pos[i][0] += vx * dt
            pos[i][1] += vy * dt
            world.update(RobotState(rid, pos[i][0], pos[i][1], 0.0, 1.0, t))
        spent["update"] += clock() - began
        for i, (rid, *_) in enumerate(robots):
            a = clock()
            by_scan = world.view_by_scan(rid)
            b = clock()
            others = world.view(rid)
            c = clock()
            sensors[i].scene((pos[i][0], pos[i][1]), others, "bench", t)
            d = clock()
            if [o.id for o in others] != [o.id for o in by_scan]:
                raise AssertionError(f"the grid and the scan disagree on {rid}'s view")
            spent["scan"] += b - a
            spent["grid"] += c - b
            spent["scene"] += d - c
            seen += len(others)
            x = (pos[i][0], pos[i][1], 0.0, 1.0, 0.0, 0.0)
            e = clock()
            scanning[i].scan(x, x, others, "bench", t)
            spent["laser_scan"] += clock() - e
        for key in keys:
            rounds_s[key].append(spent[key])
    # the median round: a round that lost the core to another process says nothing
    per_period = len(robots) * LASER_PERIODS
    us = {key: round(statistics.median(v) / per_period * 1e6, 2) for key, v in rounds_s.items()}
    return {
        "in_view_mean": round(seen / (len(robots) * rounds), 1),
        "update_us": us["update"],
        "lookup_scan_us": us["scan"],
        "lookup_grid_us": us["grid"],
        "scene_us": us["scene"],
        "lookup_and_scene_us": round(us["update"] + us["grid"] + us["scene"], 2),
        "laser_scan_us": us["laser_scan"],
    }


def _relay(
    robots: list[tuple[str, float, float, float, float]], workers: int = 2
) -> dict[str, Any]:
    """The relay of one tick to `workers` workers (robots placed as the service places
    them, least loaded first): the states sent to each worker (mean) against all the
    others', its pickled size [KiB] and the wall time of `worlds_for` per worker [ms]."""
    import pickle

    from service.workers.backend import Placement, worlds_for
    from sim.shared import RobotState

    placement = Placement(workers)
    for rid, *_ in robots:
        placement.place(rid)
    states = tuple(RobotState(rid, x, y, 0.0, 1.0, 0.0) for rid, x, y, _, _ in robots)
    sent = []
    size = []
    began = time.perf_counter()
    worlds = worlds_for(placement, workers, states, {})
    took = time.perf_counter() - began
    for shared in worlds:
        sent.append(len(shared.states))
        size.append(len(pickle.dumps(shared)))  # what the pipe carries
    others = len(robots) - len(robots) / workers
    return {
        "relay_states_per_worker": round(sum(sent) / workers, 1),
        "relay_states_before": round(others, 1),
        "relay_kib_per_worker": round(sum(size) / workers / 1024, 1),
        "relay_worlds_for_ms": round(took / workers * 1e3, 2),
    }


def bench_world(rounds: dict[str, int] | None = None) -> dict[str, Any]:
    """Per layout (50 robots 20 m apart: none in view; 100 and 1000 in crossing flows, 3 m
    apart): µs per robot-period of the state's update, the lookup of the robots in view by
    the grid and by the scan of every robot, the scene build (map near plus the robots in
    view) and the whole laser scan; the grid's answers are checked against the scan's on
    the way. And what one tick's relay sends each of two workers."""
    out: dict[str, Any] = {}
    for name, robots in _layouts().items():
        n = (rounds or {}).get(name, ROUNDS[name])
        for key, value in (_run(robots, n) | _relay(robots)).items():
            out[f"{name}_{key}"] = value
    return out
