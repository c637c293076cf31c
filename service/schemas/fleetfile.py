"""An `ontime simulate` fleet file: robots at their starts and the missions queued on them."""

from __future__ import annotations

import math

from pydantic import Field, ValidationError, model_validator

from service.schemas.common import PoseIn, RobotId, Strict
from service.schemas.missionfile import MissionInFile, problems_of
from sim.fleetrun import FleetMission, FleetRobot, FleetSpec
from sim.params import RobotParams
from sim.planning import PlanError
from sim.types import Disturbance, Pose, Waypoint

MAX_FLEET_ROBOTS = 200
MAX_FLEET_MISSIONS = 2000
# [m] closest two robot centres may start: the chassis diagonal (footprints never overlap)
START_APART_M = math.hypot(RobotParams().length_m, RobotParams().width_m)


class FleetRobotIn(Strict):
    id: RobotId
    start: PoseIn


class FleetMissionIn(MissionInFile):
    """A mission queued on `robot_id`: it starts where its robot stands then."""

    robot_id: RobotId


class FleetFile(Strict):
    robots: list[FleetRobotIn] = Field(min_length=1, max_length=MAX_FLEET_ROBOTS)
    missions: list[FleetMissionIn] = Field(default_factory=list, max_length=MAX_FLEET_MISSIONS)

    @model_validator(mode="after")
    def _consistent(self) -> FleetFile:
        ids = [r.id for r in self.robots]
        seen: set[str] = set()
        for rid in ids:
            if rid in seen:
                raise ValueError(f"robot id {rid!r} is given twice: robot ids must be unique")
            seen.add(rid)
        for i, m in enumerate(self.missions):
            if m.robot_id not in seen:
                raise ValueError(
                    f"missions[{i}].robot_id {m.robot_id!r} is not among the robots "
                    f"({', '.join(sorted(seen))})"
                )
        for i, a in enumerate(self.robots):
            for b in self.robots[i + 1 :]:
                gap = math.hypot(a.start.x - b.start.x, a.start.y - b.start.y)
                if gap < START_APART_M:
                    raise ValueError(
                        f"robots {a.id!r} and {b.id!r} start {gap:.2f} m apart: two robots "
                        f"must start at least {START_APART_M:.2f} m apart (centre to centre)"
                    )
        return self


def is_fleet_file(data: object) -> bool:
    """A fleet file has `robots`; a single-mission file has `start` and `waypoints`."""
    return isinstance(data, dict) and "robots" in data


def fleet_from_dict(data: object) -> FleetSpec:
    """A fleet file's JSON as the sim's spec; raises PlanError naming every bad field."""
    try:
        f = FleetFile.model_validate(data)
    except ValidationError as exc:
        raise PlanError(problems_of(exc)) from None
    return FleetSpec(
        robots=tuple(FleetRobot(r.id, Pose(r.start.x, r.start.y, r.start.theta)) for r in f.robots),
        missions=tuple(
            FleetMission(
                m.robot_id,
                tuple(Waypoint(w.x, w.y, w.theta, w.duration_s) for w in m.waypoints),
                m.policy,
                tuple(Disturbance(**d.model_dump()) for d in m.disturbances),
            )
            for m in f.missions
        ),
    )
