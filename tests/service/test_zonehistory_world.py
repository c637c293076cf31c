"""What the obstacle model learns from a world that hides obstacles as the real one does.

The missions here are not simulated in full: each is a straight route along one row of
zones, its obstacles a Poisson process along it at each zone's true rate (each steps in
`AHEAD_M` ahead of the robot when the robot comes to its place, as `at_m` disturbances
do), and its events built by the navigator's rules: the robot detects one, brakes
`TAIL_M` to a stop short of it, then bypasses it (in the zones with room) or waits; one
that steps in while the robot brakes stands with the first, and is passed with it by a
bypass, or seen by a wait only if it outstays the first; one past the last waypoint is
never met. The old counting (one obstacle per manoeuvre over every metre of route) is
shown beside the model's to be biased low."""

from __future__ import annotations

import numpy as np

from service.fleet.zonehistory import TAIL_M, ZoneHistory
from service.store.records import CompletedRoute, EventRecord
from service.workers.sim import REAL_SIM
from sim.forecast import BYPASS_M
from sim.params import NavParams
from sim.zones import ZoneGrid

FAB_MAP = REAL_SIM.load_map("paper")
GRID = ZoneGrid.of_map(FAB_MAP)
ROW_Y = 13.0  # [m] the routes run along row 2 (y 8 to 18 m)
V_MPS = 1.0  # [m/s] the robot's speed between obstacles
BRAKE_S = 2.0  # [s] from detection to rest
CLEAR_S = NavParams().clear_s


def _ev(t_s: float, kind: str, **data: object) -> EventRecord:
    return EventRecord("m", "r1", t_s, "2026-12-24T00:00:00.000Z", kind, dict(data))


def _mission(
    rng: np.random.Generator,
    rates: dict[str, float],
    scales: dict[str, float],
    counter: list[int],
) -> tuple[CompletedRoute, int]:
    """One mission of the world: its route and events, and how many obstacles stepped in
    on it (met or not)."""
    length = float(rng.uniform(30.0, 100.0))
    x0 = float(rng.uniform(-9.0, 159.0 - length))
    route = ((x0, ROW_Y), (x0 + length, ROW_Y))
    obstacles: list[tuple[float, float, str]] = []  # (at, blocking [s], id)
    for zone, metres in GRID.segment_lengths(x0, ROW_Y, x0 + length, ROW_Y):
        start = GRID.zone(zone).x0 - x0
        lo, hi = max(start, 0.0), min(start + GRID.size_m, length)
        for at in rng.uniform(lo, hi, int(rng.poisson(rates[zone] * metres))):
            counter[0] += 1
            obstacles.append(
                (float(at), float(rng.gamma(2.0, scales[zone] / 2.0)), f"o{counter[0]}")
            )
    obstacles.sort()
    events: list[EventRecord] = []
    t, s_robot, i = 0.0, 0.0, 0
    while i < len(obstacles):
        s, b, oid = obstacles[i]
        s = max(s, s_robot)  # one that stepped in during a bypass is met after it
        if s > length - TAIL_M:
            break  # it stands past the last waypoint
        t_det = t + (s - s_robot) / V_MPS
        x = x0 + s
        col = GRID.cell(x, ROW_Y)[0]
        events.append(
            _ev(t_det, "obstacle_detected", x=x, y=ROW_Y, cause=f"obstacle:{oid}", stop_in_m=TAIL_M)
        )
        held = s + TAIL_M
        behind = [o for o in obstacles[i + 1 :] if o[0] <= held]
        i += 1 + len(behind)
        if b < BRAKE_S:  # it left before the robot was at rest: it goes on at once
            events.append(
                _ev(t_det + b, "obstacle_cleared", action="wait", seen=[f"obstacle:{oid}"])
            )
            t, s_robot = t_det + b, s
            i -= len(behind)  # those are met one by one after it
            continue
        if col % 2:  # room beside it: a bypass passes all that stands there
            seen = [oid] + [o[2] for o in behind]
            events.append(_ev(t_det + BRAKE_S, "obstacle_action", action="bypass_left"))
            t_end = t_det + BRAKE_S + 13.1
            events.append(
                _ev(
                    t_end,
                    "obstacle_cleared",
                    action="bypass_left",
                    seen=[f"obstacle:{o}" for o in sorted(seen)],
                )
            )
            t, s_robot = t_end, held + BYPASS_M
            continue
        events.append(_ev(t_det + BRAKE_S, "obstacle_action", action="wait"))
        end = t_det + b
        seen = [oid]
        for at, bb, other in behind:  # seen if it outstays the one waited for
            t_in = t_det + (at - s) / V_MPS
            if t_in + bb > t_det + b:
                seen.append(other)
                end = max(end, t_in + bb)
        t_end = end + CLEAR_S
        events.append(
            _ev(
                t_end,
                "obstacle_cleared",
                action="wait",
                seen=[f"obstacle:{o}" for o in sorted(seen)],
            )
        )
        t, s_robot = t_end, held
    return CompletedRoute(route, tuple(events)), len(obstacles)


def test_the_model_learns_the_true_rates_where_one_per_manoeuvre_learned_too_few() -> None:
    rng = np.random.default_rng(5)
    row = [z for z in GRID.zones() if z.row == 2]
    rates = {z.id: float(r) for z, r in zip(row, rng.gamma(1.0, 0.1, len(row)), strict=True)}
    scales = {z.id: float(s) for z, s in zip(row, 6.0 + 24.0 * rng.random(len(row)), strict=True)}
    history = ZoneHistory(FAB_MAP)
    counter = [0]
    manoeuvres: dict[str, int] = {}
    route_m: dict[str, float] = {}
    for _ in range(600):
        route, _ = _mission(rng, rates, scales, counter)
        history.add(route)
        for zone, metres in GRID.lengths(route.points).items():
            route_m[zone] = route_m.get(zone, 0.0) + metres
        for e in route.events:
            if e.kind == "obstacle_detected":
                zone = GRID.zone_at(float(e.data["x"]), ROW_Y)  # type: ignore[arg-type]
                manoeuvres[zone] = manoeuvres.get(zone, 0) + 1
    history.relearn()
    enough = [z for z in rates if rates[z] * route_m.get(z, 0.0) >= 150]
    assert len(enough) >= 5
    new = np.array([history.model.of(z).rate_per_m / rates[z] for z in enough])
    old = np.array([manoeuvres.get(z, 0) / route_m[z] / rates[z] for z in enough])
    assert np.all(np.abs(new - 1) < 0.2), new
    busy = [k for k, z in enumerate(enough) if rates[z] > 0.15]
    assert busy and np.all(old[busy] < 0.8), old  # one per manoeuvre: too few where it is busy
    assert abs(float(np.median(new)) - 1) < abs(float(np.median(old)) - 1)
