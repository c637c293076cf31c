"""The reservation rules on routes alone (sim/traffic.py), without the robots' physics."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sim.fabmap import load_map
from sim.fleetrun import (
    FleetMission,
    FleetRobot,
    FleetSpec,
    crowded_fleet,
    random_fleet,
    simulate_fleet,
)
from sim.traffic import Agent, RouteLeg, Traffic, TrafficParams, TrafficView
from sim.types import Pose, Waypoint

PAPER = load_map("paper")
OPEN = load_map("open")
P, Q = (50.0, 50.0), (90.0, 0.0)  # the ends of the paper map's narrow aisle


def _agent(
    rid: str, points: list[tuple[float, float]], margin: float | None, **kw: object
) -> Agent:
    legs = tuple(RouteLeg(i + 1, *points[i], *points[i + 1]) for i in range(len(points) - 1))
    return Agent(rid, points[0][0], points[0][1], legs, 0.0, margin, **kw)  # type: ignore[arg-type]


def _head_on(margin_a: float, margin_b: float) -> tuple[Agent, Agent]:
    a = _agent("a", [(50, 56), P, Q, (90, -8)], margin_a)
    b = _agent("b", [(96, -1), Q, P, (44, 56)], margin_b)
    return a, b


def _to_line(pt: tuple[float, float], p0: tuple[float, float], p1: tuple[float, float]) -> float:
    """[m] how far `pt` lies from the segment p0-p1."""
    d = np.subtract(p1, p0)
    rel = np.subtract(pt, p0)
    t = float(np.clip(rel @ d / (d @ d), 0.0, 1.0))
    return float(np.hypot(*(rel - t * d)))


def test_head_on_in_the_narrow_aisle_the_larger_margin_waits_at_the_mouth() -> None:
    traffic = Traffic(PAPER)
    a, b = _head_on(20.0, 10.0)
    view = traffic.update([a, b], 0.0)
    assert set(view.waits()) == {"a"}
    y = view.yields["a"]
    assert y.for_robot == "b" and y.kind == "head_on" and "aisle" in y.reason
    # b holds the whole aisle, from its mouth to the far one, at once
    assert view.held["b"] > 64.0 / traffic.params.cell_m
    # a waits on its first leg, short of the aisle's mouth, not in it
    assert y.hold.leg == 1 and y.hold.y > P[1]
    samples = traffic._sample(a)
    i = int(abs(samples.xy - (y.hold.x, y.hold.y)).sum(axis=1).argmin())
    assert not traffic.narrow_of(samples)[i]
    # b will have left the aisle after driving its 64 m at the predicted cruise speed
    assert y.release_s > 64.0 / traffic.params.cruise_mps


def test_the_view_shows_the_reserved_stretch_the_aisle_whole_and_nothing_for_the_waiting() -> None:
    view = Traffic(PAPER).update(list(_head_on(20.0, 10.0)), 0.0)
    assert "a" not in view.reserved  # a holds nothing: it waits for its grant
    path = view.reserved["b"]
    # from b on: the corner at Q, the one at P, then on past the aisle's far mouth
    assert math.dist(path[0], Q) < 0.6 and math.dist(path[1], P) < 0.6
    assert len(path) == 3 and _to_line(path[2], P, (44, 56)) < 0.05
    assert math.dist(path[2], P) > 0.5


def test_robots_side_by_side_on_merging_routes_never_follow_each_other() -> None:
    """Two files merge at the aisle's mouth Q: a and b side by side, each a little ahead of
    the other on its own route. One leads, the other follows it, decision after decision."""
    traffic = Traffic(PAPER)
    leaders = set()
    for k in range(6):
        a = _agent("a", [(91.2, -1.0), Q, P], 5.0 + k, speed_mps=0.0)
        b = _agent("b", [(91.6, 0.3), Q, P], 6.0 - k, speed_mps=0.0)
        view = traffic.update([a, b], 0.5 * k)
        follows = {rid: y.for_robot for rid, y in view.yields.items() if y.kind == "follow"}
        assert not (follows.get("a") == "b" and follows.get("b") == "a"), follows
        leaders |= {rid for rid in "ab" if rid in follows.values()}
    assert len(leaders) == 1  # the lead does not flip as the margins cross


def test_ties_go_by_id() -> None:
    view = Traffic(PAPER).update(list(_head_on(10.0, 10.0)), 0.0)
    assert set(view.waits()) == {"b"}


def test_a_grant_is_kept_when_the_margins_change_until_the_robot_has_passed() -> None:
    traffic = Traffic(PAPER)
    a, b = _head_on(20.0, 10.0)
    hold = traffic.update([a, b], 0.0).yields["a"].hold
    # a waits at the mouth and its margin drops below b's: the grant stands
    a_waiting = _agent(
        "a", [(hold.x, hold.y), P, Q, (90, -8)], -5.0, still_since_s=1.0, yielding=True
    )
    assert set(traffic.update([a_waiting, b], 2.0).waits()) == {"a"}
    # b has driven through the aisle and is on its last leg, past the mouth
    b_out = _agent("b", [(46, 54), (44, 56)], 8.0)
    view = traffic.update([a_waiting, b_out], 60.0)
    assert view.waits() == {}
    assert view.held["a"] > 64.0 / traffic.params.cell_m  # a's turn: the aisle is its


def test_a_grant_not_entered_yet_is_taken_back_for_a_smaller_margin_that_would_be_late() -> None:
    traffic = Traffic(PAPER, params=TrafficParams(request_s=12.0))
    a, b = _head_on(60.0, 10.0)  # a, 10 s from the aisle, asks for it
    b_idle = Agent("b", b.x, b.y, still_since_s=0.0)  # b's mission is not there yet
    view = traffic.update([a, b_idle], 0.0)
    assert view.waits() == {} and view.held["a"] > 64.0 / traffic.params.cell_m
    # b's mission comes: waiting for a through the aisle (over 60 s) would make it late,
    # and a has not entered: the aisle is b's, a waits at the mouth
    view = traffic.update([a, b], 0.5)
    assert set(view.waits()) == {"a"} and view.yields["a"].for_robot == "b"
    assert view.held["b"] > 64.0 / traffic.params.cell_m
    # ... and it stays b's although a's margin now falls below b's
    a_waiting = _agent("a", [(a.x, a.y), P, Q, (90, -8)], -20.0, yielding=True)
    assert set(traffic.update([a_waiting, b], 1.0).waits()) == {"a"}


def test_a_grant_is_not_taken_back_when_the_other_would_not_be_late_or_it_has_entered() -> None:
    for margin_b, a_points in (
        (200.0, [(50, 56), P, Q, (90, -8)]),  # b has time to wait
        (10.0, [(51.5, 48.1), Q, (90, -8)]),  # a is in the aisle already
    ):
        traffic = Traffic(PAPER, params=TrafficParams(request_s=12.0))
        a = _agent("a", a_points, 300.0, speed_mps=1.0)
        _, b = _head_on(0.0, margin_b)
        traffic.update([a, Agent("b", b.x, b.y, still_since_s=0.0)], 0.0)
        view = traffic.update([a, b], 0.5)
        assert set(view.waits()) == {"b"}, margin_b


def test_no_overtaking_a_robot_waiting_for_the_aisle_keeps_its_turn_over_later_ones() -> None:
    """A stream going one way through the aisle does not starve one waiting the other way:
    the next of the stream waits behind the one waiting, which has the smaller margin."""
    traffic = Traffic(PAPER)
    inside = _agent("inside", [(70, 25), Q, (150, 1)], 30.0, speed_mps=1.0)
    waiting = _agent("waiting", [(96, -1), Q, P, (44, 56)], -60.0)
    traffic.update([inside, waiting], 0.0)
    nxt = _agent("next", [(50, 54), P, Q, (150, 1)], 20.0)  # 8 s from the aisle
    view = traffic.update([inside, waiting, nxt], 0.5)
    assert view.yields["waiting"].for_robot == "inside"
    assert view.yields["next"].waits and view.yields["next"].for_robot == "waiting"
    assert "next" not in view.held


def test_robots_going_the_same_way_share_the_aisle_one_behind_the_other() -> None:
    traffic = Traffic(PAPER)
    lead = _agent("lead", [(52, 47.5), Q, (150, 1)], 10.0)
    back = _agent("back", [P, Q, (150, 1)], 5.0)  # the smaller margin, behind
    view = traffic.update([lead, back], 0.0)
    assert view.held["lead"] > 0 and view.held["back"] > 0
    y = view.yields["back"]
    assert y.kind == "follow" and y.for_robot == "lead"
    # it holds behind the leader by two footprints' circles and the field at least
    gap = math.hypot(y.hold.x - lead.x, y.hold.y - lead.y)
    assert gap >= 2 * traffic.radius_m + traffic.params.field_m
    assert "lead" not in view.yields or not view.yields["lead"].waits


@pytest.mark.parametrize("past_m", [0.4, 0.8, 1.2])
def test_a_platoon_round_a_corner_is_a_platoon(past_m: float) -> None:
    """The route turns by 96 degrees at P, the aisle's mouth: a robot just round it and one
    just before it go the same way, though the cells at the corner are entered in
    directions 96 degrees apart. The one behind follows (it was told it met the other
    head-on, or at a crossing, and robots of one platoon sent each other to refuges)."""
    traffic = Traffic(PAPER)
    u = np.subtract(Q, P) / math.dist(P, Q)
    lead_at = (P[0] + u[0] * past_m, P[1] + u[1] * past_m)
    lead = _agent("lead", [lead_at, Q, (150, 1)], 10.0, speed_mps=0.5)
    back_at = (P[0] - 1.6, P[1] - 1.6)
    back = _agent("back", [back_at, P, Q, (150, 1)], 5.0, speed_mps=0.5)  # the smaller margin
    view = traffic.update([lead, back], 0.0)
    y = view.yields["back"]
    assert y.kind == "follow" and y.for_robot == "lead", y
    assert "lead" not in view.yields or not view.yields["lead"].waits


def test_a_crossing_on_the_open_map_the_larger_margin_waits_off_the_other_route() -> None:
    traffic = Traffic(OPEN)
    a = _agent("a", [(24, 30), (50, 30)], 3.0)  # both reach the crossing within 8 s
    b = _agent("b", [(30, 24), (30, 50)], 9.0)
    view = traffic.update([a, b], 0.0)
    assert set(view.waits()) == {"b"}
    y = view.yields["b"]
    assert y.kind == "crossing" and y.for_robot == "a" and y.hold.y < 30.0
    # where it waits, its disc and a's keep the protective field between them
    assert _to_line((y.hold.x, y.hold.y), (24, 30), (50, 30)) >= 2 * traffic.disc_m


def test_a_stretch_not_reached_soon_is_not_asked_for_and_holds_nobody() -> None:
    traffic = Traffic(OPEN, params=TrafficParams(request_s=8.0))
    a = _agent("a", [(10, 30), (50, 30)], 3.0)
    b = _agent("b", [(30, 0), (30, 60)], 9.0)  # reaches a's line after 30 m
    view = traffic.update([a, b], 0.0)
    assert view.waits() == {}
    assert "b" not in view.held
    # but its authority ends short of the crossing: no grant, no entry
    y = view.yields["b"]
    assert y.kind == "reserve" and not y.waits and y.hold.y < 30.0 - traffic.disc_m


def test_no_grant_no_entry_the_last_order_stops_a_robot_short_of_the_aisle() -> None:
    traffic = Traffic(PAPER)
    far = _agent("far", [(30, 30), P, Q], 5.0)  # on the paper route, 28 m from P
    other = Agent("other", 150.0, 1.0, still_since_s=0.0)  # alone, a robot needs no order
    assert "far" not in traffic.update([far], 0.0).yields
    y = traffic.update([far, other], 0.1).yields["far"]
    assert y.kind == "reserve" and not y.waits
    samples = traffic._sample(far)
    i = int(abs(samples.xy - (y.hold.x, y.hold.y)).sum(axis=1).argmin())
    assert not traffic.narrow_of(samples)[: i + 1].any()


def test_swapping_ends_of_the_aisle_one_robot_goes_to_a_refuge() -> None:
    traffic = Traffic(PAPER)
    a = _agent("a", [P, Q], 10.0)
    b = _agent("b", [Q, P], 10.0)
    view = traffic.update([a, b], 0.0)
    y = view.yields["b"]  # ties go by id: b makes room
    assert y.waits and y.refuge is not None
    # the refuge is on the map, off the aisle, and its disc clear of a's route
    assert PAPER.is_free(*y.refuge, traffic.radius_m)
    assert _to_line(y.refuge, P, Q) >= 2 * traffic.disc_m
    # once b stands there, a is granted the aisle and b waits for it
    legs = b.route
    b_aside = Agent("b", *y.refuge, legs, 0.3, 10.0, 0.0, 1.0, yielding=True)
    view = traffic.update([a, b_aside], 5.0)
    assert "a" in view.held and view.yields["b"].for_robot == "a"


def test_a_robot_without_a_mission_on_anothers_goal_makes_room() -> None:
    traffic = Traffic(OPEN)
    idle = Agent("idle", 40.0, 30.0, still_since_s=0.0)
    a = _agent("a", [(35, 30), (40, 30)], 3.0)
    view = traffic.update([a, idle], 0.0)
    y = view.yields["idle"]
    assert y.kind == "clear" and y.for_robot == "a" and y.refuge is not None
    assert _to_line(y.refuge, (35, 30), (40, 30)) >= 2 * traffic.disc_m


def test_traffic_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="horizon_s"):
        Traffic(OPEN, params=TrafficParams(horizon_s=0.0))
    with pytest.raises(ValueError, match="crossing_deg"):
        Traffic(OPEN, params=TrafficParams(crossing_deg=180.0))


def test_who_may_be_treated_as_a_standing_obstacle() -> None:
    traffic = Traffic(OPEN, params=TrafficParams(static_after_s=10.0))
    a = _agent("a", [(10, 30), (50, 30)], 3.0)
    b = _agent("b", [(30, 12), (30, 50)], 9.0)
    idle = Agent("idle", 70, 70, still_since_s=0.0)
    # a robot without a mission, once it has stood still for 10 s (before, it may yet make
    # room or be on its way aside: the others hold short of it)
    view = traffic.update([a, b, idle], 9.0)
    assert view.standing["a"] == set() and view.standing["b"] == set()
    view = traffic.update([a, b, idle], 10.0)
    assert view.standing["a"] == {"idle"} and view.standing["b"] == {"idle"}
    # a robot standing still for a reason of its own for 10 s is one too
    a_stuck = Agent("a", a.x, a.y, a.route, 0.0, 3.0, 0.0, still_since_s=1.0)
    assert traffic.update([a_stuck, b, idle], 11.0).standing["b"] == {"a", "idle"}
    # one its lasers stopped for a robot is not, unless that robot is one: it goes on as
    # soon as the other has gone (bypassed, it would stand in the way of the one bypassing)
    a_stopped = Agent("a", a.x, a.y, a.route, 0.0, 3.0, 0.0, still_since_s=1.0, waiting_for="b")
    assert traffic.update([a_stopped, b, idle], 12.0).standing["b"] == {"idle"}
    a_behind_idle = Agent(
        "a", a.x, a.y, a.route, 0.0, 3.0, 0.0, still_since_s=1.0, waiting_for="idle"
    )
    assert traffic.update([a_behind_idle, b, idle], 13.0).standing["b"] == {"a", "idle"}


# --------------------------------------------------------------------------- broad phase


def _moving_fleet(n: int, t_s: float) -> list[Agent]:
    """`n` robots of `random_fleet` (seed 3), each `t_s` seconds at 1 m/s along its first
    mission's first leg: a crowded map's snapshot at that instant."""
    spec = random_fleet(PAPER, n, seed=3, missions_each=1)
    first = {m.robot_id: m for m in reversed(spec.missions)}
    out = []
    for i, robot in enumerate(r for r in spec.robots if r.id in first):
        pts = [(robot.start.x, robot.start.y), *((w.x, w.y) for w in first[robot.id].waypoints)]
        legs = tuple(RouteLeg(k + 1, *pts[k], *pts[k + 1]) for k in range(len(pts) - 1))
        along = min(t_s, max(legs[0].length_m - 0.1, 0.0))
        f = along / legs[0].length_m
        x = legs[0].x0 + f * (legs[0].x1 - legs[0].x0)
        y = legs[0].y0 + f * (legs[0].y1 - legs[0].y0)
        out.append(Agent(robot.id, x, y, legs, along, 5.0 + i % 11, 1.0))
    return out


@pytest.mark.parametrize("n", [100, 300])
def test_the_broad_phase_decides_as_every_pair_does_on_a_crowded_map(n: int) -> None:
    culled, every = Traffic(PAPER), Traffic(PAPER, cull=False)
    for k in range(4):
        agents = _moving_fleet(n, 0.5 * k)
        view = culled.update(agents, 0.5 * k)
        assert view == every.update(agents, 0.5 * k)
    assert view.waits() and view.reserved  # robots wait and hold: the rules had work to do


def test_the_broad_phase_decides_as_every_pair_does_through_a_fleet_run(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A generated fleet with swaps and a shared goal, as `simulate_fleet` runs it: at every
    decision the culled rules give the view every pair gives (the reference is fed the same
    states and so keeps the same reservations)."""
    every = Traffic(PAPER, cull=False)
    decide = Traffic.update
    views: list[TrafficView] = []

    def both(self: Traffic, agents: list[Agent], t_s: float) -> TrafficView:
        view = decide(self, agents, t_s)
        if self is not every:
            assert view == decide(every, agents, t_s), f"the views part at {t_s} s"
            views.append(view)
        return view

    monkeypatch.setattr(Traffic, "update", both)
    result = simulate_fleet(crowded_fleet(PAPER, 12, 5, 1, 1), PAPER, max_s=90.0)
    assert len(views) > 800
    assert any(v.waits() for v in views) and any(v.reserved for v in views)
    assert not result.collisions


