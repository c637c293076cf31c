"""Missions as plain data: the JSON shape of `ontime simulate` files and `POST /missions`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from sim.planning import LegProblem, PlanError
from sim.types import Disturbance, MissionSpec, Pose, Waypoint

_MISSION_KEYS = {"start", "waypoints", "policy", "disturbances"}
_POSE_KEYS = {"x", "y", "theta"}
_WAYPOINT_KEYS = {"x", "y", "theta", "duration_s"}
_DISTURBANCE_KEYS = {
    "at_s",
    "ahead_m",
    "offset_m",
    "x",
    "y",
    "yaw_rad",
    "width_m",
    "depth_m",
    "lifetime_s",
}


def _number(value: Any, where: str, problems: list[LegProblem], optional: bool = False) -> float:
    if value is None and optional:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        problems.append(LegProblem(None, where, f"{where} must be a number, got {value!r}"))
        return math.nan
    if not math.isfinite(value):
        problems.append(LegProblem(None, where, f"{where} must be finite, got {value!r}"))
    return float(value)


def _object(
    value: Any, where: str, allowed: set[str], problems: list[LegProblem]
) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        problems.append(LegProblem(None, where, f"{where} must be an object"))
        return {}
    extra = sorted(set(value) - allowed)
    if extra:
        problems.append(
            LegProblem(
                None,
                where,
                f"{where} has unknown field(s) {', '.join(extra)}; "
                f"allowed: {', '.join(sorted(allowed))}",
            )
        )
    return value


def _required(obj: Mapping[str, Any], key: str, where: str, problems: list[LegProblem]) -> Any:
    if key not in obj:
        problems.append(LegProblem(None, f"{where}.{key}", f"{where}.{key} is required"))
        return None
    return obj[key]


def mission_from_dict(data: Any) -> MissionSpec:
    """Parse and check the shape of a mission; raise PlanError naming every bad field.

    Feasibility (t_min per leg) is checked by `plan_mission`, not here.
    """
    problems: list[LegProblem] = []
    root = _object(data, "mission", _MISSION_KEYS, problems)
    start_raw = _object(
        _required(root, "start", "mission", problems) or {}, "start", _POSE_KEYS, problems
    )
    start = Pose(
        _number(_required(start_raw, "x", "start", problems), "start.x", problems),
        _number(_required(start_raw, "y", "start", problems), "start.y", problems),
        _number(start_raw.get("theta", 0.0), "start.theta", problems),
    )
    wps_raw = _required(root, "waypoints", "mission", problems)
    waypoints: list[Waypoint] = []
    if wps_raw is not None and not isinstance(wps_raw, list):
        problems.append(LegProblem(None, "waypoints", "waypoints must be a list"))
    for i, raw in enumerate(wps_raw if isinstance(wps_raw, list) else []):
        where = f"waypoints[{i}]"
        w = _object(raw, where, _WAYPOINT_KEYS, problems)
        waypoints.append(
            Waypoint(
                _number(_required(w, "x", where, problems), f"{where}.x", problems),
                _number(_required(w, "y", where, problems), f"{where}.y", problems),
                _number(w.get("theta", 0.0), f"{where}.theta", problems),
                _number(
                    _required(w, "duration_s", where, problems), f"{where}.duration_s", problems
                ),
            )
        )
    policy = root.get("policy", "asap")
    if policy not in ("asap", "deadline"):
        problems.append(
            LegProblem(None, "policy", f"policy must be 'asap' or 'deadline', got {policy!r}")
        )
    dist_raw = root.get("disturbances", [])
    disturbances: list[Disturbance] = []
    if not isinstance(dist_raw, list):
        problems.append(LegProblem(None, "disturbances", "disturbances must be a list"))
        dist_raw = []
    for i, raw in enumerate(dist_raw):
        where = f"disturbances[{i}]"
        d = _object(raw, where, _DISTURBANCE_KEYS, problems)

        def opt(key: str, d: Mapping[str, Any] = d, where: str = where) -> float | None:
            value = d.get(key)
            return None if value is None else _number(value, f"{where}.{key}", problems)

        disturbances.append(
            Disturbance(
                at_s=_number(_required(d, "at_s", where, problems), f"{where}.at_s", problems),
                width_m=_number(
                    _required(d, "width_m", where, problems), f"{where}.width_m", problems
                ),
                depth_m=_number(
                    _required(d, "depth_m", where, problems), f"{where}.depth_m", problems
                ),
                lifetime_s=opt("lifetime_s"),
                ahead_m=opt("ahead_m"),
                offset_m=opt("offset_m") or 0.0,
                x=opt("x"),
                y=opt("y"),
                yaw_rad=opt("yaw_rad") or 0.0,
            )
        )
    if problems:
        raise PlanError(problems)
    return MissionSpec(
        start=start,
        waypoints=tuple(waypoints),
        policy="deadline" if policy == "deadline" else "asap",
        disturbances=tuple(disturbances),
    )


def mission_to_dict(spec: MissionSpec) -> dict[str, Any]:
    """The JSON shape of `spec` (what `mission_from_dict` reads)."""
    out: dict[str, Any] = {
        "start": {"x": spec.start.x, "y": spec.start.y, "theta": spec.start.theta},
        "waypoints": [
            {"x": w.x, "y": w.y, "theta": w.theta, "duration_s": w.duration_s}
            for w in spec.waypoints
        ],
        "policy": spec.policy,
        "disturbances": [],
    }
    for d in spec.disturbances:
        item: dict[str, Any] = {
            "at_s": d.at_s,
            "width_m": d.width_m,
            "depth_m": d.depth_m,
            "lifetime_s": d.lifetime_s,
        }
        if d.ahead_m is not None:
            item["ahead_m"] = d.ahead_m
            if d.offset_m:
                item["offset_m"] = d.offset_m
        else:
            item.update({"x": d.x, "y": d.y, "yaw_rad": d.yaw_rad})
        out["disturbances"].append(item)
    return out
