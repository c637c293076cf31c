"""A vehicle in the traffic rules, in process: its state in the shared world as a worker's
robot's, the rules deciding for it (never a refuge), and its base released only as far as
its traffic order lets it go, in order updates stitched at the base's last node."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
from collections.abc import Iterator, Sequence
from typing import Any

import pytest

from service.clock import ManualClock
from service.vda5050.bridge import VdaBridge
from service.vda5050.grants import LOOK_M, LOOK_STEP_M, MIN_STEP_M, extend, robot_state
from service.vda5050.ids import VehicleId
from service.vda5050.vehicle import RunningOrder, Vehicle
from service.workers.protocol import EventRec, Record, RobotStateRec, TrafficOrder
from sim.fabmap import load_map
from sim.params import SimConfig
from sim.planning import plan_mission
from sim.shared import RobotState, SharedWorld, robot_obstacle_id
from sim.traffic import Agent, Hold, RouteLeg, Traffic, TrafficParams, Yield
from sim.types import MissionSpec, Pose, Waypoint
from tests.sim.test_traffic import _head_on
from tests.vda5050.conftest import Schemas
from tests.vda5050.test_vehicle import RECORDED, at

P, Q = (50.0, 50.0), (90.0, 0.0)  # the paper map's narrow aisle
T0 = 100.0  # [s] world time the mission starts
HERE = (0, 0.0)  # the vehicle's place: at the start of the first leg
PLAN = plan_mission(MissionSpec(Pose(0, 0, 0), (Waypoint(10, 0, 0, 20), Waypoint(10, 5, 0, 12))))


def hold_yield(leg: int, s_m: float, x: float, y: float, kind: str = "head_on") -> Yield:
    return Yield("agv-1", "amr-1", Hold(leg, s_m, x, y), ((x, y), (x + 1, y)), kind, 0.0, 0.0, "w")


def running() -> tuple[Vehicle, RunningOrder]:
    v = Vehicle("agv-1", VehicleId("acme", "agv-1"), "open")
    o = RunningOrder.of_plan("m-1", PLAN, T0 + 32.0, T0, 1.8)
    v.started(o, Pose(0, 0, 0))
    return v, o


def test_a_base_grows_to_the_hold_and_never_back() -> None:
    _, o = running()
    assert [p.key for p in o.base] == [(0, 0.0)] and o.held
    assert extend(o, hold_yield(1, 6.0, 6.0, 0.0), HERE) == 0  # stitched at the start
    assert [(p.x, p.y, p.hold) for p in o.base] == [(0, 0, False), (6.0, 0.0, True)]
    assert [p.key for p in o.horizon()] == [(1, 0.0), (2, 0.0)]
    # a hold short of the base's end, or less than MIN_STEP_M beyond it: nothing
    assert extend(o, hold_yield(1, 4.0, 4.0, 0.0), HERE) is None
    assert extend(o, hold_yield(1, 6.0 + MIN_STEP_M / 2, 6.5, 0.0), HERE) is None
    # a hold on the next leg releases the waypoint between, then the hold
    assert extend(o, hold_yield(2, 2.0, 10.0, 2.0), HERE) == 1
    assert [p.key for p in o.base] == [(0, 0.0), (0, 6.0), (1, 0.0), (1, 2.0)]
    assert o.reached(4) == 1 and o.reached(6) == 1 and o.reached(2) == 0
    # lifted: the rest
    assert extend(o, None, HERE) == 3
    assert [p.key for p in o.base][-1] == (2, 0.0) and not o.held
    assert extend(o, None, HERE) is None


def test_a_base_goes_no_further_ahead_than_the_rules_look() -> None:
    """A long route without a hold: released LOOK_M ahead of the vehicle, then on as it
    drives, in steps of LOOK_STEP_M at least."""
    plan = plan_mission(MissionSpec(Pose(0, 0, 0), (Waypoint(100, 0, 0, 90),)))
    o = RunningOrder.of_plan("m-1", plan, T0 + 90.0, T0, 1.8)
    assert extend(o, None, (0, 0.0)) == 0
    assert [(p.x, p.hold) for p in o.base] == [(0.0, False), (LOOK_M, True)]
    assert o.held  # the rest is the horizon
    assert extend(o, None, (0, LOOK_STEP_M / 2)) is None
    assert extend(o, None, (0, LOOK_STEP_M)) == 1
    assert o.base[-1].x == pytest.approx(LOOK_M + LOOK_STEP_M)
    # a hold nearer than the look ahead ends the base there
    assert extend(o, hold_yield(1, 60.0, 60.0, 0.0), (0, 50.0)) == 2
    assert o.base[-1].x == 60.0
    # near the end: the rest
    assert extend(o, None, (0, 80.0)) == 3 and not o.held and o.base[-1].x == 100.0


def test_a_hold_at_a_waypoint_is_that_waypoint() -> None:
    _, o = running()
    assert extend(o, hold_yield(1, 10.0 - 0.01, 9.99, 0.0), HERE) == 0
    assert [(p.key, p.hold) for p in o.base] == [((0, 0.0), False), ((1, 0.0), False)]
    assert o.base[-1].theta == 0.0  # the waypoint's orientation


def test_the_vehicles_state_is_a_robots_in_the_shared_world() -> None:
    v, o = running()
    v.on_state(at(4.0, 0.0, 1.8, driving=True), T0 + 3.0)
    st = robot_state(v, T0 + 3.0)
    assert st is not None
    assert (st.x, st.y, st.speed_mps, st.t_s) == (4.0, 0.0, 1.8, T0 + 3.0)
    assert [(leg.index, leg.x0, leg.y0, leg.x1, leg.y1) for leg in st.route] == [
        (1, 0.0, 0.0, 10.0, 0.0),
        (2, 10.0, 0.0, 10.0, 5.0),
    ]
    assert st.s_m == pytest.approx(4.0)
    found = v.margin(T0 + 3.0)
    assert found is not None and st.margin_s == pytest.approx(found[0])
    assert not st.steerable and not st.yielding  # driving
    along = [a for a, _ in st.eta]
    times = [t for _, t in st.eta]
    assert along == pytest.approx([0.0, 6.0, 11.0])
    assert times == sorted(times) and times[1] > 6.0 / 1.8  # brakes to the node
    # its T_rem is the margin's: the last prediction is when it would be done
    assert found[0] == pytest.approx(o.deadline_s - (3.0 + times[-1]), abs=1e-9)

    # standing at its base's end with the horizon left: it yields
    v.on_state(at(0.0, 0.0, 0.0, driving=False), T0 + 4.0)
    st = robot_state(v, T0 + 4.0)
    assert st is not None and st.yielding and st.speed_mps == 0.0

    # its chassis is in a simulated robot's laser scene, and the rules see it as an agent
    world = SharedWorld(SimConfig().robot, 10.0)
    world.update(st)
    world.update(RobotState("amr-1", 3.0, 0.0, math.pi, 0.0, T0 + 4.0))
    assert [o.id for o in world.view("amr-1")] == [robot_obstacle_id("agv-1")]
    (agent,) = [a for a in world.agents() if a.id == "agv-1"]
    assert agent.route == st.route and agent.yielding and not agent.steerable


def test_without_a_mission_it_is_an_obstacle_with_no_route() -> None:
    v = Vehicle("agv-1", VehicleId("acme", "agv-1"), "open")
    assert robot_state(v, T0) is None  # it has not said where it is
    v.on_state(at(2.0, 1.0, 0.0, driving=False), T0)
    st = robot_state(v, T0)
    assert st is not None and st.route == () and st.margin_s is None and not st.steerable


def test_the_rules_never_send_a_vehicle_to_a_refuge() -> None:
    """A robot that stands, idle, on another's route in the open is sent aside (`clear`);
    a vehicle so standing is not: the rules find it no refuge, and the other waits."""
    fab = load_map("open")
    c = SimConfig()
    route = (RouteLeg(1, 2.0, 10.0, 18.0, 10.0),)
    mover = Agent("amr-1", 2.0, 10.0, route, 0.0, 30.0, 1.0)

    def order_of_idle(steerable: bool) -> Yield | None:
        traffic = Traffic(fab, c.robot, c.nav)
        idle = Agent("x", 8.0, 10.0, (), 0.0, None, 0.0, steerable=steerable)
        view = None
        for k in range(3):
            view = traffic.update([mover, idle], T0 + 0.5 * k)
        assert view is not None
        return view.yields.get("x")

    robot = order_of_idle(True)
    assert robot is not None and robot.kind == "clear"
    assert order_of_idle(False) is None


# --- the bridge ------------------------------------------------------------------------


class Link:
    def __init__(self) -> None:
        self.sent: list[tuple[str, dict[str, Any]]] = []

    def publish(self, topic: str, payload: bytes, qos: int = 0, retain: bool = False) -> None:
        self.sent.append((topic, json.loads(payload)))

    def orders(self) -> list[dict[str, Any]]:
        return [m for t, m in self.sent if t.endswith("/order")]


class Inner:
    """The workers' backend: keeps what the shared world sends it."""

    def __init__(self) -> None:
        self.shared: list[tuple[tuple[RobotState, ...], dict[str, TrafficOrder]]] = []

    def start(self, sink: object) -> None:
        pass

    def add_robot(self, robot_id: str, pose: Pose) -> int:
        return 0

    def share_world(self, states: tuple[RobotState, ...], orders: dict[str, TrafficOrder]) -> None:
        self.shared.append((states, dict(orders)))