def test_no_overtaking_spares_the_robot_in_front_of_one_the_queue_waits_for() -> None:
    """`back` holds the aisle and follows `front`, which has just got its mission in front
    of it; `opp`, waiting at the far mouth the other way, was refused before `front` (the
    smaller margin). `opp` waits for `back`, which waits for `front`: `front` goes first,
    not `opp`. Refused for `opp`, `front` waited at the mouth, `back` behind it and `opp`
    for `back`, for good (seven robots of a generated stream stood so for 200 s)."""
    traffic = Traffic(PAPER)
    back = _agent("back", [(45, 55), P, Q, (111, 0.4)], 100.0, speed_mps=1.0)
    opp = _agent("opp", [(104, -2), Q, P, (42, 46)], 500.0)
    traffic.update([back, opp], 0.0)
    assert "back" in traffic.grants.held
    back = _agent("back", [(45, 55), P, Q, (111, 0.4)], 1000.0, speed_mps=1.0)
    front = _agent("front", [(47.5, 52.5), P, Q, (125, 0.6)], 900.0)
    for k in range(1, 4):
        view = traffic.update([back, opp, front], 0.5 * k)
    assert view.yields["back"].kind == "follow" and view.yields["back"].for_robot == "front"
    assert view.yields["opp"].waits and view.yields["opp"].for_robot == "back"
    assert "front" not in view.waits(), view.yields.get("front")
    assert view.held.get("front", 0) > 64.0 / traffic.params.cell_m


