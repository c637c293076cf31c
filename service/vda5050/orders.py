"""A mission as a VDA 5050 order, and the instant actions ontime sends.

A node per point of the route (the start, each waypoint, and a point where the traffic
rules hold the vehicle short of a stretch it does not hold, or as far ahead as they look),
an edge between each two:
nodes take the even sequenceIds 0, 2, 4, ..., edges the odd ones between. The nodes as far
as the vehicle's traffic grant reaches are the base (`released`), the rest the horizon; an
order update starts at the last node of the base before it (VDA 5050 2.0, section 6.6).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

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


@dataclass(frozen=True, slots=True)
class Point:
    """A node of an order: where it is, and how far along the mission it lies."""

    x: float  # [m] world frame
    y: float  # [m]
    theta: float | None  # [rad] a waypoint's orientation; None: any (a point on the way)
    legs_done: int  # the mission's legs completed once the vehicle stands here
    s_m: float = 0.0  # [m] along the mission's next leg (index `legs_done`, 0-based)
    hold: bool = False  # a point on the way (a hold, or as far as the rules look)

    @property
    def key(self) -> tuple[int, float]:
        """Its place along the route: later points have larger keys."""
        return self.legs_done, self.s_m


def waypoints(plan: MissionPlan, from_leg: int = 0, start: Pose | None = None) -> list[Point]:
    """The points of `plan` from leg `from_leg` (0-based) on: its start (`start` when
    given, else that leg's start), then each leg's end."""
    legs = plan.legs[from_leg:]
    first = start if start is not None else legs[0].start
    out = [Point(first.x, first.y, None, from_leg)]
    for k, leg in enumerate(legs, start=from_leg + 1):
        out.append(Point(leg.end.x, leg.end.y, leg.end.theta, k))
    return out


def node_id(order_id: str, point: Point, sequence_id: int) -> str:
    """A node's id: a waypoint's by the mission's legs done there (0: the start), a hold's
    by its sequenceId."""
    if point.hold:
        return f"{order_id}-h{sequence_id}"
    return f"{order_id}-n{point.legs_done}"


def edge_id(order_id: str, sequence_id: int) -> str:
    """An edge's id, by its sequenceId."""
    return f"{order_id}-e{sequence_id}"


def build_order(
    header: dict[str, object],
    order_id: str,
    points: Sequence[Point],
    released: int,
    map_id: str,
    max_speed_mps: float,
    order_update_id: int = 0,
    first_sequence_id: int = 0,
) -> Order:
    """The order through `points` in turn, the first `released` of them (at least one)
    and the edges between them the base, the rest the horizon; sequenceIds from
    `first_sequence_id` (even: an update's first node is the last base node before it);
    each edge capped at `max_speed_mps` [m/s]. `header`: headerId, timestamp, version,
    manufacturer, serialNumber."""
    if not 1 <= released <= len(points):
        raise ValueError(f"released must be within 1..{len(points)}, not {released}")
    nodes: list[OrderNode] = []
    edges: list[OrderEdge] = []
    for i, p in enumerate(points):
        seq = first_sequence_id + 2 * i
        waypoint = p.theta is not None
        nodes.append(
            OrderNode(
                node_id=node_id(order_id, p, seq),
                sequence_id=seq,
                released=i < released,
                actions=(),
                node_position=NodePosition(
                    x=p.x,
                    y=p.y,
                    theta=p.theta,
                    map_id=map_id,
                    allowed_deviation_xy=ALLOWED_DEVIATION_XY_M,
                    allowed_deviation_theta=ALLOWED_DEVIATION_THETA_RAD if waypoint else None,
                ),
            )
        )
        if i:
            edges.append(
                OrderEdge(
                    edge_id=edge_id(order_id, seq - 1),
                    sequence_id=seq - 1,
                    released=i < released,
                    start_node_id=nodes[i - 1].node_id,
                    end_node_id=nodes[i].node_id,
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
