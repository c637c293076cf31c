"""The operator's writes on the shared world, for REST and the dashboard alike: check, then act."""

from __future__ import annotations

from service.door import Access, write_refusal
from service.errors import Refused
from service.fleet.core import Fleet
from service.schemas import ObstacleCreate, ObstaclePublic


def require_write(access: Access) -> None:
    """Raise the door's refusal (401, or 403 for the read-only token) unless `access` writes."""
    refusal = write_refusal(access)
    if refusal is not None:
        raise Refused(refusal)


def add_obstacle(fleet: Fleet, access: Access, body: ObstacleCreate) -> ObstaclePublic:
    """POST /obstacles, and "Drop obstacle" on the demo's dashboard."""
    require_write(access)
    return fleet.add_obstacle(body)


def remove_obstacle(fleet: Fleet, access: Access, obstacle_id: str) -> None:
    """DELETE /obstacles/{id}, and "Remove obstacle" on the dashboard."""
    require_write(access)
    fleet.remove_obstacle(obstacle_id)
