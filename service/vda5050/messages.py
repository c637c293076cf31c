"""The VDA 5050 messages ontime reads and writes, typed once (versions 2.0 and 2.1).

Field names are the standard's camelCase on the wire (`rename="camel"`), snake_case here.
Inbound structs hold the fields ontime uses; the others are tolerated and dropped. Outbound
structs omit what is unset, as the schemas want optional fields absent rather than null.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

import msgspec

Timestamp = Annotated[datetime, msgspec.Meta(tz=True)]  # ISO 8601, UTC ("...Z")
ConnectionState = Literal["ONLINE", "OFFLINE", "CONNECTIONBROKEN"]
ErrorLevel = Literal["WARNING", "FATAL"]
BlockingType = Literal["NONE", "SOFT", "HARD"]
INBOUND_TOPICS = ("state", "visualization", "connection", "factsheet")


class _In(msgspec.Struct, rename="camel", frozen=True):
    pass


class Header(_In, frozen=True):
    """The header every message carries; `header_id` counts per topic."""

    header_id: int
    timestamp: Timestamp
    version: str  # [Major].[Minor].[Patch], e.g. 2.0.0
    manufacturer: str
    serial_number: str


class AgvPosition(_In, frozen=True):
    x: float  # [m] in the map's frame
    y: float  # [m]
    theta: float  # [rad]
    map_id: str
    position_initialized: bool = True
    deviation_range: float | None = None  # [m]


class VehicleVelocity(_In, frozen=True):
    """The vehicle's velocity in its own frame (x ahead, y to the left), as the standard
    says; each component optional."""

    vx: float | None = None  # [m/s]
    vy: float | None = None  # [m/s]
    omega: float | None = None  # [rad/s]


class NodeState(_In, frozen=True):
    node_id: str
    sequence_id: int
    released: bool


class EdgeState(_In, frozen=True):
    edge_id: str
    sequence_id: int
    released: bool


class VehicleError(_In, frozen=True):
    error_type: str
    error_level: ErrorLevel
    error_description: str | None = None


class ActionState(_In, frozen=True):
    action_id: str
    action_status: str  # WAITING, INITIALIZING, RUNNING, PAUSED, FINISHED, FAILED
    action_type: str | None = None


class State(Header, frozen=True):
    order_id: str
    order_update_id: int
    last_node_id: str
    last_node_sequence_id: int
    driving: bool
    node_states: tuple[NodeState, ...] = ()
    edge_states: tuple[EdgeState, ...] = ()
    action_states: tuple[ActionState, ...] = ()
    errors: tuple[VehicleError, ...] = ()
    agv_position: AgvPosition | None = None
    velocity: VehicleVelocity | None = None
    paused: bool | None = None
    operating_mode: str | None = None


class Visualization(Header, frozen=True):
    agv_position: AgvPosition | None = None
    velocity: VehicleVelocity | None = None


class Connection(Header, frozen=True):
    connection_state: ConnectionState


class PhysicalParameters(_In, frozen=True):
    speed_max: float  # [m/s]
    acceleration_max: float  # [m/s²]
    deceleration_max: float  # [m/s²]
    speed_min: float | None = None  # [m/s]
    width: float | None = None  # [m]
    length: float | None = None  # [m]


class Timing(_In, frozen=True):
    min_state_interval: float | None = None  # [s]
    default_state_interval: float | None = None  # [s] a state at least this often
    visualization_interval: float | None = None  # [s]


class ProtocolLimits(_In, frozen=True):
    timing: Timing | None = None


class Factsheet(Header, frozen=True):
    physical_parameters: PhysicalParameters | None = None
    protocol_limits: ProtocolLimits | None = None


Inbound = State | Visualization | Connection | Factsheet
INBOUND_TYPES: dict[str, type[Inbound]] = {
    "state": State,
    "visualization": Visualization,
    "connection": Connection,
    "factsheet": Factsheet,
}


# --- outbound: ontime -> vehicle ------------------------------------------------------


class _Out(msgspec.Struct, rename="camel", omit_defaults=True, frozen=True):
    pass


class ActionParameter(_Out, frozen=True):
    key: str
    value: str | float | bool


class Action(_Out, frozen=True):
    action_type: str
    action_id: str
    blocking_type: BlockingType
    action_parameters: tuple[ActionParameter, ...] = ()


class NodePosition(_Out, frozen=True):
    x: float  # [m]
    y: float  # [m]
    map_id: str
    theta: float | None = None  # [rad] None: any orientation
    allowed_deviation_xy: float | None = None  # [m]
    allowed_deviation_theta: float | None = None  # [rad]


class OrderNode(_Out, frozen=True):
    node_id: str
    sequence_id: int  # even: 0, 2, 4, ...
    released: bool
    actions: tuple[Action, ...]  # required by the schema, even when empty
    node_position: NodePosition | None = None


class OrderEdge(_Out, frozen=True):
    edge_id: str
    sequence_id: int  # odd: between its two nodes
    released: bool
    start_node_id: str
    end_node_id: str
    actions: tuple[Action, ...]  # required by the schema, even when empty
    max_speed: float | None = None  # [m/s]


class OutHeader(_Out, frozen=True):
    header_id: int
    timestamp: str  # ISO 8601 UTC, e.g. 2026-12-24T12:00:00.000Z
    version: str
    manufacturer: str
    serial_number: str


class Order(OutHeader, frozen=True):
    order_id: str
    order_update_id: int
    nodes: tuple[OrderNode, ...]
    edges: tuple[OrderEdge, ...]


class InstantActions(OutHeader, frozen=True):
    actions: tuple[Action, ...]
    # the same actions under the name of VDA 5050 2.0.0's first JSON schema (`actions` since
    # its 2023 revision and in 2.1): sent to 2.0 vehicles, which may read either
    instant_actions: tuple[Action, ...] | None = None


Outbound = Order | InstantActions
