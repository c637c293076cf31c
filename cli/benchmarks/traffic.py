"""The cost of the shared world: a 20-robot fleet offline, and 100 robots with crossing
traffic in a real `ontime serve` at --speed 1."""

from __future__ import annotations

import itertools
import json
import tempfile
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx

from cli.benchmarks.service import _rss_mib, _serve, periods_on_time

OFFLINE_ROBOTS = 20
OFFLINE_SIM_S = 120.0  # [s] of world time
CROSS_ROBOTS = 100
CROSS_WINDOW_S = 30.0  # [s] wall, measured once every robot runs


def bench_offline(n: int = OFFLINE_ROBOTS, sim_s: float = OFFLINE_SIM_S) -> dict[str, Any]:
    """`n` robots with random feasible missions on the paper map (`random_fleet`, seed 7),
    `sim_s` of world time in one process: the real-time factor of the whole fleet."""
    from sim.fabmap import load_map
    from sim.fleetrun import random_fleet, simulate_fleet

    fab_map = load_map("paper")
    spec = random_fleet(fab_map, n, seed=7, missions_each=4)
    t0 = time.perf_counter()
    result = simulate_fleet(spec, fab_map, max_s=sim_s)
    wall = time.perf_counter() - t0
    yielded = sum("yielding" in o.timeline["mode"] for o in result.robots.values())
    return {
        "offline_robots": n,
        "offline_sim_s": round(result.t_end_s, 1),
        "offline_wall_s": round(wall, 2),
        "offline_real_time_factor": round(result.t_end_s / wall, 2),
        "offline_robots_that_yielded": yielded,
        "offline_min_clearance_m": round(result.min_clearance_m, 3),
        "offline_min_robot_gap_m": round(result.min_robot_gap_m, 3),
        "offline_collisions": len(result.collisions),
    }


def crossing_fleet(n: int) -> list[tuple[str, dict[str, float], list[dict[str, float]]]]:
    """`n` robots on the open map in two crossing flows: half in rows driving east, half in
    columns driving north through them, 3 m apart, 40 m each way, 60 s a leg."""
    out = []
    half = n // 2
    for i in range(n):
        k = i % half
        lane, place = divmod(k, 10)
        if i < half:  # rows, driving east and back
            x, y = -20.0 + 3.0 * place - 40.0, -12.0 + 3.0 * lane
            ends = [(x + 40.0, y), (x, y)]
        else:  # columns, driving north and back, through the rows
            x, y = -12.0 + 3.0 * lane, -20.0 + 3.0 * place - 40.0
            ends = [(x, y + 40.0), (x, y)]
        waypoints = [{"x": ex, "y": ey, "theta": 0.0, "duration_s": 60.0} for ex, ey in ends]
        out.append((f"c{i:03d}", {"x": x, "y": y, "theta": 0.0}, waypoints))
    return out


def bench_crossing(n: int = CROSS_ROBOTS, window_s: float = CROSS_WINDOW_S) -> dict[str, Any]:
    """Control periods on time with `n` robots in crossing traffic at --speed 1 (two
    workers, the traffic rules deciding every 0.1 s), and how many yields it took."""
    from websockets.sync.client import connect

    fleet = crossing_fleet(n)
    with (
        tempfile.TemporaryDirectory() as tmp,
        _serve(Path(tmp) / "t.db", "--speed", "1", "--map", "open") as (base, proc),
    ):
        http = httpx.Client(base_url=base, timeout=30)
        for rid, pose, _ in fleet:
            http.post("/robots", json={"id": rid, "pose": pose}).raise_for_status()
        for rid, _, waypoints in fleet:
            http.post(
                "/missions", json={"robot_id": rid, "waypoints": waypoints}
            ).raise_for_status()
        time.sleep(2.0)
        yielders: set[str] = set()
        most = 0
        stop = threading.Event()

        def listen() -> None:
            nonlocal most
            with connect(base.replace("http", "ws") + "/ws/telemetry") as ws:
                while not stop.is_set():
                    try:
                        raw = ws.recv(timeout=0.5)
                    except TimeoutError:
                        continue
                    for line in str(raw).split("\n"):
                        msg = json.loads(line)
                        if msg["type"] == "traffic":
                            yielders.update(y["robot_id"] for y in msg["yields"])
                            most = max(most, len(msg["yields"]))

        before = http.get("/healthz").json()["workers"]
        t = threading.Thread(target=listen, daemon=True)
        t.start()
        time.sleep(window_s)
        stop.set()
        t.join(5)
        after = http.get("/healthz").json()["workers"]
        rss = _rss_mib(proc.pid)
        http.close()
    steps, on_time = periods_on_time(before, after)
    return {
        "crossing_robots": n,
        "crossing_window_s": window_s,
        "crossing_control_periods": steps,
        "crossing_on_time_pct": on_time,
        "crossing_robots_that_yielded": len(yielders),
        "crossing_most_yields_at_once": most,
        "crossing_rss_mib": round(rss, 1),
    }


