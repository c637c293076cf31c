"""The right-of-way rules on routes alone (sim/traffic.py), without the robots' physics."""

from __future__ import annotations

from dataclasses import replace

import pytest

from sim.fabmap import load_map
from sim.traffic import Agent, RouteLeg, Traffic, TrafficParams

PAPER = load_map("paper")
OPEN = load_map("open")
P, Q = (
    (50.0, 50.0),
    (90.0, 0.0),
)  # the ends of the paper map's narrow aisle (scenario 2 waits in it)


def _agent(
    rid: str, points: list[tuple[float, float]], margin: float | None, **kw: object
) -> Agent:
    legs = tuple(RouteLeg(i + 1, *points[i], *points[i + 1]) for i in range(len(points) - 1))
    return Agent(rid, points[0][0], points[0][1], legs, 0.0, margin, **kw)  # type: ignore[arg-type]


def _head_on(margin_a: float, margin_b: float) -> tuple[Agent, Agent]:
    a = _agent("a", [(50, 56), P, Q, (90, -8)], margin_a)
    b = _agent("b", [(96, -1), Q, P, (44, 56)], margin_b)
    return a, b


def test_head_on_in_the_narrow_aisle_the_larger_margin_waits_before_the_aisle() -> None:
    traffic = Traffic(PAPER)
    a, b = _head_on(20.0, 10.0)
    view = traffic.update([a, b], 0.0)
    assert set(view.yields) == {"a"}
    y = view.yields["a"]
    assert y.for_robot == "b" and y.kind == "head_on" and y.reason == "smaller margin"
    # it waits on its first leg, short of the aisle's mouth, not in the aisle
    assert y.hold.leg == 1 and y.hold.y > P[1]
    samples = traffic._sample(a)  # the hold point is not in a narrow stretch
    i = int(abs(samples.xy - (y.hold.x, y.hold.y)).sum(axis=1).argmin())
    assert not traffic.narrow_of(samples)[i]
    # b will have left the aisle after driving its 64 m at the predicted cruise speed
    assert y.release_s > 64.0 / traffic.params.cruise_mps


def test_ties_go_by_id() -> None:
    view = Traffic(PAPER).update(list(_head_on(10.0, 10.0)), 0.0)
    assert set(view.yields) == {"b"}


def test_a_decision_holds_when_the_margins_change_until_the_other_has_passed() -> None:
    traffic = Traffic(PAPER)
    a, b = _head_on(20.0, 10.0)
    traffic.update([a, b], 0.0)
    # a waits and its margin drops below b's: the decision stands
    a_waiting = Agent("a", a.x, a.y, a.route, 0.0, -5.0, 0.0, 1.0, yielding=True)
    assert set(traffic.update([a_waiting, b], 2.0).yields) == {"a"}
    # b has driven through the aisle and is on its last leg, past the mouth
    b_out = _agent("b", [(46, 54), (44, 56)], 8.0)
    assert traffic.update([a_waiting, b_out], 60.0).yields == {}


def test_crossing_on_the_open_map_the_larger_margin_waits_short_of_the_crossing() -> None:
    traffic = Traffic(OPEN)
    a = _agent("a", [(10, 30), (50, 30)], 3.0)
    b = _agent("b", [(30, 12), (30, 50)], 9.0)
    view = traffic.update([a, b], 0.0)
    assert set(view.yields) == {"b"}
    y = view.yields["b"]
    assert y.kind == "crossing"
    # short of a's line by its half length, the protection distance and the reach
    assert y.hold.y < 30.0 - traffic.reach_m - 0.4 - 0.6 + 0.3


def test_robots_following_one_line_need_no_decision() -> None:
    a = _agent("a", [(10, 30), (50, 30)], 3.0)
    b = _agent("b", [(14, 30), (60, 30)], 9.0)
    assert Traffic(OPEN).update([a, b], 0.0).yields == {}


def test_far_apart_in_time_is_no_conflict() -> None:
    traffic = Traffic(OPEN, params=TrafficParams(horizon_s=10.0))
    a = _agent("a", [(10, 30), (50, 30)], 3.0)
    b = _agent("b", [(30, 0), (30, 60)], 9.0)  # reaches a's line after 30 m
    assert traffic.update([a, b], 0.0).yields == {}


def test_a_robot_standing_still_for_its_own_reason_is_not_waited_for() -> None:
    traffic = Traffic(OPEN, params=TrafficParams(static_after_s=10.0))
    a = _agent("a", [(10, 30), (50, 30)], 3.0)
    b = _agent("b", [(30, 12), (30, 50)], 9.0)
    assert set(traffic.update([a, b], 0.0).yields) == {"b"}
    a_stuck = Agent("a", a.x, a.y, a.route, 0.0, 3.0, 0.0, still_since_s=1.0)
    assert set(traffic.update([a_stuck, b], 5.0).yields) == {"b"}
    assert traffic.update([a_stuck, b], 11.0).yields == {}


def test_a_ring_of_waits_is_broken_by_letting_the_smallest_margin_go() -> None:
    traffic = Traffic(OPEN)
    x, y = _agent("x", [(10, 30), (50, 30)], 9.0), _agent("y", [(30, 12), (30, 50)], 3.0)
    z = _agent("z", [(40, 12), (40, 50)], 5.0)
    decided = Traffic(OPEN).update([x, y], 0.0).yields["x"]
    traffic.yields = {  # x waits for y, y for z, z for x
        r: replace(decided, robot_id=r, for_robot=f)
        for r, f in (("x", "y"), ("y", "z"), ("z", "x"))
    }
    found = traffic._break_cycles({a.id: a for a in (x, y, z)}, 3.0)
    assert [(d.robots, d.released) for d in found] == [(("x", "y", "z"), "y")]
    assert set(traffic.yields) == {"x", "z"}


def test_traffic_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="horizon_s"):
        Traffic(OPEN, params=TrafficParams(horizon_s=0.0))


def test_who_may_be_treated_as_a_standing_obstacle() -> None:
    traffic = Traffic(OPEN, params=TrafficParams(static_after_s=10.0))
    a = _agent("a", [(10, 30), (50, 30)], 3.0)
    b = _agent("b", [(30, 12), (30, 50)], 9.0)
    idle = Agent("idle", 70, 70, still_since_s=0.0)
    view = traffic.update([a, b, idle], 0.0)
    # b yields to a: to a it is a standing obstacle; to b, a is not (it goes first)
    assert view.standing["a"] == {"b", "idle"}
    assert view.standing["b"] == {"idle"}


def test_a_ring_closed_by_a_laser_wait_lets_the_smallest_margin_bypass() -> None:
    traffic = Traffic(OPEN)
    a = _agent("a", [(10, 30), (50, 30)], 3.0)
    b = _agent("b", [(30, 12), (30, 50)], 9.0)
    assert set(traffic.update([a, b], 0.0).yields) == {"b"}
    # a's lasers stopped it for b, which waits for a: a ring of two
    a_stopped = Agent("a", a.x, a.y, a.route, 0.0, 3.0, 0.0, 0.5, waiting_for="b")
    view = traffic.update([a_stopped, b], 1.0)
    assert [(d.robots, d.released) for d in view.deadlocks] == [(("a", "b"), "a")]
    assert "b" in view.standing["a"]
    assert set(view.yields) == {"b"}
