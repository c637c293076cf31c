"""Several robots in one world (sim/fleetrun.py): they see each other, yield by margin, and
every delay names its cause. The full physics: model, controller, sensors, lasers."""

from __future__ import annotations

import math

import pytest

from sim.fabmap import load_map
from sim.fleetrun import (
    PROGRESS_M,
    FleetMission,
    FleetResult,
    FleetRobot,
    FleetSpec,
    Progress,
    random_fleet,
    simulate_fleet,
)
from sim.shared import RobotState
from sim.traffic import RouteLeg, TrafficParams
from sim.types import Pose, Waypoint

PAPER = load_map("paper")
OPEN = load_map("open")
P, Q = (50.0, 50.0), (90.0, 0.0)  # the narrow aisle of the paper map (scenario 2 waits in it)


def _mission(rid: str, points: list[tuple[float, float]], durations: list[float]) -> FleetMission:
    return FleetMission(
        rid, tuple(Waypoint(x, y, 0.0, d) for (x, y), d in zip(points, durations, strict=True))
    )


def _yielders(result: FleetResult) -> list[str]:
    return [rid for rid, o in result.robots.items() if "yielding" in o.timeline["mode"]]


def _causes_sum_to_lateness(result: FleetResult) -> None:
    for o in result.robots.values():
        for m in o.missions:
            if m["status"] != "completed":
                continue
            shares = sum(d["lateness_share_s"] for d in m["delays"])
            assert shares == pytest.approx(m["final_lateness_s"], abs=0.002), m


@pytest.fixture(scope="module")
def head_on() -> FleetResult:
    """a and b meet head-on in the narrow aisle; b has the smaller margin."""
    spec = FleetSpec(
        robots=(FleetRobot("a", Pose(50, 56, 0)), FleetRobot("b", Pose(96, -1, 0))),
        missions=(
            _mission("a", [P, Q, (90, -8)], [15, 85, 15]),
            _mission("b", [Q, P, (44, 56)], [15, 70, 15]),
        ),
    )
    return simulate_fleet(spec, PAPER)


def test_head_on_in_the_narrow_aisle_one_yields_and_both_complete(head_on: FleetResult) -> None:
    r = head_on
    assert [m["status"] for o in r.robots.values() for m in o.missions] == ["completed"] * 2
    assert r.collisions == [] and r.deadlocks == []
    assert r.min_clearance_m > 0.0
    assert _yielders(r) == ["a"]  # the larger margin waits
    a = r.robots["a"]
    causes = {d["cause"] for d in a.delays}
    assert causes == {"robot:b"}
    assert r.robots["b"].delays == [] or all(d["delay_s"] < 0.5 for d in r.robots["b"].delays)
    _causes_sum_to_lateness(r)


def test_the_yield_waits_before_the_aisle_and_its_margin_is_honest(head_on: FleetResult) -> None:
    a = head_on.robots["a"]
    tl = a.timeline
    held = [i for i, m in enumerate(tl["mode"]) if m == "yielding"]
    # it waited on its first leg, short of the aisle's mouth at (50, 50)
    assert min(tl["y"][i] for i in held) > P[1] + 1.0
    # once the yield was over, -margin is its final lateness
    after = held[-1] + 1
    lateness = a.missions[0]["final_lateness_s"]
    margins = [m for m in tl["margin_s"][after:] if m is not None]
    assert lateness > 0.0
    assert -margins[0] == pytest.approx(lateness, abs=0.5)


def test_crossing_on_the_open_map() -> None:
    spec = FleetSpec(
        robots=(FleetRobot("a", Pose(10, 30, 0)), FleetRobot("b", Pose(30, 10, 0))),
        missions=(
            _mission("a", [(50, 30)], [45]),
            _mission("b", [(30, 50)], [48]),  # both reach the crossing after about 20 s
        ),
    )
    r = simulate_fleet(spec, OPEN)
    assert [m["status"] for o in r.robots.values() for m in o.missions] == ["completed"] * 2
    assert r.collisions == [] and r.deadlocks == []
    assert r.min_robot_gap_m >= TrafficParams().field_m
    assert _yielders(r) == ["b"]  # the larger margin holds short of the crossing
    assert {d["cause"] for d in r.robots["b"].delays} == {"robot:a"}
    _causes_sum_to_lateness(r)