if TYPE_CHECKING:
    from sim.fleetrun import FleetSpec


def aisle_specs() -> dict[str, FleetSpec]:
    """The narrow aisle of the paper map (50, 50)-(90, 0): two robots swapping its ends
    ("swap"), and a platoon of three meeting two oncoming robots ("platoon")."""
    from sim.fleetrun import FleetMission, FleetRobot, FleetSpec
    from sim.types import Pose, Waypoint

    def mission(rid: str, pts: list[tuple[float, float]], ds: list[float]) -> FleetMission:
        wps = tuple(Waypoint(x, y, 0.0, d) for (x, y), d in zip(pts, ds, strict=True))
        return FleetMission(rid, wps)

    p, q = (50.0, 50.0), (90.0, 0.0)
    swap = FleetSpec(
        (FleetRobot("a", Pose(*p, 0.0)), FleetRobot("b", Pose(*q, 0.0))),
        (mission("a", [q], [60.0]), mission("b", [p], [60.0])),
    )
    starts = {"p1": p, "p2": (47.5, 53.1), "p3": (45.0, 56.25), "o1": (90.0, -8.0)}
    starts["o2"] = (97.0, -1.0)
    platoon = FleetSpec(
        tuple(FleetRobot(r, Pose(*xy, 0.0)) for r, xy in starts.items()),
        (
            *(mission(r, [q, (150.0, 1.0)], [60.0, 60.0]) for r in ("p1", "p2", "p3")),
            *(mission(r, [q, p], [10.0, 60.0]) for r in ("o1", "o2")),
        ),
    )
    return {"swap": swap, "platoon": platoon}


def aisle_cases(served: bool = True) -> dict[str, Any]:
    """`aisle_specs` offline and, with `served`, through `ontime serve` with two workers
    (`served_case`). Per case: every mission completed or not, the total lateness [s], the
    least gap between two chassis [m], the deadlocks left unbroken (offline)."""
    from sim.fabmap import load_map
    from sim.fleetrun import simulate_fleet

    fab_map = load_map("paper")
    out: dict[str, Any] = {}
    for name, spec in aisle_specs().items():
        r = simulate_fleet(spec, fab_map, max_s=900.0)
        ended = [m for o in r.robots.values() for m in o.missions]
        out[f"{name}_all_completed"] = all(m["status"] == "completed" for m in ended)
        out[f"{name}_total_lateness_s"] = round(
            sum(m.get("final_lateness_s", 0.0) for m in ended), 1
        )
        out[f"{name}_min_robot_gap_m"] = round(r.min_robot_gap_m, 3)
        out[f"{name}_unbroken_deadlocks"] = sum(not d["broken"] for d in r.deadlocks)
        if served:
            got = served_case(spec)
            out[f"{name}_served_all_completed"] = got["all_completed"]
            out[f"{name}_served_total_lateness_s"] = round(got["total_lateness_s"], 1)
            out[f"{name}_served_min_robot_gap_m"] = round(got["min_robot_gap_m"], 3)
    return out


SERVED_SPEED = 2.0  # world seconds per wall second for `served_case`
SERVED_WORLD_S = 900.0  # [s] of world time at most
SERVED_LEAD_S = 3.0  # [s] of wall time from the POSTs to the missions' common start


