"""Dependencies shared by the routers: the fleet, and bearer-token auth on writes."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request, WebSocket
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.fleet.core import Fleet
from service.settings import Settings

_bearer = HTTPBearer(
    auto_error=False,
    description="Needed on every write when the service runs with ONTIME_TOKEN set.",
)


# Dependencies are `async def`: FastAPI runs a plain `def` one in a thread pool, a thread
# hop per dependency per request for what is an attribute lookup.
async def get_fleet(request: Request) -> Fleet:
    fleet: Fleet = request.app.state.services.fleet
    return fleet


def app_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def token_ok(expected: str | None, authorization: str | None) -> bool:
    """Whether an `Authorization` header value carries the token (constant-time compare)."""
    if expected is None:
        return True
    if not authorization:
        return False
    scheme, _, given = authorization.partition(" ")
    if scheme.lower() != "bearer":
        return False
    return hmac.compare_digest(given.strip().encode(), expected.encode())


async def require_writer(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    settings = app_settings(request)
    if not token_ok(settings.token, request.headers.get("authorization")):
        raise HTTPException(
            status_code=401,
            detail="This write needs the header 'Authorization: Bearer <ONTIME_TOKEN>'.",
            headers={"WWW-Authenticate": "Bearer"},
        )


def websocket_authorized(ws: WebSocket) -> bool:
    settings: Settings = ws.app.state.settings
    return token_ok(settings.token, ws.headers.get("authorization"))


FleetDep = Annotated[Fleet, Depends(get_fleet)]
Writer = [Depends(require_writer)]