def test_twenty_robots_for_ten_minutes_on_the_paper_map() -> None:
    spec = random_fleet(PAPER, 20, seed=7, missions_each=4)
    r = simulate_fleet(spec, PAPER, max_s=600.0)
    assert r.collisions == []
    assert [d for d in r.deadlocks if not d["broken"]] == []
    assert r.min_robot_gap_m >= TrafficParams().field_m
    ended = [m for o in r.robots.values() for m in o.missions]
    assert ended
    for m in ended:
        assert m["status"] in ("completed", "unfinished"), m
    _causes_sum_to_lateness(r)


def _all_done_and_apart(r: FleetResult) -> None:
    assert [m["status"] for o in r.robots.values() for m in o.missions] == ["completed"] * sum(
        len(o.missions) for o in r.robots.values()
    )
    assert r.collisions == []
    assert [d for d in r.deadlocks if not d["broken"]] == []
    assert r.min_robot_gap_m >= TrafficParams().field_m


def test_two_robots_swapping_ends_of_the_narrow_aisle() -> None:
    """Each one's goal is where the other stands: one steps aside into a refuge."""
    spec = FleetSpec(
        robots=(FleetRobot("a", Pose(*P, 0)), FleetRobot("b", Pose(*Q, 0))),
        missions=(_mission("a", [Q], [60]), _mission("b", [P], [60])),
    )
    r = simulate_fleet(spec, PAPER, max_s=600.0)
    _all_done_and_apart(r)
    assert "yielding" in r.robots["b"].timeline["mode"]  # ties go by id: b makes room
    assert {d["cause"] for d in r.robots["b"].delays} == {"robot:a"}
    _causes_sum_to_lateness(r)


@pytest.mark.parametrize(
    "placed",
    [
        # two face to face, 16 m apart inside the aisle, each bound through the other
        (("a", (60.0, 37.5), [Q, (97, -1)]), ("b", (70.0, 25.0), [P, (47.5, 53.1)])),
        # two one way, one the other: the one behind the pair backs out past it
        (
            ("a", (58.0, 40.0), [Q, (104, 0.2)]),
            ("b", (66.0, 30.0), [Q, (97, -1)]),
            ("c", (78.0, 15.0), [P, (47.5, 53.1)]),
        ),
    ],
    ids=["two", "three"],
)
def test_robots_placed_inside_the_narrow_aisle_face_to_face_back_out_and_pass(
    placed: tuple[tuple[str, tuple[float, float], list[tuple[float, float]]], ...],
) -> None:
    """Robots put down inside the narrow aisle (no room to pass, no refuge beside them),
    sent through each other: one backs out of the aisle on the line it stands on to a spot
    past the mouth behind it, off the others' routes, waits there and goes back in once
    the way is clear. (Before, they never moved: a ring of waits with no refuge.)"""
    robots = tuple(FleetRobot(rid, Pose(*at, 0)) for rid, at, _ in placed)
    missions = tuple(
        _mission(rid, goals, [max(6.0, math.dist(at, goals[0]) * 1.3 + 4), 20])
        for rid, at, goals in placed
    )
    r = simulate_fleet(FleetSpec(robots, missions), PAPER, max_s=400.0)
    _all_done_and_apart(r)
    _causes_sum_to_lateness(r)


def test_two_robots_swapping_ends_of_a_corridor_on_open_floor() -> None:
    """30 m apart in the corridor south-east of the aisle, each bound for the other's start:
    one makes room in a refuge; once the other has arrived and stands idle on its goal, the
    one in the refuge comes back onto its route where the way is clear (the idle robot is
    not sent across its way back)."""
    a, b = (94.5, -1.13), (124.33, -0.29)
    spec = FleetSpec(
        robots=(FleetRobot("a", Pose(*a, 0)), FleetRobot("b", Pose(*b, 0))),
        missions=(_mission("a", [b], [40]), _mission("b", [a], [40])),
    )
    r = simulate_fleet(spec, PAPER, max_s=300.0)
    _all_done_and_apart(r)
    _causes_sum_to_lateness(r)


def _platoon_against_oncoming() -> FleetSpec:
    """Three robots one behind the other from the aisle's north-west mouth to Q and on east,
    two from beyond its south-east end to Q and through it to P."""
    return FleetSpec(
        robots=(
            FleetRobot("p1", Pose(*P, 0)),
            FleetRobot("p2", Pose(47.5, 53.1, 0)),
            FleetRobot("p3", Pose(45.0, 56.25, 0)),
            FleetRobot("o1", Pose(90, -8, 0)),
            FleetRobot("o2", Pose(97, -1, 0)),
        ),
        missions=(
            *(_mission(p, [Q, (150, 1)], [60, 60]) for p in ("p1", "p2", "p3")),
            _mission("o1", [Q, P], [10, 60]),
            _mission("o2", [Q, P], [10, 60]),
        ),
    )


