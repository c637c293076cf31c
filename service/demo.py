"""`ontime serve --demo`: three robots run the paper's scenarios 2, 3 and 4, over and over.

Between runs each robot is put back at the scenario's start pose: a reset, not a drive
back. The demo is about the scenarios (re-planning, a negative margin and its alert); a
return trip would only add minutes of uneventful driving between them.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging

from service.errors import Conflict, Invalid, ServiceError
from service.fleet.core import Fleet
from service.hub import Filter
from service.messages import MissionMsg, StreamMessage
from service.schemas import ENDED_STATUSES, MissionCreate
from service.store.records import disturbance_json
from sim.types import MissionSpec

log = logging.getLogger(__name__)

SCENARIOS = (2, 3, 4)
PAUSE_S = 3.0  # [s] wall, at rest between two runs
STAGGER_S = 4.0  # [s] wall between the robots' first starts, so they do not overlap


def robot_id(scenario: int) -> str:
    return f"scenario-{scenario}"


def mission_body(rid: str, spec: MissionSpec) -> MissionCreate:
    return MissionCreate.model_validate(
        {
            "robot_id": rid,
            "policy": spec.policy,
            "waypoints": [dataclasses.asdict(w) for w in spec.waypoints],
            "disturbances": [disturbance_json(d) for d in spec.disturbances],
        }
    )


def _ended_on(robots: set[str]) -> Filter:
    def accept(msg: StreamMessage) -> bool:
        return (
            isinstance(msg, MissionMsg)
            and msg.mission.robot_id in robots
            and msg.mission.status in ENDED_STATUSES
        )

    return accept


async def run_demo(fleet: Fleet) -> None:
    from sim.scenarios import paper_mission

    specs = {robot_id(n): paper_mission(n) for n in SCENARIOS}
    # Subscribed before the first run: no end is missed. A robot whose mission ended runs
    # its scenario again after a pause.
    ended = fleet.hub.subscribe("telemetry", _ended_on(set(specs)))
    pending: set[asyncio.Task[None]] = set()
    try:
        for i, (rid, spec) in enumerate(specs.items()):
            if i:  # the robot before has left the start pose by now: the next one fits there
                await asyncio.sleep(STAGGER_S)
            if rid not in fleet.robots:
                with contextlib.suppress(Conflict):
                    await fleet.add_robot(rid, spec.start)
            await _run_once(fleet, rid, spec)
        while True:
            for text in await ended.next_batch():
                if ended.closed:
                    return
                rid = str(json.loads(text)["mission"]["robot_id"])
                task = asyncio.create_task(_again(fleet, rid, specs[rid]))
                pending.add(task)
                task.add_done_callback(pending.discard)
            if ended.closed:
                return
    finally:
        fleet.hub.unsubscribe("telemetry", ended)
        for task in pending:
            task.cancel()


async def _again(fleet: Fleet, rid: str, spec: MissionSpec) -> None:
    await asyncio.sleep(PAUSE_S)
    r = fleet.robots.get(rid)
    if r is not None and r.mission_id is None and not r.queue:
        await _run_once(fleet, rid, spec)


async def _run_once(fleet: Fleet, rid: str, spec: MissionSpec) -> None:
    try:
        fleet.reset_robot(rid, spec.start)
        await fleet.create_mission(mission_body(rid, spec), "", None)
    except (ServiceError, Invalid) as exc:
        log.warning("The demo could not start a run on %s: %s", rid, exc)
