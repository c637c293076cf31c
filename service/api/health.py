"""/healthz and /readyz: whether the service lives, and whether it can take work now."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from service.api.deps import FleetDep
from service.readiness import readiness
from service.schemas import Health, Readiness

router = APIRouter(tags=["health"])


@router.get(
    "/healthz",
    summary="Liveness, the world clock and the worker processes",
    operation_id="healthz",
)
async def healthz(request: Request, fleet: FleetDep) -> Health:
    return fleet.health(request.app.state.services.dashboard_port)


@router.get(
    "/readyz",
    summary="Readiness: 200 when the store and every worker are up, 503 with the reasons",
    operation_id="readyz",
    response_model=Readiness,
    responses={
        503: {
            "model": Readiness,
            "description": "Not ready: the service is stopping, the store's writer is down, "
            "or a worker is starting or being restarted (`reasons` says which).",
        }
    },
)
async def readyz(request: Request) -> Readiness | JSONResponse:
    verdict = readiness(request.app.state.services)
    if verdict.status == "ready":
        return verdict
    return JSONResponse(verdict.model_dump(mode="json"), status_code=503)