def test_of_two_aside_bound_for_one_point_the_one_driving_back_goes_on() -> None:
    """Two robots beside their routes go back onto the same point. The one already on its
    way back keeps its way, though the other has the smaller margin: sent back in turn by
    margin, the second was sent while the first was still driving back, again and again,
    and the two came 0.07 m apart."""
    traffic = Traffic(OPEN)
    leg = RouteLeg(1, 30.0, 30.0, 50.0, 30.0)
    a = Agent("a", 29.5, 28.5, (leg,), 1.0, -10.0)  # the smaller margin, standing aside
    b = Agent("b", 32.5, 28.5, (leg,), 1.0, 20.0, speed_mps=0.4)  # on its way back
    traffic.aside.rejoining = {"a", "b"}
    before = traffic.update([a, Agent("b", 33.0, 28.0, (leg,), 1.0, 20.0)], 0.0)
    assert before.yields["a"].kind == "rejoin"  # a goes back first: the smaller margin
    traffic.aside.rejoining = {"a", "b"}
    traffic.yields = {"b": replace(before.yields["a"], robot_id="b")}  # b was sent back
    view = traffic.update([a, b], 0.1)
    assert view.yields["b"].kind == "rejoin", view.yields["b"]
    assert view.yields["a"].waits and view.yields["a"].for_robot == "b", view.yields["a"]


