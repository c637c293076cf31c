"""/history and /alerts: what the database remembers."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request

from service.api.deps import FleetDep
from service.api.responses import INVALID, merge
from service.api.tables import LATENESS_COLUMNS, csv_doc, csv_response, lateness_rows, wants_csv
from service.schemas import (
    TIME_MAX,
    TIME_MIN,
    AlertPage,
    AlertType,
    ApiTime,
    LatenessReport,
)

WINDOW_TIME = f"ISO 8601; UTC if no zone; from {TIME_MIN.isoformat()} up to {TIME_MAX.isoformat()}"

router = APIRouter(tags=["history"])


@router.get(
    "/history/lateness",
    summary="Lateness by robot, by cause and by map zone; on time, late, mean / p95 / max",
    description=(
        "Over missions that ended in [since, until). Lateness statistics are over completed "
        "missions; a mission is on time when it ends at most 0.1 s late. Each completed "
        "mission's lateness is split by cause (obstacle:<id>, queue:<mission id>, start, "
        "unknown; the shares sum to it), and each cause lies in a map zone, the fixture "
        "nearest to where it happened. With `Accept: text/csv`, one row per robot, cause "
        "and zone (`group` says which)."
    ),
    operation_id="history_lateness",
    responses=merge(
        csv_doc(",".join(LATENESS_COLUMNS) + "\nrobot,amr-1,4,4,2,2,6.9,19.1,19.8,27.6,30.3\n"),
        INVALID,
    ),
)
async def history_lateness(
    fleet: FleetDep,
    request: Request,
    robot_id: Annotated[str | None, Query(max_length=64, examples=["amr-1"])] = None,
    since: Annotated[ApiTime | None, Query(description=WINDOW_TIME)] = None,
    until: Annotated[ApiTime | None, Query(description=WINDOW_TIME)] = None,
) -> LatenessReport:
    report = await fleet.lateness_report(robot_id, since, until)
    if wants_csv(request):
        return csv_response(LATENESS_COLUMNS, lateness_rows(report))  # type: ignore[return-value]
    return report


@router.get(
    "/alerts",
    summary="The alerts sent on /ws/alerts, oldest first, filtered and paged",
    operation_id="list_alerts",
    responses=INVALID,
)
async def list_alerts(
    fleet: FleetDep,
    since: Annotated[ApiTime | None, Query(description="sent at or after; " + WINDOW_TIME)] = None,
    until: Annotated[ApiTime | None, Query(description="sent before; " + WINDOW_TIME)] = None,
    type: Annotated[AlertType | None, Query()] = None,
    robot_id: Annotated[str | None, Query(max_length=64, examples=["amr-1"])] = None,
    mission_id: Annotated[str | None, Query(max_length=64)] = None,
    after_id: Annotated[
        int | None, Query(ge=0, le=2**63 - 1, description="`next_after_id` of the previous page")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 200,
) -> AlertPage:
    return await fleet.alerts_page(since, until, type, robot_id, mission_id, after_id, limit)