class Sink:
    def __init__(self) -> None:
        self.records: list[Record] = []

    def on_records(self, worker: int, records: Sequence[Record]) -> None:
        self.records += records


@pytest.fixture
def bridged() -> Iterator[tuple[VdaBridge, Link, Inner, Sink, ManualClock]]:
    clock = ManualClock()
    loop = asyncio.new_event_loop()
    try:
        inner, link, sink = Inner(), Link(), Sink()
        bridge = VdaBridge(inner, clock, loop, "uagv", "open", 2.0)  # type: ignore[arg-type]
        bridge.outbox.link = link  # type: ignore[assignment]
        bridge.start(sink)  # type: ignore[arg-type]
        bridge.claim("agv-1", VehicleId("acme", "agv-1"))
        bridge.add_robot("agv-1", Pose(0, 0))
        yield bridge, link, inner, sink, clock
    finally:
        loop.close()


def _drain(bridge: VdaBridge) -> None:
    bridge.loop.call_soon(bridge.loop.stop)
    bridge.loop.run_forever()


def state_msg(**changes: Any) -> bytes:
    msg = dict(RECORDED["state_driving"])
    msg.update(
        headerId=changes.pop("headerId"),
        timestamp="2099-01-01T00:00:00.000Z",
        manufacturer="acme",
        serialNumber="agv-1",
    )
    msg.update(changes)
    return json.dumps(msg).encode()


