"""The traffic decision alone at fleet scale: `Traffic.update` for 100, 300 and 1000 robots
in crossing flows and in parallel lanes on the paper map (`sim.traffic_fleets`), decided
every 0.1 s of world time as the service decides it for a fleet that keeps up."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

SIZES = (100, 300, 1000)
DECISIONS = 20
START_S = 3.0  # [s] of world time: the first decision, every robot under way by then
TICK_S = 0.1  # [s] of world time between decisions


def decision_times(
    layout: str, n: int, decisions: int = DECISIONS, cull: bool = True, seed: int = 1
) -> dict[str, float]:
    """[s] wall time of the first decision (every route new) and p50 / p99 / max of the
    `decisions` after it, `TICK_S` of world time apart, for `n` robots of `layout`
    ("crossing" or "lanes"); and the p50 of their CPU time (the process's: what other
    work on the machine does not change)."""
    from sim.fabmap import load_map
    from sim.traffic import Traffic
    from sim.traffic_fleets import agents_at, crossing_flows, parallel_lanes

    fab_map = load_map("paper")
    movers = (crossing_flows if layout == "crossing" else parallel_lanes)(fab_map, n, seed)
    traffic = Traffic(fab_map, cull=cull)
    agents = agents_at(movers, START_S)
    began = time.perf_counter()
    traffic.update(agents, START_S)
    first = time.perf_counter() - began
    took, cpu = [], []
    for k in range(1, decisions + 1):
        t = START_S + TICK_S * k
        agents = agents_at(movers, t)
        began, began_cpu = time.perf_counter(), time.process_time()
        traffic.update(agents, t)
        took.append(time.perf_counter() - began)
        cpu.append(time.process_time() - began_cpu)
    return {
        "first_s": first,
        "p50_s": float(np.percentile(took, 50)),
        "p99_s": float(np.percentile(took, 99)),
        "max_s": max(took),
        "cpu_p50_s": float(np.percentile(cpu, 50)),
    }


def bench_traffic_scale(
    sizes: tuple[int, ...] = SIZES, decisions: int = DECISIONS
) -> dict[str, Any]:
    """`decision_times` for each layout and size, in ms."""
    out: dict[str, Any] = {}
    for layout in ("crossing", "lanes"):
        for n in sizes:
            got = decision_times(layout, n, decisions)
            for key, value in got.items():
                out[f"{layout}_{n}_{key.removesuffix('_s')}_ms"] = round(1e3 * value, 1)
    return out