def test_a_platoon_meets_oncoming_robots_in_the_narrow_aisle() -> None:
    """Three robots one behind the other through the aisle, two coming the other way: the
    aisle is served one direction at a time, the three as one platoon."""
    r = simulate_fleet(_platoon_against_oncoming(), PAPER, max_s=900.0)
    _all_done_and_apart(r)
    # the platoon goes first (the smaller margins), the oncoming two wait at the mouth;
    # their routes merge at Q, where one may wait a moment for the other
    platoon = {"robot:p1", "robot:p2", "robot:p3"}
    for o in ("o1", "o2"):
        delays = r.robots[o].delays
        assert {d["cause"] for d in delays} <= platoon | {"robot:o1", "robot:o2"} - {f"robot:{o}"}
        by_platoon = sum(d["delay_s"] for d in delays if d["cause"] in platoon)
        assert by_platoon >= 0.9 * sum(d["delay_s"] for d in delays) > 0.0
    _causes_sum_to_lateness(r)


def test_the_platoon_and_the_oncoming_go_in_the_best_order(monkeypatch: pytest.MonkeyPatch) -> None:
    """The case above, its total lateness under the rules against each order of the two
    platoons forced (the one group before the other, whatever the margins): within 15 %
    of the better order."""
    from sim.traffic import Agent

    spec = _platoon_against_oncoming()

    def total() -> float:
        r = simulate_fleet(spec, PAPER, max_s=900.0)
        _all_done_and_apart(r)
        return sum(m["final_lateness_s"] for o in r.robots.values() for m in o.missions)

    rules = total()
    by_margin = Agent.priority
    orders = {}
    for first in ("p", "o"):
        monkeypatch.setattr(
            Agent, "priority", lambda a, f=first: (0 if a.id[0] == f else 1, *by_margin(a))
        )
        orders[first] = total()
    assert rules <= 1.15 * min(orders.values()), (rules, orders)


@pytest.mark.parametrize(("appears_s", "stays_s"), [(25.0, 28.0), (10.0, 60.0)])
def test_a_platoon_splits_at_the_far_mouth_in_its_order(appears_s: float, stays_s: float) -> None:
    """Three robots one behind the other through the aisle; the middle one turns south at
    its far end (the crossing at Q), the others go on east. The first waits in the aisle
    for an obstacle. The middle one must not take the crossing first: it cannot get there
    before the one in front of it, whatever the margins (it did, and the three stood in the
    aisle for good; the served demo jammed this way)."""
    from sim.types import Disturbance

    obstacle = Disturbance(
        at_s=appears_s, width_m=0.8, depth_m=0.8, lifetime_s=stays_s, ahead_m=3.0
    )
    spec = FleetSpec(
        robots=(
            FleetRobot("lead", Pose(*P, 0)),
            FleetRobot("turns", Pose(47.5, 53.1, 0)),
            FleetRobot("tail", Pose(45.0, 56.25, 0)),
        ),
        missions=(
            FleetMission(
                "lead",
                (Waypoint(*Q, 0.0, 60), Waypoint(150, 1, 0.0, 60)),
                disturbances=(obstacle,),
            ),
            _mission("turns", [Q, (90, -8)], [60, 20]),
            _mission("tail", [Q, (150, 1)], [60, 60]),
        ),
    )
    r = simulate_fleet(spec, PAPER, max_s=600.0)
    _all_done_and_apart(r)
    assert r.deadlocks == []  # none found: the rules kept them moving, not the detector
    assert {d["cause"] for d in r.robots["turns"].delays} <= {"robot:lead"}
    _causes_sum_to_lateness(r)


