"""`ontime serve --demo`: three robots run the paper's scenarios 2, 3 and 4, over and over,
and a shuttle drives to and fro through the aisle of their second leg.

Between runs each scenario robot is put back at the scenario's start pose: a reset, not a
drive back. The demo is about the scenarios (re-planning, a negative margin and its alert)
and about sharing the floor: the shuttle meets them head-on in the narrow aisle between the
wet benches and the furnaces and crosses their route at its two corners, so that a robot
yields to another within the first minute, with the yield as its delay's cause.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging

from service.errors import Conflict, Invalid, ServiceError
from service.fleet.core import Fleet
from service.fleet.onmap import robot_in_the_way
from service.hub import Filter
from service.messages import MissionMsg, StreamMessage
from service.schemas import ENDED_STATUSES, MissionCreate
from service.store.records import disturbance_json
from sim.types import MissionSpec, Pose, Waypoint

log = logging.getLogger(__name__)

SCENARIOS = (2, 3, 4)
PAUSE_S = 3.0  # [s] wall, at rest between two runs
STAGGER_S = 30.0  # [s] world between the scenario robots' first starts: they follow apart
ADD_RETRY_S = 1.0  # [s] world: a robot's start still taken, it is placed again this often
ADD_TRIES = 600  # and this many times at most
SHUTTLE = "shuttle-1"
# The aisle of the paper route's second leg, from (50, 50) to (90, 0), and the shuttle's
# two stops beyond its ends, off the paper route: it goes round and back, forever.
SHUTTLE_TRIPS = (
    ((50.0, 50.0, 20.0), (90.0, 0.0, 75.0), (90.0, -8.0, 20.0)),
    ((90.0, 0.0, 20.0), (50.0, 50.0, 75.0), (50.0, 57.0, 20.0)),
)
SHUTTLE_START = Pose(50.0, 57.0, 0.0)


def robot_id(scenario: int) -> str:
    return f"scenario-{scenario}"


ROBOT_IDS: tuple[str, ...] = (*(robot_id(n) for n in SCENARIOS), SHUTTLE)
"""Every robot the demo runs."""


def shuttle_spec(trip: int, start: Pose) -> MissionSpec:
    """The shuttle's trip `trip` (0: south-east through the aisle, 1: back) from `start`."""
    legs = SHUTTLE_TRIPS[trip % 2]
    return MissionSpec(start, tuple(Waypoint(x, y, 0.0, d) for x, y, d in legs))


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
    # its scenario again after a pause; the shuttle drives back at once.
    ended = fleet.hub.subscribe("telemetry", _ended_on({*specs, SHUTTLE}))
    pending: set[asyncio.Task[None]] = set()
    trips = 0
    try:
        if SHUTTLE not in fleet.robots:
            with contextlib.suppress(Conflict):
                await fleet.add_robot(SHUTTLE, SHUTTLE_START)
        await _trip(fleet, trips)
        for i, (rid, spec) in enumerate(specs.items()):
            if i:  # the robot before has left the start pose by now: the next one fits there
                await asyncio.sleep(STAGGER_S / fleet.clock.speed)
            if rid not in fleet.robots:
                await _add_when_free(fleet, rid, spec.start)
            await _run_once(fleet, rid, spec)
        while True:
            for text in await ended.next_batch():
                if ended.closed:
                    return
                rid = str(json.loads(text)["mission"]["robot_id"])
                if rid == SHUTTLE:
                    trips += 1
                    await _trip(fleet, trips)
                    continue
                task = asyncio.create_task(_again(fleet, rid, specs[rid]))
                pending.add(task)
                task.add_done_callback(pending.discard)
            if ended.closed:
                return
    finally:
        fleet.hub.unsubscribe("telemetry", ended)
        for task in pending:
            task.cancel()


async def _add_when_free(fleet: Fleet, rid: str, pose: Pose) -> None:
    """Add robot `rid` at `pose` as soon as no other robot stands there: the one started
    before it from the same pose may not have left it yet (a loaded machine runs the world
    slower than the clock's speed, and the stagger is counted in wall time)."""
    for _ in range(ADD_TRIES):
        try:
            await fleet.add_robot(rid, pose)
            return
        except Conflict:
            if rid in fleet.robots:
                return
            await asyncio.sleep(ADD_RETRY_S / fleet.clock.speed)
    log.warning("The demo could not place %s at its start: another robot stays there.", rid)


async def _again(fleet: Fleet, rid: str, spec: MissionSpec) -> None:
    await asyncio.sleep(PAUSE_S)
    r = fleet.robots.get(rid)
    if r is not None and r.mission_id is None and not r.queue:
        await _run_once(fleet, rid, spec)


async def _trip(fleet: Fleet, trip: int) -> None:
    """The shuttle's next trip, from where it stands."""
    r = fleet.robots.get(SHUTTLE)
    if r is None:
        return
    try:
        await fleet.create_mission(mission_body(SHUTTLE, shuttle_spec(trip, r.pose)), "", None)
    except (ServiceError, Invalid) as exc:
        log.warning("The demo could not start the shuttle's trip: %s", exc)


async def _run_once(fleet: Fleet, rid: str, spec: MissionSpec) -> None:
    for _ in range(ADD_TRIES):  # never put back onto a robot standing at the start
        others = (r for r in fleet.robots.values() if r.id != rid)
        if robot_in_the_way(others, spec.start) is None:
            break
        await asyncio.sleep(ADD_RETRY_S / fleet.clock.speed)
    else:
        log.warning("The demo could not start a run on %s: its start stays taken.", rid)
        return
    try:
        fleet.reset_robot(rid, spec.start)
        await fleet.create_mission(mission_body(rid, spec), "", None)
    except (ServiceError, Invalid) as exc:
        log.warning("The demo could not start a run on %s: %s", rid, exc)
