"""/missions: post transport missions, follow them, cancel them."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Path, Query, Request, Response

from service.api.deps import FleetDep, Writer
from service.api.responses import INVALID, TOO_LARGE, UNAUTHORIZED, merge, problem
from service.api.tables import (
    MISSION_COLUMNS,
    TRACE_COLUMNS,
    csv_doc,
    csv_response,
    mission_rows,
    trace_rows,
    wants_csv,
)
from service.schemas import (
    TIME_MAX,
    TIME_MIN,
    ApiTime,
    MissionCreate,
    MissionDetail,
    MissionPage,
    MissionPublic,
    MissionStatus,
    MissionTrace,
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
    description=(
        "With `Accept: text/csv`, the page as CSV (one row per mission, a header row); the "
        "next page's cursor is then in the `X-Next-Cursor` header."
    ),
    operation_id="list_missions",
    responses=merge(
        csv_doc(",".join(MISSION_COLUMNS) + "\nm-3f2a9c1b7d40,amr-1,completed,asap,...\n"),
        INVALID,
    ),
)
async def list_missions(
    fleet: FleetDep,
    request: Request,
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
    page = await fleet.list_missions(robot_id, status, since, limit, cursor)
    if wants_csv(request):
        more = {"X-Next-Cursor": page.next_cursor} if page.next_cursor else None
        return csv_response(MISSION_COLUMNS, mission_rows(page.missions), more)  # type: ignore[return-value]
    return page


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


@router.get(
    "/{mission_id}/trace",
    summary="A mission's stored samples: pose, speed, v_ref and margin (Fig. 5 and 7)",
    description=(
        "Running or ended, at the history rate (2 Hz of sim time, and at every event). "
        "With `Accept: text/csv`, the same as CSV."
    ),
    operation_id="get_mission_trace",
    responses=merge(csv_doc(",".join(TRACE_COLUMNS) + "\n0.0,...\n"), NOT_FOUND),
)
async def get_mission_trace(
    mission_id: MissionPath, fleet: FleetDep, request: Request
) -> MissionTrace:
    trace = await fleet.mission_trace(mission_id)
    if wants_csv(request):
        return csv_response(TRACE_COLUMNS, trace_rows(trace))  # type: ignore[return-value]
    return trace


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
