"""/history: what the database remembers."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from service.api.deps import FleetDep
from service.api.responses import INVALID
from service.schemas import TIME_MAX, TIME_MIN, ApiTime, LatenessReport

WINDOW_TIME = f"ISO 8601; UTC if no zone; from {TIME_MIN.isoformat()} up to {TIME_MAX.isoformat()}"

router = APIRouter(tags=["history"])


@router.get(
    "/history/lateness",
    summary="Lateness per robot: on time, late, mean / p95 / max, delay by cause",
    description=(
        "Over missions that ended in [since, until). Lateness statistics are over completed "
        "missions; a mission is on time when it ends at most 0.1 s late."
    ),
    operation_id="history_lateness",
    responses=INVALID,
)
async def history_lateness(
    fleet: FleetDep,
    robot_id: Annotated[str | None, Query(max_length=64, examples=["amr-1"])] = None,
    since: Annotated[ApiTime | None, Query(description=WINDOW_TIME)] = None,
    until: Annotated[ApiTime | None, Query(description=WINDOW_TIME)] = None,
) -> LatenessReport:
    return await fleet.lateness_report(robot_id, since, until)