def test_a_robot_aside_does_not_go_back_in_front_of_one_coming_that_could_not_stop() -> None:
    """A robot beside its route waits to go back while another comes along that route at
    1.4 m/s, 3 m short of where it would go back, and goes back behind it once it has
    passed. (Through a served service, sent back clear of where that one stood, 2.4 m from
    it coming at 1.3 m/s, it was passed 0.21 m apart: the order to follow it came when that
    one was already past where it had to stop.)"""
    traffic = Traffic(OPEN)
    mine = RouteLeg(1, 30.0, 30.0, 50.0, 30.0)
    theirs = RouteLeg(1, 22.0, 30.0, 50.0, 30.0)
    a = Agent("a", 30.0, 28.5, (mine,), 0.0, 10.0)
    coming = Agent("b", 27.0, 30.0, (theirs,), 5.0, 20.0, speed_mps=1.4)
    traffic.aside.rejoining = {"a"}
    view = traffic.update([a, coming], 0.0)
    assert view.yields["a"].waits and view.yields["a"].for_robot == "b", view.yields["a"]
    passed = Agent("b", 33.0, 30.0, (theirs,), 11.0, 20.0, speed_mps=1.4)
    view = traffic.update([a, passed], 0.5)
    assert view.yields["a"].kind == "rejoin", view.yields["a"]
    standing = Agent("b", 27.0, 30.0, (theirs,), 5.0, 20.0)  # (standing: as before)
    traffic.aside.rejoining = {"a"}
    traffic.yields = {}
    assert traffic.update([a, standing], 1.0).yields["a"].kind == "rejoin"


