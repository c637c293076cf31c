"""Dependencies shared by the routers: the fleet, and the caller's access (service.door)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request, WebSocket
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.door import WRITE_METHODS, Access, write_refusal
from service.door import request_access as door_access
from service.errors import Invalid, Refused, field_error
from service.fleet.core import Fleet
from service.settings import Settings

_bearer = HTTPBearer(
    auto_error=False,
    description=(
        "With ONTIME_TOKEN set, every route but /healthz and /readyz needs a token: ONTIME_TOKEN, "
        "or ONTIME_READ_TOKEN for the reads and the streams."
    ),
)


# Dependencies are `async def`: FastAPI runs a plain `def` one in a thread pool, a thread
# hop per dependency per request for what is an attribute lookup.
async def get_fleet(request: Request) -> Fleet:
    fleet: Fleet = request.app.state.services.fleet
    return fleet


def app_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


async def request_access(request: Request) -> Access:
    """The caller's access, by the door's own rule (service.door)."""
    write = request.method.upper() in WRITE_METHODS
    return door_access(app_settings(request), request.headers, write=write)


async def require_writer(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    # The door has refused a caller that may not write before this runs; declared on the
    # routes so that the schema shows the bearer scheme, and checked again to be sure.
    access = door_access(app_settings(request), request.headers, write=True)
    refusal = write_refusal(access)
    if refusal is not None:
        raise Refused(refusal)


async def single_query_values(request: Request) -> None:
    """A 422 for a query parameter of the route given more than once (every one is a single
    value): `?dry_run=true&dry_run=false` is refused, not read as its last value."""
    route = request.scope.get("route")
    dependant = getattr(route, "dependant", None)
    names = {p.alias for p in getattr(dependant, "query_params", ())}
    counts: dict[str, list[str]] = {}
    for name, value in request.query_params.multi_items():
        if name in names:
            counts.setdefault(name, []).append(value)
    errors = [
        field_error(
            ("query", name),
            f"{name} is given {len(values)} times: give it once.",
            values,
            "repeated_parameter",
        )
        for name, values in counts.items()
        if len(values) > 1
    ]
    if errors:
        raise Invalid(errors)


def websocket_authorized(ws: WebSocket) -> bool:
    settings: Settings = ws.app.state.settings
    return door_access(settings, ws.headers, write=False) >= Access.READ


FleetDep = Annotated[Fleet, Depends(get_fleet)]
AccessDep = Annotated[Access, Depends(request_access)]
Writer = [Depends(require_writer)]