def test_no_grant_no_entry_through_the_bridge(
    bridged: tuple[VdaBridge, Link, Inner, Sink, ManualClock], schemas: dict[str, Schemas]
) -> None:
    bridge, link, inner, sink, clock = bridged
    clock.advance(T0 - clock.now())
    # idle where it stands: in the shared world, with no route
    here = {"x": 0.0, "y": 0.0, "theta": 0.0, "mapId": "open", "positionInitialized": True}
    bridge.on_message(
        "uagv/v2/acme/agv-1/state",
        state_msg(headerId=1, orderId="", driving=False, agvPosition=here, nodeStates=[]),
    )
    (idle,) = [r.state for r in sink.records if isinstance(r, RobotStateRec)]
    assert idle.route == () and (idle.x, idle.y) == (0.0, 0.0)
    spec = MissionSpec(Pose(0, 0, 0), (Waypoint(10, 0, 0, 20), Waypoint(10, 5, 0, 12)))
    bridge.start_mission("agv-1", "m-1", spec, PLAN, T0 + 32.0, T0)
    _drain(bridge)
    (first,) = link.orders()
    assert first["orderUpdateId"] == 0
    assert [n["released"] for n in first["nodes"]] == [True, False, False]
    states = [r.state for r in sink.records if isinstance(r, RobotStateRec)]
    assert states and states[-1].route and states[-1].yielding and states[-1].t_s == T0

    def share(order: Yield | None, seen_s: float) -> None:
        bridge.share_world(tuple(states[-1:]), {"agv-1": TrafficOrder("agv-1", order, (), seen_s)})

    # a decision that has not seen the route releases nothing, nor does the vehicle's
    # order reach the workers
    share(None, T0 - 0.1)
    assert len(link.orders()) == 1
    assert inner.shared[-1][1] == {} and inner.shared[-1][0] == tuple(states[-1:])
    # held short of a stretch on the first leg: the base to the hold, the rest horizon
    share(hold_yield(1, 6.0, 6.0, 0.0), T0)
    update = link.orders()[-1]
    assert update["orderId"] == "m-1" and update["orderUpdateId"] == 1
    assert (update["nodes"][0]["nodeId"], update["nodes"][0]["sequenceId"]) == (
        first["nodes"][0]["nodeId"],
        0,
    )
    assert [(n["nodePosition"]["x"], n["released"]) for n in update["nodes"]] == [
        (0.0, True),
        (6.0, True),
        (10.0, False),
        (10.0, False),
    ]
    # the same hold again: nothing new
    share(hold_yield(1, 6.0, 6.0, 0.0), T0 + 0.5)
    assert len(link.orders()) == 2
    # lifted: the rest released, stitched at the hold's node
    share(None, T0 + 1.0)
    last = link.orders()[-1]
    assert last["orderUpdateId"] == 2
    assert (last["nodes"][0]["nodeId"], last["nodes"][0]["sequenceId"]) == (
        update["nodes"][1]["nodeId"],
        2,
    )
    assert [n["sequenceId"] for n in last["nodes"]] == [2, 4, 6]
    assert all(n["released"] for n in last["nodes"]) and all(e["released"] for e in last["edges"])
    for msg in link.orders():
        assert schemas["2.0"].errors("order", msg) == []
    sent = [r for r in sink.records if isinstance(r, EventRec) and r.kind == "order_sent"]
    assert [e.data["order_update_id"] for e in sent] == [0, 1, 2]
    assert [e.data["released_to"] for e in sent] == [[0.0, 0.0], [6.0, 0.0], [10.0, 5.0]]
    assert bridge.public("agv-1").order_update_id == 2  # type: ignore[union-attr]

    # the vehicle reports the hold's node (sequenceId 2): no leg is done yet; the next
    # waypoint (4) ends the first leg
    bridge.on_message(
        "uagv/v2/acme/agv-1/state",
        state_msg(headerId=2, orderId="m-1", orderUpdateId=2, lastNodeSequenceId=2),
    )
    assert bridge.by_robot["agv-1"].order.legs_done == 0  # type: ignore[union-attr]
    bridge.on_message(
        "uagv/v2/acme/agv-1/state",
        state_msg(headerId=3, orderId="m-1", orderUpdateId=2, lastNodeSequenceId=4),
    )
    assert bridge.by_robot["agv-1"].order.legs_done == 1  # type: ignore[union-attr]


def test_a_grant_a_vehicle_holds_is_never_taken_back() -> None:
    """As `tests/sim/test_traffic.py`'s grant taken back before entry for a smaller margin
    that would be late, with a vehicle as the holder: its base is released, so the aisle
    stays its own and the robot with the smaller margin waits."""
    for steerable, waits in ((True, {"a"}), (False, {"b"})):
        traffic = Traffic(load_map("paper"), params=TrafficParams(request_s=12.0))
        a, b = _head_on(60.0, 10.0)  # a, 10 s from the aisle, asks for it
        a = dataclasses.replace(a, steerable=steerable)
        view = traffic.update([a, Agent("b", b.x, b.y, still_since_s=0.0)], 0.0)
        assert view.waits() == {} and view.held["a"] > 64.0 / traffic.params.cell_m
        view = traffic.update([a, b], 0.5)  # b's mission comes
        assert set(view.waits()) == waits, steerable