def test_a_robot_without_a_mission_finds_room_three_metres_along_when_nearer_is_taken() -> None:
    """An idle robot stands on another's goal against the fixtures south of the wet-bench
    aisle's south-east end; a third robot's route passes 2 m north of it. The only free
    spot within reach lies 3 m along: it goes there (with spots at most 2 m along it found
    none, and the other stood short of its goal for good)."""
    traffic = Traffic(PAPER)
    late = _agent("late", [(100.6, 5.5), (101.7, 5.9)], 10.0)
    idle = Agent("idle", 101.7, 5.9, still_since_s=0.0)
    passing = _agent("passing", [(95.0, 8.0), (102.5, 8.0)], 50.0)
    view = traffic.update([late, idle, passing], 20.0)
    y = view.yields["idle"]
    assert y.kind == "clear" and y.for_robot == "late" and y.refuge is not None, y
    assert math.dist(y.refuge, (idle.x, idle.y)) > 3.0
    assert math.dist(y.refuge, (idle.x, idle.y)) <= traffic.params.refuge_m
    assert view.yields["late"].for_robot == "idle"  # it holds short of it meanwhile


def test_a_robot_without_a_mission_makes_room_straight_ahead_when_nothing_beside_will_do() -> None:
    """An idle robot on another's goal against the fixtures, another idle robot and a
    route on the open side: no spot beside it is free, one 2 m along is (without it, the
    other stood short of its goal for good in a generated fleet of make fuzz)."""
    traffic = Traffic(PAPER)
    late = _agent("late", [(110.3, 6.4), (111.8, 6.0)], 10.0)
    idle = Agent("idle", 111.8, 6.0, still_since_s=0.0)
    other = Agent("other", 112.6, 8.0, still_since_s=0.0)
    passing = _agent("passing", [(104.0, 8.6), (110.5, 8.6)], 50.0)
    view = traffic.update([late, idle, other, passing], 20.0)
    y = view.yields["idle"]
    assert y.kind == "clear" and y.for_robot == "late" and y.refuge is not None, y
    assert abs(y.refuge[1] - idle.y) < 1e-9 and math.dist(y.refuge, (idle.x, idle.y)) >= 1.5