def test_streams_through_the_aisle_whose_goals_stand_in_each_others_way() -> None:
    """Two robots from each end through the aisle and back; one of them first goes to where
    another starts (and is back there when it leaves again), one meets an obstacle. A robot
    arrives on its goal while another comes back from a refuge onto that spot's route: it
    makes room (to the end: it was told once and the other drove round it into its way
    aside), and the other waits aside while no way back is clear (it drove back onto a
    robot standing on its route's start)."""
    from sim.types import Disturbance

    far_w, far_e = (45.0, 56.25), (118.0, 0.5)
    spec = FleetSpec(
        robots=(
            FleetRobot("r0", Pose(*far_w, 0)),
            FleetRobot("r1", Pose(50, 60, 0)),
            FleetRobot("r2", Pose(111, 0.4, 0)),
            FleetRobot("r3", Pose(*far_e, 0)),
        ),
        missions=(
            FleetMission(
                "r0",
                (Waypoint(*P, 0.0, 13.9), Waypoint(*Q, 0.0, 81.3), Waypoint(90, -4, 0.0, 10.5)),
                disturbances=(
                    Disturbance(at_s=17.9, width_m=0.8, depth_m=0.8, lifetime_s=59.8, ahead_m=3.0),
                ),
            ),
            _mission("r0", [Q, P, far_w], [9.7, 107.6, 15.5]),
            _mission("r1", [P, Q, far_e], [20.3, 88.3, 39.7]),
            _mission("r1", [Q, P, (50, 60)], [43.1, 81.3, 19.9]),
            FleetMission(
                "r2",
                (Waypoint(*Q, 0.0, 37.2), Waypoint(*P, 0.0, 99.8), Waypoint(47.5, 53.1, 0.0, 9.4)),
                disturbances=(
                    Disturbance(at_s=52.6, width_m=0.8, depth_m=0.8, lifetime_s=31.0, ahead_m=3.0),
                ),
            ),
            _mission("r2", [P, Q, (111, 0.4)], [10.2, 109.0, 36.7]),
            _mission("r3", [Q, P, (47, 58)], [43.1, 106.5, 16.2]),
            _mission("r3", [P, Q, far_e], [18.0, 84.0, 39.5]),
        ),
    )
    r = simulate_fleet(spec, PAPER, max_s=900.0)
    _all_done_and_apart(r)


def test_an_order_to_make_room_never_steers_a_robot_on_a_mission() -> None:
    """An idle robot told to make room starts for its refuge; its mission then starts (the
    order was decided before): the robot drives its mission's first leg, not to the refuge,
    and an order decided for where it stood before it was moved is not followed."""
    from sim.robot import RobotSim
    from sim.scenarios import paper_mission
    from sim.traffic import Hold, Yield

    def clear(at: tuple[float, float], spot: tuple[float, float]) -> Yield:
        return Yield("r", "x", Hold(0, 0.0, *at), (at, spot), "clear", 0.0, 0.0, "room", spot)

    robot = RobotSim(Pose(0, 0, 0), PAPER)
    robot.set_traffic(clear((0.0, 0.0), (0.0, -2.0)))
    for k in range(40):
        robot.step([], k * 0.01)
    robot.start_mission(paper_mission(2), "m")
    for k in range(1500):
        robot.step([], k * 0.01)
    x, y = robot.true_state()[:2]
    assert x > 5.0 and abs(x - y) < 0.3  # on the first leg, along x = y

    idle = RobotSim(Pose(0, 0, 0), PAPER)
    idle.set_traffic(clear((150.0, 1.0), (150.0, -1.0)))  # for its place before a reset
    for k in range(200):
        idle.step([], k * 0.01)
    assert abs(idle.true_state()[0]) < 0.05 and abs(idle.true_state()[1]) < 0.05


def test_a_scripted_obstacle_touches_only_the_robot_that_meets_it() -> None:
    """A mission's scripted obstacle is there for its robot alone (the others' lasers do
    not see it): another robot driving where it stands is no collision, its own is."""
    from sim.shared import least_clearance
    from sim.types import Rect

    feet = {
        "a": Rect(10.0, 10.0, 1.0, 0.6, 0.0, "robot", "a"),
        "b": Rect(20.0, 10.0, 1.0, 0.6, 0.0, "robot", "b"),
    }
    on_b = Rect(20.2, 10.0, 0.8, 0.8, 0.0, "obstacle", "disturbance 0")
    fixtures = OPEN.rects
    _, touch = least_clearance(feet, fixtures, [on_b], 5.0, ["a"])
    assert touch == []
    _, touch = least_clearance(feet, fixtures, [on_b], 5.0, ["b"])
    assert touch == [("b", "disturbance 0")]
    _, touch = least_clearance(feet, fixtures, [on_b], 5.0)
    assert touch == [("b", "disturbance 0")]


