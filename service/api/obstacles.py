"""/obstacles: put obstacles in the shared world that every robot's lasers see."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Response

from service import operator
from service.api.deps import AccessDep, FleetDep, Writer
from service.api.responses import INVALID, merge, problem
from service.schemas import ObstacleCreate, ObstaclePublic

router = APIRouter(prefix="/obstacles", tags=["obstacles"])

NOT_FOUND = problem(404, "No obstacle has this id.", "There is no obstacle 'o-1a2b3c4d'.")


@router.post(
    "",
    status_code=201,
    summary="Put an obstacle at a point, or ahead of a robot",
    operation_id="create_obstacle",
    dependencies=Writer,
    responses=merge(
        problem(404, "The robot does not exist.", "There is no robot 'amr-9'."),
        INVALID,
    ),
)
async def create_obstacle(
    body: ObstacleCreate, fleet: FleetDep, access: AccessDep
) -> ObstaclePublic:
    return operator.add_obstacle(fleet, access, body)


@router.get("", summary="The obstacles in the shared world", operation_id="list_obstacles")
async def list_obstacles(fleet: FleetDep) -> list[ObstaclePublic]:
    return fleet.obstacles_public()


@router.delete(
    "/{obstacle_id}",
    status_code=204,
    summary="Remove an obstacle (an operator moved it away)",
    description="A robot waiting for it goes on.",
    operation_id="delete_obstacle",
    dependencies=Writer,
    responses=NOT_FOUND,
)
async def delete_obstacle(
    obstacle_id: Annotated[str, Path(min_length=1, max_length=100, examples=["o-1a2b3c4d"])],
    fleet: FleetDep,
    access: AccessDep,
) -> Response:
    operator.remove_obstacle(fleet, access, obstacle_id)
    return Response(status_code=204)
