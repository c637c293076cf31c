"""Orders and instant actions as ontime writes them: valid against the official schemas of
2.0 and 2.1, nodes even and edges odd, the base released and the horizon not."""

from __future__ import annotations

import json
from typing import Any

import msgspec
import pytest

from service.vda5050.orders import Point, build_order, instant_actions, waypoints
from sim.planning import plan_mission
from sim.types import MissionSpec, Pose, Waypoint
from tests.vda5050.conftest import Schemas

PLAN = plan_mission(
    MissionSpec(
        Pose(0, 0, 0),
        (Waypoint(10, 0, 0, 20), Waypoint(10, 5, 1.57, 12), Waypoint(0, 5, 3.14, 20)),
    )
)


def header(version: str) -> dict[str, object]:
    return {
        "header_id": 7,
        "timestamp": "2026-12-24T12:00:00.000Z",
        "version": version,
        "manufacturer": "acme",
        "serial_number": "agv-1",
    }


def wire(msg: msgspec.Struct) -> dict[str, Any]:
    out: dict[str, Any] = json.loads(msgspec.json.encode(msg))
    return out


@pytest.mark.parametrize("version", ["2.0.0", "2.1.0"])
def test_an_order_is_valid_against_the_official_schema(
    version: str, schemas: dict[str, Schemas]
) -> None:
    order = wire(build_order(header(version), "m-1", waypoints(PLAN), 4, "open", 1.8))
    assert schemas[version[:3]].errors("order", order) == []


def test_an_order_has_a_node_per_point_and_an_edge_per_leg() -> None:
    order = wire(build_order(header("2.0.0"), "m-1", waypoints(PLAN), 4, "open", 1.5, 3))
    nodes, edges = order["nodes"], order["edges"]
    assert (order["orderId"], order["orderUpdateId"], order["headerId"]) == ("m-1", 3, 7)
    assert [n["sequenceId"] for n in nodes] == [0, 2, 4, 6]
    assert [e["sequenceId"] for e in edges] == [1, 3, 5]
    assert all(n["released"] for n in nodes) and all(e["released"] for e in edges)
    points = [(n["nodePosition"]["x"], n["nodePosition"]["y"]) for n in nodes]
    assert points == [(0, 0), (10, 0), (10, 5), (0, 5)]
    assert {n["nodePosition"]["mapId"] for n in nodes} == {"open"}
    for i, e in enumerate(edges):
        assert (e["startNodeId"], e["endNodeId"]) == (nodes[i]["nodeId"], nodes[i + 1]["nodeId"])
        assert e["maxSpeed"] == 1.5
    assert nodes[2]["nodePosition"]["theta"] == pytest.approx(1.57)


@pytest.mark.parametrize("version", ["2.0.0", "2.1.0"])
def test_instant_actions_are_valid_against_the_official_schema(
    version: str, schemas: dict[str, Schemas]
) -> None:
    msg = wire(instant_actions(header(version), "a", "cancelOrder", "factsheetRequest"))
    assert schemas[version[:3]].errors("instantActions", msg) == []
    assert [a["actionType"] for a in msg["actions"]] == ["cancelOrder", "factsheetRequest"]
    assert len({a["actionId"] for a in msg["actions"]}) == 2
    # vda-5050-lib 1.4.0 reads 2.0's list under its first schema's name, instantActions
    assert ("instantActions" in msg) == version.startswith("2.0.")


def test_a_schema_refuses_what_it_should(schemas: dict[str, Schemas]) -> None:
    """The schemas are checked, not waved through."""
    order = wire(build_order(header("2.0.0"), "m-1", waypoints(PLAN), 4, "open", 1.8))
    del order["nodes"][1]["actions"]
    assert schemas["2.0"].errors("order", order) != []


def test_the_rest_of_a_route_is_an_order_from_where_the_vehicle_stands(
    schemas: dict[str, Schemas],
) -> None:
    order = wire(
        build_order(header("2.0.0"), "m-1-2", waypoints(PLAN, 1, Pose(3, 4, 0)), 3, "open", 1.8)
    )
    assert schemas["2.0"].errors("order", order) == []
    points = [(n["nodePosition"]["x"], n["nodePosition"]["y"]) for n in order["nodes"]]
    assert points == [(3, 4), (10, 5), (0, 5)]
    assert [n["sequenceId"] for n in order["nodes"]] == [0, 2, 4]


@pytest.mark.parametrize("version", ["2.0.0", "2.1.0"])
def test_a_base_short_of_the_route_and_its_update_stitched_at_its_last_node(
    version: str, schemas: dict[str, Schemas]
) -> None:
    """The base ends at a hold on the first leg, the rest is the horizon; the update
    begins at that hold, with its sequenceId, and releases the rest."""
    route = waypoints(PLAN)
    hold = Point(6.0, 0.0, None, 0, 6.0, hold=True)
    first = wire(build_order(header(version), "m-1", [route[0], hold, *route[1:]], 2, "open", 1.8))
    assert schemas[version[:3]].errors("order", first) == []
    assert [n["released"] for n in first["nodes"]] == [True, True, False, False, False]
    assert [e["released"] for e in first["edges"]] == [True, False, False, False]
    assert first["nodes"][1]["nodePosition"]["x"] == 6.0
    assert "theta" not in first["nodes"][1]["nodePosition"]
    update = wire(build_order(header(version), "m-1", [hold, *route[1:]], 4, "open", 1.8, 1, 2))
    assert schemas[version[:3]].errors("order", update) == []
    assert update["orderUpdateId"] == 1
    assert (update["nodes"][0]["nodeId"], update["nodes"][0]["sequenceId"]) == (
        first["nodes"][1]["nodeId"],
        first["nodes"][1]["sequenceId"],
    )
    assert [n["sequenceId"] for n in update["nodes"]] == [2, 4, 6, 8]
    assert [e["sequenceId"] for e in update["edges"]] == [3, 5, 7]
    assert all(n["released"] for n in update["nodes"])
    # the waypoints keep their ids from one update to the next
    assert [n["nodeId"] for n in update["nodes"][1:]] == [n["nodeId"] for n in first["nodes"][2:]]
    with pytest.raises(ValueError, match="released"):
        build_order(header(version), "m-1", route, 0, "open", 1.8)
