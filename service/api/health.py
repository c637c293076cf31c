"""/healthz: whether the service is well, the world clock and the worker processes."""

from __future__ import annotations

from fastapi import APIRouter, Request

from service.api.deps import FleetDep
from service.schemas import Health

router = APIRouter()


@router.get(
    "/healthz",
    summary="Liveness, the world clock and the worker processes",
    operation_id="healthz",
    tags=["health"],
)
async def healthz(request: Request, fleet: FleetDep) -> Health:
    return fleet.health(request.app.state.services.dashboard_port)
