"""`ontime simulate` mission files: the models of POST /missions from a given start, their
errors as problems naming the field, and the sim's spec to and from their JSON."""

from __future__ import annotations

import dataclasses
from typing import Literal

from pydantic import Field, ValidationError, field_validator

from service.jsontypes import JSONObject, JSONValue
from service.schemas.common import MAX_DISTURBANCES, MAX_WAYPOINTS, PoseIn, Radians, Strict
from service.schemas.missioncreate import DisturbanceIn, WaypointIn, not_too_long
from sim.planning import LegProblem, PlanError
from sim.types import Disturbance, MissionSpec, Waypoint
from sim.types import Pose as SimPose


class WaypointFileIn(WaypointIn):
    theta: Radians = Field(0.0, description="[rad] heading at the waypoint")


class MissionInFile(Strict):
    """A mission as POST /missions takes it, in an `ontime simulate` file."""

    waypoints: list[WaypointFileIn] = Field(min_length=1, max_length=MAX_WAYPOINTS)
    policy: Literal["asap", "deadline"] = "asap"
    disturbances: list[DisturbanceIn] = Field(default_factory=list, max_length=MAX_DISTURBANCES)

    @field_validator("waypoints")
    @classmethod
    def _not_too_long(cls, waypoints: list[WaypointFileIn]) -> list[WaypointFileIn]:
        return not_too_long(waypoints)


class MissionFile(MissionInFile):
    """An `ontime simulate` file: one mission, from a given start."""

    start: PoseIn


def _where(loc: tuple[int | str, ...]) -> str:
    """('waypoints', 0, 'x') -> 'waypoints[0].x'."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "mission"


def problems_of(exc: ValidationError) -> list[LegProblem]:
    """A file's validation errors as problems naming the field and what to fix."""
    problems = []
    for e in exc.errors():
        where = _where(tuple(e["loc"]))
        msg = str(e["msg"]).removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown field, remove it"
        elif e["type"] in ("model_type", "model_attributes_type", "dict_type"):
            msg = "must be a JSON object"
        problems.append(LegProblem(None, where, f"{where}: {msg}"))
    return problems


def mission_from_dict(data: object) -> MissionSpec:
    """A mission file's JSON as the sim's spec, checked by the API's own models; raises
    PlanError naming every bad field (feasibility is `plan_mission`'s to check)."""
    try:
        m = MissionFile.model_validate(data)
    except ValidationError as exc:
        raise PlanError(problems_of(exc)) from None
    return MissionSpec(
        start=SimPose(m.start.x, m.start.y, m.start.theta),
        waypoints=tuple(Waypoint(w.x, w.y, w.theta, w.duration_s) for w in m.waypoints),
        policy=m.policy,
        disturbances=tuple(Disturbance(**d.model_dump()) for d in m.disturbances),
    )


def mission_to_dict(spec: MissionSpec) -> JSONObject:
    """The JSON shape of `spec` (what `mission_from_dict` reads)."""
    disturbances: list[JSONValue] = []
    out: JSONObject = {
        "start": {"x": spec.start.x, "y": spec.start.y, "theta": spec.start.theta},
        "waypoints": [dataclasses.asdict(w) for w in spec.waypoints],
        "policy": spec.policy,
        "disturbances": disturbances,
    }
    for d in spec.disturbances:
        item: JSONObject = {
            "at_s": d.at_s,
            "width_m": d.width_m,
            "depth_m": d.depth_m,
            "lifetime_s": d.lifetime_s,
        }
        if d.ahead_m is not None:
            item["ahead_m"] = d.ahead_m
            if d.offset_m:
                item["offset_m"] = d.offset_m
            if d.at_m is not None:
                item["at_m"] = d.at_m
        else:
            item.update({"x": d.x, "y": d.y, "yaw_rad": d.yaw_rad})
        disturbances.append(item)
    return out