def _stream_against(shuttle: tuple[float, float]) -> FleetSpec:
    """Three robots one after another towards the aisle from the south-west, each to wait
    in it for an obstacle (10, 25 and 50 s: the demo's scenarios), and one robot through
    it the other way, starting at `shuttle` (the demo's shuttle)."""
    import math

    from sim.types import Disturbance

    starts = [(40.0, 40.0), (18.0, 18.0), (-4.0, -4.0)]
    missions = []
    for i, (start, stays) in enumerate(zip(starts, (10.0, 25.0, 50.0), strict=True)):
        to_p = math.dist(start, P)
        obstacle = Disturbance(
            at_s=0.0, width_m=0.8, depth_m=0.8, lifetime_s=stays, ahead_m=3.0, at_m=to_p + 20.0
        )
        missions.append(
            FleetMission(
                f"s{i}",
                (Waypoint(*P, 0.0, to_p + 4), Waypoint(*Q, 0.0, 60), Waypoint(150, 1, 0.0, 55)),
                disturbances=(obstacle,),
            )
        )
    missions.append(_mission("sh", [Q, P, (50, 57)], [math.dist(shuttle, Q) + 6, 60, 10]))
    return FleetSpec(
        robots=(
            *(FleetRobot(f"s{i}", Pose(*s, math.pi / 4)) for i, s in enumerate(starts)),
            FleetRobot("sh", Pose(*shuttle, math.pi / 2)),
        ),
        missions=tuple(missions),
    )


def test_a_grant_is_not_taken_back_from_a_robot_inside_the_aisle() -> None:
    """The shuttle enters the aisle first; the robots coming the other way, with smaller
    margins, must wait at its mouth. A grant was taken back from the shuttle half way
    through (it could still stop short of the far mouth, where they stood): it stood in
    the aisle, they at its mouth, and none of them ever arrived."""
    r = simulate_fleet(_stream_against((90.0, -8.0)), PAPER, max_s=900.0)
    _all_done_and_apart(r)
    assert r.robots["sh"].missions[0]["final_lateness_s"] == 0.0
    _causes_sum_to_lateness(r)


def _first_at(r: FleetResult, rid: str, xy: tuple[float, float], within_m: float = 1.0) -> float:
    """[s] when robot `rid` first comes within `within_m` of `xy`."""
    tl = r.robots[rid].timeline
    for t, x, y in zip(tl["t_s"], tl["x"], tl["y"], strict=True):
        if math.dist((x, y), xy) <= within_m:
            return float(t)
    raise AssertionError(f"{rid} never came within {within_m} m of {xy}")


def test_a_stream_through_the_aisle_does_not_keep_the_other_way_waiting() -> None:
    """The shuttle reaches the aisle's south-east mouth while the first of the three robots
    coming the other way is in it; the second and the third, with smaller margins, each
    reach the far mouth while the one before them is still in the aisle. Each held the
    stretch behind it, and "no overtaking" spared robots that hold cells: the shuttle, which
    had waited `starve_s` long before the third came, stood at the mouth until all three
    were through (140 s). A robot that has starved is not overtaken by one it does not wait
    for: the third waits for the shuttle."""
    r = simulate_fleet(_stream_against((120.0, 0.6)), PAPER, max_s=900.0)
    _all_done_and_apart(r)
    assert _first_at(r, "sh", P) < _first_at(r, "s2", P)
    assert "robot:sh" in {d["cause"] for d in r.robots["s2"].delays}
    _causes_sum_to_lateness(r)


def test_getting_on_is_progress_along_the_route_not_moving() -> None:
    """The offline stall check: a robot shuttling between a refuge and its route moves and
    never gets on; a leg further, a mission further or half a metre further along a leg
    than ever before in the mission does."""
    leg = RouteLeg(1, 0.0, 0.0, 10.0, 0.0)
    two = (leg, RouteLeg(2, 10.0, 0.0, 10.0, 10.0))

    def at(s_m: float, route: tuple[RouteLeg, ...] = two, y: float = 0.0) -> RobotState:
        return RobotState("a", s_m, y, 0.0, 1.0, 0.0, route=route, s_m=s_m)

    p = Progress()
    assert p.got_on({"a": at(2.0)}, {"a": 1})  # first seen
    assert not p.got_on({"a": at(2.3)}, {"a": 1})  # less than PROGRESS_M further
    assert p.got_on({"a": at(2.0 + PROGRESS_M + 0.1)}, {"a": 1})
    for _ in range(5):  # to a refuge beside the route and back, again and again
        assert not p.got_on({"a": at(2.0, y=1.5)}, {"a": 1})
        assert not p.got_on({"a": at(2.6)}, {"a": 1})
    assert p.got_on({"a": at(0.0, route=two[1:])}, {"a": 1})  # a leg further
    assert not p.got_on({"a": at(0.2, route=two[1:])}, {"a": 1})
    assert p.got_on({"a": at(0.0)}, {"a": 2})  # its next mission
