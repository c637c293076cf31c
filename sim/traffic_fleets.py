"""Large fleets as the traffic rules see them (`sim.traffic.Agent`), laid out on a map and
moved along their routes: crossing flows and parallel lanes, seeded, for the rules'
benchmarks and equivalence tests at hundreds of robots."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from sim.fabmap import FabMap
from sim.traffic import Agent, RouteLeg

LEG_M = 40.0  # [m] each robot drives this far out, then back
REACH_M = 0.54  # [m] a route keeps the chassis this far clear of the fixtures


@dataclass(frozen=True, slots=True)
class Mover:
    """One robot of a layout: its route (out and back) and how it drives it."""

    id: str
    route: tuple[RouteLeg, ...]
    speed_mps: float  # [m/s] while it drives
    start_s: float  # [s] world time it starts to drive
    margin_s: float  # [s] its mission's margin


def _pick(
    fab_map: FabMap,
    n: int,
    candidates: list[tuple[float, float, float, float]],
    rng: random.Random,
    spacing_m: float,
) -> list[tuple[float, float, float, float]]:
    """`n` of `candidates` (start and far end of the out leg), drawn in a seeded order,
    whose start is free, whose leg is clear of the fixtures and whose start keeps
    `spacing_m` from every start drawn before."""
    rng.shuffle(candidates)
    cell = spacing_m
    taken: dict[tuple[int, int], list[tuple[float, float]]] = {}
    out = []
    for x, y, ex, ey in candidates:
        cx, cy = math.floor(x / cell), math.floor(y / cell)
        near = (
            p for dx in (-1, 0, 1) for dy in (-1, 0, 1) for p in taken.get((cx + dx, cy + dy), ())
        )
        if any(math.hypot(x - px, y - py) < spacing_m for px, py in near):
            continue
        if not fab_map.is_free(x, y, 0.9) or not fab_map.segment_is_free((x, y), (ex, ey), REACH_M):
            continue
        taken.setdefault((cx, cy), []).append((x, y))
        out.append((x, y, ex, ey))
        if len(out) == n:
            return out
    raise ValueError(f"the map {fab_map.name!r} holds only {len(out)} of the {n} robots asked for")


def _movers(picked: list[tuple[float, float, float, float]], rng: random.Random) -> list[Mover]:
    out = []
    for i, (x, y, ex, ey) in enumerate(picked):
        route = (RouteLeg(1, x, y, ex, ey), RouteLeg(2, ex, ey, x, y))
        out.append(
            Mover(
                f"r{i:04d}",
                route,
                rng.uniform(0.6, 1.3),
                rng.choice((0.0, 0.0, 0.0, rng.uniform(0.0, 6.0))),
                rng.uniform(-5.0, 40.0),
            )
        )
    return out


def crossing_flows(fab_map: FabMap, n: int, seed: int = 0, leg_m: float = LEG_M) -> list[Mover]:
    """`n` robots in two flows that cross everywhere: on east-west lanes 3 m apart, robots
    3 m apart driving east or west, and on north-south lanes half way between them, robots
    driving north or south between those, each `leg_m` [m] out and back (the way the map
    leaves free), no two starts closer than 2 m."""
    xmin, ymin, xmax, ymax = fab_map.bounds
    cand = []
    for j in range(int((ymax - ymin) / 3.0)):  # east-west lanes
        y = ymin + 1.5 + 3.0 * j
        for i in range(int((xmax - xmin) / 3.0)):
            x = xmin + 1.5 + 3.0 * i
            cand += [(x, y, x + leg_m, y), (x, y, x - leg_m, y)]
    for j in range(1, int((xmax - xmin) / 3.0)):  # north-south lanes
        x = xmin + 3.0 * j
        for i in range(1, int((ymax - ymin) / 3.0)):
            y = ymin + 3.0 * i
            cand += [(x, y, x, y + leg_m), (x, y, x, y - leg_m)]
    rng = random.Random(seed)
    return _movers(_pick(fab_map, n, cand, rng, 2.0), rng)


def parallel_lanes(fab_map: FabMap, n: int, seed: int = 0) -> list[Mover]:
    """`n` robots in lanes 1.2 m apart, side by side, all driving east (or west where the
    map ends) `LEG_M` out and back, 3 m apart along a lane: platoons beside platoons."""
    xmin, ymin, xmax, ymax = fab_map.bounds
    cand = []
    for yi in range(int((ymax - ymin - 2.0) / 1.2)):
        y = ymin + 1.0 + 1.2 * yi
        for xi in range(int((xmax - xmin) / 3.0)):
            x = xmin + 1.5 + 3.0 * xi
            ex = x + LEG_M if x + LEG_M < xmax - 1 else x - LEG_M
            cand.append((x, y, ex, y))
    rng = random.Random(seed)
    return _movers(_pick(fab_map, n, cand, rng, 1.15), rng)


def agents_at(movers: list[Mover], t_s: float) -> list[Agent]:
    """Every robot at world time `t_s`: driven along its route at its speed from its start
    time (still before it), out and back, then standing at its start."""
    out = []
    for m in movers:
        driven = max(t_s - m.start_s, 0.0) * m.speed_mps
        total = sum(leg.length_m for leg in m.route)
        if driven >= total:
            leg = m.route[-1]
            out.append(Agent(m.id, leg.x1, leg.y1, still_since_s=m.start_s + total / m.speed_mps))
            continue
        route = m.route
        while driven > route[0].length_m:
            driven -= route[0].length_m
            route = route[1:]
        leg = route[0]
        f = driven / leg.length_m
        moving = t_s > m.start_s
        out.append(
            Agent(
                m.id,
                leg.x0 + f * (leg.x1 - leg.x0),
                leg.y0 + f * (leg.y1 - leg.y0),
                route,
                driven,
                m.margin_s,
                m.speed_mps if moving else 0.0,
                None if moving else 0.0,
            )
        )
    return out
