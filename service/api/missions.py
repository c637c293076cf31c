"""/missions: post transport missions, follow them, cancel them."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Path, Query, Response

from service.api.deps import FleetDep, Writer
from service.api.responses import INVALID, TOO_LARGE, UNAUTHORIZED, merge, problem
from service.schemas import (
    TIME_MAX,
    TIME_MIN,
    ApiTime,
    MissionCreate,
    MissionDetail,
    MissionPage,
    MissionPublic,
    MissionStatus,
)
from service.util import body_hash

router = APIRouter(prefix="/missions", tags=["missions"])

MissionPath = Annotated[str, Path(min_length=1, max_length=64, examples=["m-3f2a9c1b7d40"])]
NOT_FOUND = problem(404, "No mission has this id.", "There is no mission 'm-000000000000'.")


@router.post(
    "",
    status_code=201,
    summary="Check a mission's plan and queue it on its robot",
    description=(
        "The mission starts from the robot's pose, or where its last queued mission ends. "
        "Every leg must be feasible at the recommended limits; a 422 names each bad leg "
        "and its minimum time. With an `Idempotency-Key`, a retry with the same body "
        "returns the same mission, and the same key with another body is a 409."
    ),
    operation_id="create_mission",
    dependencies=Writer,
    responses=merge(
        UNAUTHORIZED,
        problem(404, "The robot does not exist.", "There is no robot 'amr-9'."),
        problem(
            409,
            "The Idempotency-Key was used with another body.",
            "Idempotency-Key 'mes-4711' was already used with another body (mission "
            "'m-3f2a9c1b7d40'): use a new key for a new mission.",
        ),
        TOO_LARGE,
        INVALID,
    ),
)
async def create_mission(
    body: MissionCreate,
    fleet: FleetDep,
    response: Response,
    idempotency_key: Annotated[
        str | None,
        Header(
            alias="Idempotency-Key",
            min_length=1,
            max_length=200,
            description="A client-chosen key: retries with it never create a second mission.",
            examples=["mes-4711"],
        ),
    ] = None,
) -> MissionPublic:
    digest = body_hash(body.model_dump_json().encode())
    mission, created = await fleet.create_mission(body, digest, idempotency_key)
    if not created:
        response.headers["Idempotent-Replayed"] = "true"
    return mission


@router.get(
    "",
    summary="Missions, newest first, filtered and paged",
    operation_id="list_missions",
    responses=INVALID,
)
async def list_missions(
    fleet: FleetDep,
    robot_id: Annotated[str | None, Query(max_length=64, examples=["amr-1"])] = None,
    status: Annotated[MissionStatus | None, Query()] = None,
    since: Annotated[
        ApiTime | None,
        Query(
            description=(
                "created at or after (ISO 8601; UTC if no zone), from "
                f"{TIME_MIN.isoformat()} up to {TIME_MAX.isoformat()}"
            )
        ),
    ] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    cursor: Annotated[
        str | None, Query(max_length=100, description="`next_cursor` of the previous page")
    ] = None,
) -> MissionPage:
    return await fleet.list_missions(robot_id, status, since, limit, cursor)


@router.get(
    "/{mission_id}",
    summary="A mission: legs planned vs actual, lateness and events",
    operation_id="get_mission",
    responses=merge(
        NOT_FOUND,
        problem(
            409,
            "The stored mission cannot be shown (the service log says why).",
            "Mission 'm-3f2a9c1b7d40' is stored in a form this version cannot show; the "
            "service log has the details.",
        ),
    ),
)
async def get_mission(mission_id: MissionPath, fleet: FleetDep) -> MissionDetail:
    return await fleet.get_mission(mission_id)


@router.post(
    "/{mission_id}/cancel",
    summary="Cancel a queued or running mission",
    description="A running robot brakes to rest where it is; the next queued mission starts.",
    operation_id="cancel_mission",
    dependencies=Writer,
    responses=merge(
        UNAUTHORIZED,
        NOT_FOUND,
        problem(
            409,
            "The mission has already ended.",
            "Mission 'm-3f2a9c1b7d40' has already ended (completed): there is nothing to cancel.",
        ),
    ),
)
async def cancel_mission(mission_id: MissionPath, fleet: FleetDep) -> MissionPublic:
    return await fleet.cancel_mission(mission_id)
