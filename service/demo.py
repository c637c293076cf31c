"""`ontime serve --demo`: three robots run the paper's scenarios 2, 3 and 4, over and over.

Between runs each robot is put back at the scenario's start pose: a reset, not a drive
back. The demo is about the scenarios (re-planning, a negative margin and its alert); a
return trip would only add minutes of uneventful driving between them.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging

from service.errors import Conflict, Invalid, ServiceError
from service.fleet import Fleet
from service.schemas import MissionCreate

log = logging.getLogger(__name__)

SCENARIOS = (2, 3, 4)
PAUSE_S = 3.0  # [s] wall, at rest between two runs
STAGGER_S = 4.0  # [s] wall between the robots' first starts, so they do not overlap


def robot_id(scenario: int) -> str:
    return f"scenario-{scenario}"


def mission_body(rid: str, spec: object) -> MissionCreate:
    return MissionCreate.model_validate(
        {
            "robot_id": rid,
            "policy": spec.policy,  # type: ignore[attr-defined]
            "waypoints": [dataclasses.asdict(w) for w in spec.waypoints],  # type: ignore[attr-defined]
            "disturbances": [
                {k: v for k, v in dataclasses.asdict(d).items() if v is not None}
                for d in spec.disturbances  # type: ignore[attr-defined]
            ],
        }
    )


async def run_demo(fleet: Fleet) -> None:
    from sim.scenarios import paper_mission

    specs = {n: paper_mission(n) for n in SCENARIOS}
    for i, n in enumerate(SCENARIOS):
        rid = robot_id(n)
        s = specs[n].start
        if i:  # the robot before has left the start pose by now: the next one fits there
            await asyncio.sleep(STAGGER_S)
        if rid not in fleet.robots:
            with contextlib.suppress(Conflict):
                await fleet.add_robot(rid, (s.x, s.y, s.theta))
        await _run_once(fleet, rid, specs[n])
    idle_since: dict[str, float] = {}
    loop = asyncio.get_running_loop()
    while True:
        await asyncio.sleep(0.5)
        for n in SCENARIOS:
            rid = robot_id(n)
            r = fleet.robots.get(rid)
            if r is None or r.mission_id is not None or r.queue:
                idle_since.pop(rid, None)
                continue
            since = idle_since.setdefault(rid, loop.time())
            if loop.time() - since >= PAUSE_S:
                idle_since.pop(rid, None)
                await _run_once(fleet, rid, specs[n])


async def _run_once(fleet: Fleet, rid: str, spec: object) -> None:
    s = spec.start  # type: ignore[attr-defined]
    try:
        fleet.reset_robot(rid, (s.x, s.y, s.theta))
        await fleet.create_mission(mission_body(rid, spec), "", None)
    except (ServiceError, Invalid) as exc:
        log.warning("The demo could not start a run on %s: %s", rid, exc)