def test_a_robot_without_a_mission_with_no_refuge_in_a_straight_line_goes_by_way_of_a_point() -> (
    None
):
    """Past the aisle's south-east mouth an idle robot stands on the goal of one behind it,
    fixtures 1 m north, a robot aside 2 m south, a route from the east on its spot: every
    free spot within reach lies beyond a line that passes too near the one aside (aisle
    streams, seed 21: all stood still for good). It goes first 1.5 m along the route of the
    one behind, in what that one holds, then from there to a spot off every route; the
    one behind holds short of it all the while."""
    traffic = Traffic(PAPER)
    behind = _agent("behind", [(109.6, 0.35), (118.0, 0.5)], 10.0)
    idle = Agent("idle", 111.0, 0.4, still_since_s=0.0)
    aside = Agent("aside", 111.04, -1.55, still_since_s=0.0)
    west = _agent("west", [(120.5, 0.53), (90.0, 0.0)], 20.0)
    view = traffic.update([behind, idle, aside, west], 20.0)
    y = view.yields["idle"]
    assert y.kind == "clear" and y.for_robot == "behind" and y.refuge is not None, y
    assert math.dist(y.refuge, (112.5, 0.4)) < 1e-6  # straight along, on the route
    assert view.yields["behind"].for_robot == "idle"
    there = Agent("idle", *y.refuge, still_since_s=0.0)
    view = traffic.update([behind, there, aside, west], 23.0)
    y = view.yields["idle"]
    assert y.kind == "clear" and y.refuge is not None, y
    assert _to_line(y.refuge, (109.6, 0.35), (118.0, 0.5)) >= 2 * traffic.disc_m
    assert _to_line(y.refuge, (120.5, 0.53), (90.0, 0.0)) >= 2 * traffic.disc_m
    assert math.dist(y.refuge, (aside.x, aside.y)) >= 2 * traffic.disc_m
    assert view.yields["behind"].for_robot == "idle"


