"""How the API and the streams show a mission, a robot, an obstacle: the REST models."""

from __future__ import annotations

import dataclasses
import logging
from typing import TypeVar

from pydantic import BaseModel

from service.clock import iso_from_unix
from service.fleet.state import MissionState, RobotState
from service.fleet.status import MissionStatus
from service.schemas import (
    TIME_MAX_UNIX,
    TIME_MIN_UNIX,
    CausePublic,
    EventPublic,
    LegPublic,
    MissionDetail,
    MissionPublic,
    Pose,
    RobotPublic,
    Velocity,
)
from service.schemas.robots import VehiclePublic
from service.store.records import EventRecord, LegRecord, MissionRecord, disturbance_json
from service.util import finite
from sim.types import Pose as SimPose

log = logging.getLogger(__name__)

Shown = TypeVar("Shown", bound=BaseModel)


def _pose(p: SimPose) -> Pose:
    return Pose(x=p.x, y=p.y, theta=p.theta)


def mission_public(m: MissionRecord, legs: list[LegRecord]) -> MissionPublic:
    """A mission as the API shows it, from its record."""
    return mission_as(MissionPublic, m, legs)


def mission_as(
    model: type[Shown], m: MissionRecord, legs: list[LegRecord], **extra: object
) -> Shown:
    """A mission as `model` shows it, validated once from its record: `MissionPublic`'s
    fields that `model` has (all of them for a subclass, such as the 201's
    `MissionCreated`; a dry run's `MissionWhatIf` has some), then `extra`, the fields it
    adds (a forecast, a dispatch)."""
    fields = {k: v for k, v in _mission_fields(m, legs).items() if k in model.model_fields}
    return model.model_validate(fields | extra)


def mission_detail(
    m: MissionRecord, legs: list[LegRecord], events: list[EventRecord]
) -> MissionDetail:
    fields = _mission_fields(m, legs)
    fields["events"] = [
        EventPublic(t_s=e.t_s, time=e.time, kind=e.kind, data=e.data) for e in events
    ]
    return MissionDetail.model_validate(fields)


def live_public(m: MissionState) -> MissionPublic:
    return mission_public(m.record, m.legs)


def try_public(m: MissionRecord, legs: list[LegRecord]) -> MissionPublic | None:
    """`mission_public`, or None (logged) for a record that cannot be shown: one bad row
    must not take a list, a snapshot or a stream down with it."""
    return try_as(MissionPublic, m, legs)


def try_as(
    model: type[Shown], m: MissionRecord, legs: list[LegRecord], **extra: object
) -> Shown | None:
    """`mission_as`, or None (logged) for a record that cannot be shown."""
    try:
        return mission_as(model, m, legs, **extra)
    except Exception:
        log.warning("Mission %r cannot be shown; it was left out.", m.id, exc_info=True,
                    extra={"robot_id": m.robot_id, "mission_id": m.id})  # fmt: skip
        return None


def try_detail(
    m: MissionRecord, legs: list[LegRecord], events: list[EventRecord]
) -> MissionDetail | None:
    try:
        return mission_detail(m, legs, events)
    except Exception:
        log.warning("Mission %r cannot be shown; it was left out.", m.id, exc_info=True,
                    extra={"robot_id": m.robot_id, "mission_id": m.id})  # fmt: skip
        return None


def iso_in_bounds(unix_s: float) -> str | None:
    """ISO 8601 of `unix_s`, or None for a time outside what the API shows."""
    if not TIME_MIN_UNIX <= unix_s < TIME_MAX_UNIX:
        return None
    return iso_from_unix(unix_s)


def _unix_iso(unix_s: float | None) -> str | None:
    return None if unix_s is None else iso_in_bounds(unix_s)


def _mission_fields(m: MissionRecord, legs: list[LegRecord]) -> dict[str, object]:
    t0 = m.started_unix if m.started_unix is not None else m.expected_start_unix
    queued = m.status is MissionStatus.QUEUED

    def at(t_s: float | None) -> str | None:
        if t_s is None or t0 is None:
            return None
        return iso_in_bounds(t0 + t_s / m.speed)

    return {
        "id": m.id,
        "robot_id": m.robot_id,
        "status": m.status.value,
        "policy": m.policy,
        "start": _pose(m.start),
        "waypoints": [dataclasses.asdict(w) for w in m.waypoints],
        "disturbances": [disturbance_json(d) for d in m.disturbances],
        "legs": [
            LegPublic(
                index=leg.idx,
                start=_pose(leg.start),
                end=_pose(leg.end),
                duration_s=leg.duration_s,
                distance_m=leg.distance_m,
                t_min_s=leg.t_min_s,
                t_min_max_s=leg.t_min_max_s,
                planned_start_s=leg.planned_start_s,
                planned_end_s=leg.planned_end_s,
                planned_start_at=at(leg.planned_start_s),
                planned_end_at=at(leg.planned_end_s),
                actual_end_s=leg.actual_end_s,
                actual_end_at=at(leg.actual_end_s),
                lateness_s=leg.lateness_s,
            )
            for leg in legs
        ],
        "due_at": m.due_at,
        "deadline_s": m.deadline_s,
        "deadline_at": at(m.deadline_s)
        if m.deadline_unix is None
        else iso_in_bounds(m.deadline_unix),
        "predicted_start_at": _unix_iso(t0 if m.started_unix is not None or queued else None),
        "predicted_end_at": _unix_iso(m.ended_unix if m.status.ended else m.predicted_end_unix),
        "margin_start_s": m.margin_start_s,
        "margin_s": m.margin_s,
        "predicted_lateness_s": m.predicted_lateness_s,
        "lateness_s": m.lateness_s,
        "causes": [
            CausePublic(
                cause=c.cause,
                lateness_share_s=c.lateness_share_s,
                delay_s=c.delay_s,
                zone=c.zone,
            )
            for c in m.causes
        ],
        "leg": m.leg,
        "t_s": m.t_s,
        "created_at": m.created_at,
        "start_at": m.start_at,
        "started_at": m.started_at,
        "ended_at": m.ended_at,
        "reason": m.reason,
    }


def robot_public(r: RobotState, running: bool, vehicle: VehiclePublic | None = None) -> RobotPublic:
    """A robot as the API shows it; `running`: its mission has started; `vehicle`: the
    VDA 5050 vehicle it is (None: a simulated robot)."""
    tel = r.tel
    live = tel if running else None
    return RobotPublic(
        id=r.id,
        pose=_pose(r.pose),
        velocity=Velocity(
            vx=finite(tel.vx) or 0.0 if tel else 0.0,
            vy=finite(tel.vy) or 0.0 if tel else 0.0,
            omega=finite(tel.omega) or 0.0 if tel else 0.0,
        ),
        speed_mps=finite(tel.speed_mps) or 0.0 if tel else 0.0,
        v_ref_mps=finite(live.v_ref_mps) if live else None,
        mode=live.mode if live else "idle",
        mission_id=r.mission_id if live else None,
        leg=live.leg if live else None,
        t_s=finite(live.t_s) if live else None,
        margin_s=finite(live.margin_s) if live else None,
        lateness_s=finite(live.lateness_s) if live else None,
        worker=r.worker,
        source="sim" if vehicle is None else "vda5050",
        vehicle=vehicle,
    )
