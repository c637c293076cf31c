"""A mission as a VDA 5050 order, and the instant actions ontime sends.

A node per point of the route (the start, then each waypoint), an edge per leg between
them: nodes take the even sequenceIds 0, 2, 4, ..., edges the odd ones between. The whole
route is released as the base.
"""

from __future__ import annotations

from service.vda5050.messages import (
    Action,
    InstantActions,
    NodePosition,
    Order,
    OrderEdge,
    OrderNode,
)
from sim.planning import MissionPlan
from sim.types import Pose

ALLOWED_DEVIATION_XY_M = 0.5  # [m] how near a node the vehicle must come to have reached it
ALLOWED_DEVIATION_THETA_RAD = 0.35  # [rad] the same for its orientation (20°)


def node_id(order_id: str, index: int) -> str:
    """The id of the order's `index`-th point (0: the start)."""
    return f"{order_id}-n{index}"


def edge_id(order_id: str, leg: int) -> str:
    """The id of the order's edge `leg` (1-based)."""
    return f"{order_id}-e{leg}"


def build_order(
    header: dict[str, object],
    order_id: str,
    plan: MissionPlan,
    map_id: str,
    max_speed_mps: float,
    order_update_id: int = 0,
    from_leg: int = 0,
    start: Pose | None = None,
) -> Order:
    """The order that drives `plan`'s legs in turn from leg `from_leg` (0-based; from
    `start` when given, else from that leg's start); each edge capped at `max_speed_mps`
    [m/s]. `header`: headerId, timestamp, version, manufacturer, serialNumber."""
    legs = plan.legs[from_leg:]
    first = start if start is not None else legs[0].start
    nodes = [
        OrderNode(
            node_id=node_id(order_id, 0),
            sequence_id=0,
            released=True,
            actions=(),
            node_position=NodePosition(
                x=first.x,
                y=first.y,
                map_id=map_id,
                allowed_deviation_xy=ALLOWED_DEVIATION_XY_M,
            ),
        )
    ]
    edges = []
    for k, leg in enumerate(legs, start=1):
        end = leg.end
        nodes.append(
            OrderNode(
                node_id=node_id(order_id, k),
                sequence_id=2 * k,
                released=True,
                actions=(),
                node_position=NodePosition(
                    x=end.x,
                    y=end.y,
                    theta=end.theta,
                    map_id=map_id,
                    allowed_deviation_xy=ALLOWED_DEVIATION_XY_M,
                    allowed_deviation_theta=ALLOWED_DEVIATION_THETA_RAD,
                ),
            )
        )
        edges.append(
            OrderEdge(
                edge_id=edge_id(order_id, k),
                sequence_id=2 * k - 1,
                released=True,
                start_node_id=node_id(order_id, k - 1),
                end_node_id=node_id(order_id, k),
                actions=(),
                max_speed=max_speed_mps,
            )
        )
    return Order(
        **header,  # type: ignore[arg-type]
        order_id=order_id,
        order_update_id=order_update_id,
        nodes=tuple(nodes),
        edges=tuple(edges),
    )


def instant_actions(header: dict[str, object], action_id: str, *types: str) -> InstantActions:
    """Instant actions of `types` (e.g. cancelOrder, factsheetRequest), numbered from
    `action_id`. To a 2.0 vehicle they go under both names the 2.0 schemas have given the
    list (`actions`, and `instantActions` before the 2023 revision)."""
    actions = tuple(
        Action(action_type=t, action_id=f"{action_id}-{i}", blocking_type="NONE")
        for i, t in enumerate(types)
    )
    legacy = str(header.get("version", "")).startswith("2.0.")
    return InstantActions(
        **header,  # type: ignore[arg-type]
        actions=actions,
        instant_actions=actions if legacy else None,
    )