@pytest.mark.parametrize(("apart_m", "waits"), [(1.6, False), (1.0, True)])
def test_routes_side_by_side_conflict_only_where_the_discs_come_within_reach(
    apart_m: float, waits: bool
) -> None:
    """Two robots driving past each other on parallel routes, in full physics: 1.6 m apart
    their discs (the chassis' circles and half the protective field each) never touch,
    though the cells of the two routes overlap, and neither waits for the other (before,
    the cells made it a head-on meeting: one waited 45 s, 25 s late); 1.0 m apart one
    does. Both complete, the protective field kept."""
    traffic = Traffic(OPEN)
    a = _agent("a", [(20, 30), (50, 30)], 30.0)
    b = _agent("b", [(50, 30 + apart_m), (20, 30 + apart_m)], 30.0)
    paths = traffic._paths([a, b])
    assert len(np.intersect1d(paths["a"].uniq, paths["b"].uniq)) > 0  # cells shared either way
    assert (apart_m > 2 * traffic.disc_m) is not waits
    spec = FleetSpec(
        robots=(
            FleetRobot("a", Pose(20, 30, 0.0)),
            FleetRobot("b", Pose(50, 30 + apart_m, math.pi)),
        ),
        missions=(
            FleetMission("a", (Waypoint(50, 30, 0.0, 40.0),)),
            FleetMission("b", (Waypoint(20, 30 + apart_m, 0.0, 40.0),)),
        ),
    )
    r = simulate_fleet(spec, OPEN, max_s=200.0)
    assert [m["status"] for o in r.robots.values() for m in o.missions] == ["completed"] * 2
    assert r.min_robot_gap_m >= TrafficParams().field_m
    waited = sum(
        d["delay_s"] for o in r.robots.values() for d in o.delays if d["cause"].startswith("robot:")
    )
    late = sum(o.final_lateness_s for o in r.robots.values())
    assert (waited > 10.0 and late > 10.0) if waits else (waited < 1.0 and late == 0.0)