def served_case(spec: FleetSpec, speed: float = SERVED_SPEED) -> dict[str, Any]:
    """A fleet through a real `ontime serve --speed <speed> --workers 2`: its robots placed
    at their starts, then every robot's missions POSTed at once (one client each), the
    first of each with one common `start_at` SERVED_LEAD_S ahead, so that they all start
    at one control period as offline, however long the POSTs take on a loaded machine;
    then watched until all have ended or SERVED_WORLD_S of world time has passed. Each
    mission's status and lateness [s] (in the order of the spec), their total, and the
    least gap between two chassis (`/metrics`)."""
    from concurrent.futures import ThreadPoolExecutor

    from service.clock import iso_from_unix

    def body(m: Any, start_at: str | None) -> dict[str, Any]:
        wps = [{"x": w.x, "y": w.y, "theta": w.theta, "duration_s": w.duration_s}
               for w in m.waypoints]  # fmt: skip
        out: dict[str, Any] = {"robot_id": m.robot_id, "waypoints": wps}
        if start_at is not None:
            out["start_at"] = start_at
        return out

    with (
        tempfile.TemporaryDirectory() as tmp,
        _serve(Path(tmp) / "t.db", "--speed", str(speed), "--workers", "2") as (base, _),
        httpx.Client(base_url=base, timeout=30) as http,
    ):
        for robot in spec.robots:
            pose = {"x": robot.start.x, "y": robot.start.y, "theta": robot.start.theta}
            http.post("/robots", json={"id": robot.id, "pose": pose}).raise_for_status()
        robots = sorted({m.robot_id for m in spec.missions})
        start_at = iso_from_unix(time.time() + SERVED_LEAD_S)

        def post_all(rid: str) -> list[str]:
            with httpx.Client(base_url=base, timeout=30) as own:
                ids: list[str] = []
                for m in (m for m in spec.missions if m.robot_id == rid):
                    r = own.post("/missions", json=body(m, None if ids else start_at))
                    r.raise_for_status()
                    ids.append(r.json()["id"])
                return ids

        t0 = http.get("/healthz").json()["world_t_s"]
        with ThreadPoolExecutor(len(robots)) as pool:
            by_robot = dict(zip(robots, pool.map(post_all, robots), strict=True))
        ids = [by_robot[m.robot_id].pop(0) for m in spec.missions]
        while True:
            time.sleep(0.5)
            got = [http.get(f"/missions/{i}").json() for i in ids]
            ended = all(g["status"] in ("completed", "failed", "cancelled") for g in got)
            if ended or http.get("/healthz").json()["world_t_s"] - t0 > SERVED_WORLD_S:
                break
        metrics = http.get("/metrics").text
    gap = next(
        float(ln.split()[1])
        for ln in metrics.splitlines()
        if ln.startswith("ontime_robot_gap_least_meters ")
    )
    lateness = [g["lateness_s"] or 0.0 for g in got]
    return {
        "status": [g["status"] for g in got],
        "all_completed": all(g["status"] == "completed" for g in got),
        "lateness_s": lateness,
        "total_lateness_s": sum(lateness),
        "min_robot_gap_m": gap,
    }


# world seconds per wall second for the blocked aisle: two workers keep 30 robots on time
# at 2 on a 2-core machine (at 4, about half of the control periods are late)
AISLE_SPEED = 2.0
AISLE_WORLD_S = 1500.0  # [s] of world time at most


