"""/missions: post transport missions, follow them, cancel them."""

from __future__ import annotations

import json
from typing import Annotated

from fastapi import APIRouter, Depends, Header, Path, Query, Request, Response
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.api.deps import FleetDep, Writer, single_query_values
from service.api.responses import INVALID, merge, problem
from service.api.tables import (
    MISSION_COLUMNS,
    TRACE_COLUMNS,
    csv_doc,
    csv_response,
    mission_rows,
    trace_csv,
    trace_json,
    wants_csv,
)
from service.errors import Invalid, field_error
from service.schemas import (
    CURSOR_PATTERN,
    TIME_MAX,
    TIME_MIN,
    ApiTime,
    MissionCreate,
    MissionCreated,
    MissionDetail,
    MissionPage,
    MissionPublic,
    MissionStatus,
    MissionTrace,
    MissionWhatIf,
)
from service.util import body_hash

router = APIRouter(
    prefix="/missions", tags=["missions"], dependencies=[Depends(single_query_values)]
)

MissionPath = Annotated[str, Path(min_length=1, max_length=64, examples=["m-3f2a9c1b7d40"])]
NOT_FOUND = problem(404, "No mission has this id.", "There is no mission 'm-000000000000'.")


@router.post(
    "",
    status_code=201,
    summary="Check a mission's plan and queue it on its robot (or try it: dry_run)",
    description=(
        "The mission starts from the robot's pose, or where its last queued mission ends. "
        "Every leg must be feasible at the recommended limits; a 422 names each bad leg "
        "and its minimum time. Without `robot_id`, ontime considers every robot (idle or "
        "with a queue) from where its queue ends, and chooses the lowest predicted "
        "lateness, then the lowest P(late), then the earliest predicted start, then the "
        "lowest id (without `due_at`, the deadline is the same on every robot: the earliest "
        "predicted start any of them gives, plus the legs' durations); `dispatch` says "
        "which robots it considered and why this one (a 422 "
        "says why each robot cannot take it). The answer carries the mission's `forecast`. "
        "With `dry_run=true`, the same checks and the same answer (200), with nothing "
        "stored, queued, streamed or alerted. With an `Idempotency-Key`, a retry with the "
        "same body returns the same mission, and the same key with another body is a 409 "
        "(a dry run neither uses nor checks the key)."
    ),
    operation_id="create_mission",
    dependencies=Writer,
    responses=merge(
        {
            200: {
                "model": MissionWhatIf,
                "description": "dry_run=true: what the 201 would say; nothing was stored",
            }
        },
        problem(404, "The robot does not exist.", "There is no robot 'amr-9'."),
        problem(
            409,
            "The Idempotency-Key was used with another body.",
            "Idempotency-Key 'mes-4711' was already used with another body (mission "
            "'m-3f2a9c1b7d40'): use a new key for a new mission.",
        ),
        INVALID,
    ),
)
async def create_mission(
    body: MissionCreate,
    fleet: FleetDep,
    response: Response,
    dry_run: Annotated[
        bool,
        Query(description="check, plan and forecast only: store, queue and publish nothing"),
    ] = False,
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
) -> MissionCreated:
    digest = body_hash(body.model_dump_json().encode())
    mission, created = await fleet.create_mission(body, digest, idempotency_key, dry_run)
    if isinstance(mission, MissionWhatIf):
        return JSONResponse(mission.model_dump(mode="json"), status_code=200)  # type: ignore[return-value]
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
                "created at or after (ISO 8601; UTC if no offset), from year "
                f"{TIME_MIN.year} up to {TIME_MAX.year - 1} as written"
            )
        ),
    ] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    cursor: Annotated[
        str | None,
        Query(
            description="`next_cursor` of the previous page",
            json_schema_extra={"pattern": CURSOR_PATTERN},
        ),
    ] = None,
) -> MissionPage:
    page = await fleet.list_missions(robot_id, status, since, limit, cursor)
    if wants_csv(request):
        more = {"X-Next-Cursor": page.next_cursor} if page.next_cursor else None
        return csv_response(MISSION_COLUMNS, mission_rows(page.missions), more)  # type: ignore[return-value]
    return page


@router.get(
    "/{mission_id}",
    summary="A mission: legs planned vs actual, lateness, events and its forecast",
    description=(
        "A queued or running mission carries `forecast`: P(late) and the lateness "
        "quantiles of what remains of it (running: from where its robot is; queued: "
        "behind the draws of the missions ahead of it on its robot). The draws are seeded "
        "by the mission's id: the same state gives the same forecast. Null once ended."
    ),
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
    pages = await fleet.history.mission_trace(mission_id)
    if wants_csv(request):
        return trace_csv(pages)  # type: ignore[return-value]
    return trace_json(mission_id, pages)  # type: ignore[return-value]


NO_BODY_ERROR = "a cancel takes the empty object {} as its body, or no body (with the JSON type)"


async def empty_body(request: Request) -> None:
    """A cancel's body: `{}`, or nothing (the door has seen its JSON content type)."""
    raw = await request.body()
    if not raw.strip():
        return
    try:
        value = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise StarletteHTTPException(400, "There was an error parsing the body") from None
    except ValueError:
        value = raw.decode("utf-8")
    if value != {}:
        raise Invalid([field_error(("body",), NO_BODY_ERROR, value)])


@router.post(
    "/{mission_id}/cancel",
    summary="Cancel a queued or running mission",
    description="A running robot brakes to rest where it is; the next queued mission starts.",
    operation_id="cancel_mission",
    dependencies=[*Writer, Depends(empty_body)],
    openapi_extra={
        "requestBody": {
            "required": True,
            "description": "`{}` (or no body, with the header 'Content-Type: application/json')",
            "content": {
                "application/json": {
                    "schema": {"type": "object", "maxProperties": 0},
                    "example": {},
                }
            },
        }
    },
    responses=merge(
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
