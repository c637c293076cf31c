"""/robots: add, list, inspect and remove the fleet's robots."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Response

from service.api.deps import FleetDep, Writer
from service.api.responses import INVALID, merge, problem
from service.schemas import RobotCreate, RobotPublic
from service.vda5050.ids import VehicleId
from sim.types import Pose

router = APIRouter(prefix="/robots", tags=["robots"])

RobotPath = Annotated[str, Path(min_length=1, max_length=64, examples=["amr-1"])]
NOT_FOUND = problem(404, "No robot has this id.", "There is no robot 'amr-9'.")


@router.post(
    "",
    status_code=201,
    summary="Add a robot: simulated, or a VDA 5050 vehicle over MQTT",
    operation_id="create_robot",
    dependencies=Writer,
    responses=merge(
        INVALID,
        problem(
            409,
            "A robot has this id already, or another robot is this VDA 5050 vehicle.",
            "Robot 'amr-1' already exists.",
        ),
    ),
)
async def create_robot(body: RobotCreate, fleet: FleetDep) -> RobotPublic:
    p, v = body.pose, body.vehicle
    vehicle = VehicleId(v.manufacturer, v.serial_number) if v is not None else None
    return await fleet.add_robot(body.id, Pose(p.x, p.y, p.theta), vehicle)


@router.get("", summary="Every robot's live state", operation_id="list_robots")
async def list_robots(fleet: FleetDep) -> list[RobotPublic]:
    return fleet.robots_public()


@router.get(
    "/{robot_id}",
    summary="One robot's live state",
    operation_id="get_robot",
    responses=NOT_FOUND,
)
async def get_robot(robot_id: RobotPath, fleet: FleetDep) -> RobotPublic:
    return fleet.robot_public(robot_id)


@router.delete(
    "/{robot_id}",
    status_code=204,
    summary="Remove an idle robot",
    operation_id="delete_robot",
    dependencies=Writer,
    responses=merge(
        NOT_FOUND,
        problem(
            409,
            "The robot has a mission running or queued.",
            "Robot 'amr-1' has mission 'm-3f2a9c1b7d40' running or queued: cancel its "
            "missions before removing it.",
        ),
    ),
)
async def delete_robot(robot_id: RobotPath, fleet: FleetDep) -> Response:
    await fleet.remove_robot(robot_id)
    return Response(status_code=204)
