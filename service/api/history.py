"""/history: what the database remembers."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Query

from service.api.deps import FleetDep
from service.api.responses import INVALID
from service.schemas import LatenessReport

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
    since: Annotated[datetime | None, Query(description="ISO 8601; UTC if no zone")] = None,
    until: Annotated[datetime | None, Query(description="ISO 8601; UTC if no zone")] = None,
) -> LatenessReport:
    return await fleet.lateness_report(robot_id, since, until)