def aisle_fleet() -> list[tuple[str, list[tuple[float, float]]]]:
    """30 robots for the narrow aisle (50, 50)-(90, 0) of the paper map: 25 in two files in
    the corridor south-east of it, bound north through it, 5 north of it bound south-east.
    Per robot: its start, then its waypoints."""
    p, q = (50.0, 50.0), (90.0, 0.0)
    out = []
    for i in range(25):
        y = -2.5 if i % 2 == 0 else 0.5
        out.append(
            (f"se{i:02d}", [(96.0 + 3.0 * (i // 2), y), (93.0, y), q, p, (60 + 3.2 * i, 56.5)])
        )
    for i in range(5):
        out.append((f"nw{i}", [(44.0 + 3.0 * i, 58.0), p, q, (78.0 + 3.0 * i, -9.0)]))
    return out


def bench_blocked_aisle(speed: float = AISLE_SPEED) -> dict[str, Any]:
    """`aisle_fleet` through a real `ontime serve --speed <speed>` (two workers), an obstacle
    blocking the aisle for the first 60 s of world time: how long until every mission has
    completed (world time), how many did, their total lateness, the least gap between two
    chassis (`/metrics`), the robot_stuck alerts raised, the control periods on time and
    the traffic decision's mean wall time."""
    import math

    fleet = aisle_fleet()
    with (
        tempfile.TemporaryDirectory() as tmp,
        _serve(Path(tmp) / "t.db", "--speed", str(speed), "--workers", "2") as (base, _),
    ):
        http = httpx.Client(base_url=base, timeout=30)
        for rid, pts in fleet:
            pose = {"x": pts[0][0], "y": pts[0][1], "theta": 0.0}
            http.post("/robots", json={"id": rid, "pose": pose}).raise_for_status()
        yaw = math.atan2(-50.0, 40.0)
        http.post(
            "/obstacles",
            json={"x": 70.0, "y": 25.0, "yaw": yaw, "width_m": 1.2, "depth_m": 0.5,
                  "lifetime_s": 60.0},
        ).raise_for_status()  # fmt: skip
        health = http.get("/healthz").json()
        t0 = health["world_t_s"]
        for rid, pts in fleet:
            wps = [
                {
                    "x": b[0],
                    "y": b[1],
                    "theta": 0.0,
                    "duration_s": round(math.dist(a, b) / 0.8 + 4, 1),
                }
                for a, b in itertools.pairwise(pts)
            ]
            http.post("/missions", json={"robot_id": rid, "waypoints": wps}).raise_for_status()
        while True:
            time.sleep(1.0)
            now = http.get("/healthz").json()
            world = now["world_t_s"] - t0
            listed = http.get("/missions", params={"limit": 100}).json()["missions"]
            if all(m["status"] == "completed" for m in listed) or world > AISLE_WORLD_S:
                break
        metrics = http.get("/metrics").text
        stuck = http.get("/alerts", params={"type": "robot_stuck", "limit": 500}).json()
        http.close()

    def metric(name: str) -> float:
        return next(float(ln.split()[1]) for ln in metrics.splitlines() if ln.startswith(name))

    gap = metric("ontime_robot_gap_least_meters ")
    _, on_time = periods_on_time(health["workers"], now["workers"])
    decided = metric("ontime_traffic_decision_seconds_count ")
    done = [m for m in listed if m["status"] == "completed"]
    return {
        "aisle_robots": len(fleet),
        "aisle_completed": len(done),
        "aisle_world_s": round(world, 1),
        "aisle_total_lateness_s": round(sum(m["lateness_s"] or 0.0 for m in done), 1),
        "aisle_min_robot_gap_m": round(gap, 3),
        "aisle_robot_stuck_alerts": len(stuck["alerts"]),
        "aisle_periods_on_time_pct": on_time,
        "aisle_decision_mean_s": round(
            metric("ontime_traffic_decision_seconds_sum ") / max(decided, 1.0), 4
        ),
    }


DECISION_ROBOTS = 100
DECISIONS = 20


def bench_decision(n: int = DECISION_ROBOTS, decisions: int = DECISIONS) -> dict[str, Any]:
    """The traffic rules' decision alone (`Traffic.update`, as the API runs it every 0.5 s
    of world time) for `n` robots of `random_fleet` (seed 7) at their starts, each on its
    first mission, moving at 1 m/s along it: wall time of the first decision (every
    route new) and the mean of the `decisions` after it (0.5 s of driving apart)."""
    from sim.fabmap import load_map
    from sim.fleetrun import random_fleet
    from sim.traffic import Agent, RouteLeg, Traffic

    fab_map = load_map("paper")
    spec = random_fleet(fab_map, n, seed=7, missions_each=1)
    first = {m.robot_id: m for m in reversed(spec.missions)}
    traffic = Traffic(fab_map)

    def agents(t_s: float) -> list[Agent]:
        out = []
        for i, robot in enumerate(r for r in spec.robots if r.id in first):
            wps = first[robot.id].waypoints
            pts = [(robot.start.x, robot.start.y), *((w.x, w.y) for w in wps)]
            legs = tuple(RouteLeg(k + 1, *pts[k], *pts[k + 1]) for k in range(len(pts) - 1))
            leg = legs[0]
            along = min(t_s * 1.0, max(leg.length_m - 0.1, 0.0))
            f = along / leg.length_m
            x, y = leg.x0 + f * (leg.x1 - leg.x0), leg.y0 + f * (leg.y1 - leg.y0)
            out.append(Agent(robot.id, x, y, legs, along, 10.0 + i % 7, 1.0))
        return out

    began = time.perf_counter()
    traffic.update(agents(0.0), 0.0)
    cold = time.perf_counter() - began
    took = []
    for k in range(1, decisions + 1):
        a = agents(0.5 * k)
        began = time.perf_counter()
        traffic.update(a, 0.5 * k)
        took.append(time.perf_counter() - began)
    return {
        "decision_robots": n,
        "decision_first_s": round(cold, 3),
        "decision_mean_s": round(sum(took) / len(took), 4),
        "decision_max_s": round(max(took), 4),
    }


def bench_traffic() -> dict[str, Any]:
    out = aisle_cases()
    out.update(bench_decision())
    out.update(bench_blocked_aisle())
    out.update(bench_offline())
    out.update(bench_crossing())
    return out
