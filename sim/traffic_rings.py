"""Rings of waits: robots waiting for each other in a cycle, found and broken by sending one
of them to a refuge."""

from __future__ import annotations

import math
from collections.abc import Mapping

from sim.traffic_orders import ON_ITS_WAY_MPS, wait_here
from sim.traffic_paths import Decision
from sim.traffic_refuges import Refuges
from sim.traffic_spots import Held
from sim.traffic_types import Deadlock, Yield

RING_RETRY_S = 5.0  # [s] a ring not broken yet is looked at again this often


class Rings:
    """The rings found, and when each was last looked at (each is reported once)."""

    def __init__(self) -> None:
        self.rings: dict[tuple[str, ...], float] = {}  # rings found, and when last

    def find(
        self, out: dict[str, Yield], d: Decision, aside: Refuges, held: Held
    ) -> list[Deadlock]:
        """Robots waiting for each other in a ring (no rule lets that happen unless routes
        change under reservations made): the standing robot of the ring with the largest
        margin goes to a refuge. Each ring is reported once."""
        by_id, t_s = d.by_id, d.t_s
        # one making room (`clear`) goes aside for the other: it does not wait for it
        waits = {rid: y.for_robot for rid, y in out.items() if y.waits and y.kind != "clear"}
        for a in by_id.values():  # and those its lasers stopped for a robot, with no order
            if a.id in d.paths and a.id not in waits and a.waiting_for in by_id:
                waits[a.id] = str(a.waiting_for)
        ring = cycle(waits)
        found: list[Deadlock] = []
        if ring is None or any(by_id[r].speed_mps > ON_ITS_WAY_MPS for r in ring):
            return found  # a ring with a robot on its way is a queue that moves
        key = tuple(sorted(ring))
        if any(r in aside.refuges for r in ring):
            return found
        if t_s - self.rings.get(key, -math.inf) < RING_RETRY_S:
            return found
        self.rings[key] = t_s
        go = ""
        for rid in sorted(ring, key=lambda r: by_id[r].priority(), reverse=True):
            agent = by_id[rid]
            if rid in aside.refuges:
                go = rid
                break
            if agent.speed_mps > ON_ITS_WAY_MPS:
                continue
            spot = aside.refuge(agent, d, held)
            if spot is not None:
                aside.send(agent, spot)
                go = rid
                pa = d.paths.get(rid)
                y = out.get(rid)
                if pa is not None and (y is None or not y.waits):
                    # stopped by its lasers alone: an order to wait, which the refuge joins
                    other = waits[rid]
                    reason = f"{other} and it wait for each other: it makes room"
                    out[rid] = wait_here(pa, other, reason, t_s, aside.sizes.params.static_after_s)
                break
        found.append(Deadlock(tuple(ring), t_s, go))
        return found


def cycle(waits: Mapping[str, str]) -> list[str] | None:
    """A ring in the graph robot → the robot it waits for, or None."""
    for start in sorted(waits):
        seen: list[str] = []
        node: str | None = start
        while node is not None and node not in seen:
            seen.append(node)
            node = waits.get(node)
        if node is not None:
            return seen[seen.index(node) :]
    return None
