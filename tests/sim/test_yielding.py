"""The traffic order a navigator follows (sim/yielding.py), without a robot: where it holds,
when it brakes, when it goes on, the refuge and the way back."""

from __future__ import annotations

import math

from sim.control import Line
from sim.events import RefugeLeft, RefugeTaken, YieldEnded, YieldStarted
from sim.mission import MissionRun
from sim.params import SimConfig
from sim.planning import plan_mission
from sim.profiles import MAX
from sim.traffic import Hold, Yield
from sim.types import MissionSpec, Pose, Waypoint
from sim.yielding import Release, Yielder

CONFIG = SimConfig()
SPEC = MissionSpec(Pose(0, 0, 0), (Waypoint(40.0, 0.0, 0.0, 60.0), Waypoint(40.0, 30.0, 0.0, 40.0)))


def _order(
    leg: int, s_m: float, kind: str = "head_on", refuge: tuple[float, float] | None = None
) -> Yield:
    return Yield(
        "a", "b", Hold(leg, s_m, s_m, 0.0), ((0, 0), (1, 0)), kind, 0.0, 30.0, "aisle", refuge
    )


def _run() -> MissionRun:
    run = MissionRun.start("m", SPEC, plan_mission(SPEC), 0.0, MAX)
    run.leg_profile = run.plan.legs[0].profile
    return run


def test_the_hold_is_on_this_leg_behind_it_or_nowhere() -> None:
    y = Yielder(CONFIG)
    first, second = _run().plan.legs
    assert y.hold_s(first) is None  # no order
    y.set_traffic(_order(1, 20.0), frozenset())
    assert y.hold_s(first) == 20.0 and y.hold_s(second) == -math.inf  # passed: stop at once
    y.set_traffic(_order(2, 5.0), frozenset())
    assert y.hold_s(first) is None and y.hold_s(second) == 5.0
    y.set_traffic(_order(1, 20.0, kind="clear"), frozenset())
    assert y.hold_s(first) is None  # an order to make room is for a robot without a mission


def test_it_brakes_for_the_hold_only_when_it_must_and_its_release_is_in_mission_time() -> None:
    y = Yielder(CONFIG)
    lp = _run().plan.legs[0]
    y.set_traffic(_order(1, 20.0), frozenset())
    room = y.brake_room(1.0)
    assert not y.due(lp, 20.0 - room - 0.01, 1.0) and y.due(lp, 20.0 - room, 1.0)
    y.tick(world_t_s=110.0, tau=10.0)
    assert y.release_tau() == 30.0 - 100.0


def test_a_wait_begins_is_booked_to_the_robot_and_ends_when_the_order_goes() -> None:
    y = Yielder(CONFIG)
    run = _run()
    lp = run.plan.legs[0]
    y.set_traffic(_order(1, 20.0), frozenset())
    events: list = []
    stop = y.begin(run, lp, 18.0, 1.0, 8.0, events)  # due: 2 m short of the hold
    run.leg_profile = stop  # as the navigator drives it
    assert math.isclose(stop.s_end, 20.0) and isinstance(events[0], YieldStarted)
    assert y.wait is not None and y.wait.robot == "b" and run.encounters == [y.wait]
    assert y.step(run, lp, 18.5, 0.6, 9.0, Line.along(lp, stop), events) is None
    y.set_traffic(None, frozenset())
    assert y.step(run, lp, 19.0, 0.4, 10.0, Line.along(lp, stop), events) == Release(19.0, 0.4)
    assert isinstance(events[-1], YieldEnded) and events[-1].for_robot == "b"
    assert y.wait is None and run.delays()[0]["cause"] == "robot:b"


def test_sent_to_a_refuge_it_goes_aside_and_comes_back_once_the_order_lets_it() -> None:
    y = Yielder(CONFIG)
    run = _run()
    lp = run.plan.legs[0]
    y.set_traffic(_order(1, 10.0, refuge=(10.0, 2.0)), frozenset())
    events: list = []
    stop = y.begin(run, lp, 10.0, 0.0, 5.0, events, here=True)
    run.leg_profile = stop
    out = y.step(run, lp, 10.0, 0.0, 5.0, Line.along(lp, stop), events)
    assert isinstance(out, Line) and y.aside is not None and isinstance(events[-1], RefugeTaken)
    t_there = out.profile.t_end
    assert y.step_aside(lp, t_there - 0.1, out, events) is None  # still on its way
    assert y.step_aside(lp, t_there, out, events) is None  # there; the order still holds it
    y.set_traffic(None, frozenset())
    back = y.step_aside(lp, t_there + 1.0, out, events)
    assert isinstance(back, Line) and isinstance(events[-1], RefugeLeft)
    assert y.step_aside(lp, back.profile.t_end, back, events) == Release(10.0, 0.0)
    assert y.aside is None and isinstance(events[-1], YieldEnded)


def test_on_its_way_aside_it_stops_for_what_its_lasers_see_ahead_and_then_goes_on() -> None:
    """The line to a refuge is off the reserved stretch: something standing on it ahead (a
    robot that came there meanwhile) stops the robot short of it, by the protective field;
    nothing beside or behind the line does; once it has gone, the robot drives the rest."""
    import numpy as np

    from sim.yielding import ASIDE_FIELD_M, Aside

    y = Yielder(CONFIG)
    y.aside = Aside(10.0, 10.0, 3.0, "out")
    lp = _run().plan.legs[0]
    line = Line.offset(lp, 10.0, 0.0, 10.0, 3.0, 0.0, CONFIG.rec, 0.0)  # 3 m to the left
    tau = 1.2  # under way
    s, v, _ = line.profile.at(tau)
    assert v > 0.3
    half_along, half_across = 0.45, 0.3
    here = (10.0, s)  # the line goes up the y axis from (10, 0)
    beside = np.array([[here[0] + half_across + ASIDE_FIELD_M + 0.05, here[1] + 0.8]])
    behind = np.array([[here[0], here[1] - half_along - 0.1]])
    for pts in (np.zeros((0, 2)), beside, behind):
        assert y.guard_aside(line, tau, pts, half_along, half_across) is None
    ahead = np.array([[here[0], here[1] + half_along + ASIDE_FIELD_M + 0.1]])
    stop = y.guard_aside(line, tau, ahead, half_along, half_across)
    assert stop is not None and y.aside.held
    t_end = stop.profile.t_end
    s_stop, v_end, _ = stop.profile.at(t_end)
    assert v_end == 0.0 and s < s_stop < line.length
    # it stays there while the robot ahead stands, and goes on once it has gone
    assert y.guard_aside(stop, t_end + 0.1, ahead, half_along, half_across) is None
    assert y.step_aside(lp, t_end + 0.2, stop, []) is None  # held: not at the refuge
    on = y.guard_aside(stop, t_end + 0.3, np.zeros((0, 2)), half_along, half_across)
    assert on is not None and not y.aside.held
    s_end, v_end, _ = on.profile.at(on.profile.t_end)
    assert math.isclose(s_end, line.length) and v_end == 0.0


def test_stopped_on_its_way_back_it_goes_aside_again_when_the_order_sends_it() -> None:
    """Half way back onto its leg, its lasers stopped it for the robot it waits for, which
    its own lasers stop for in turn: sent to a refuge again, it turns round there, from
    where it stands; with no such order it waits where it is."""
    import numpy as np

    from sim.yielding import Aside

    y = Yielder(CONFIG)
    lp = _run().plan.legs[0]
    y.aside = Aside(10.0, 10.0, 2.0, "back", s_back=10.0)
    line = Line.offset(lp, 10.0, 2.0, 10.0, 0.0, 0.0, CONFIG.rec, 0.0)  # back down to the leg
    ahead = np.array([[10.0, 0.3]])  # the other robot, on the leg where it would go back
    stop = y.guard_aside(line, 2.0, ahead, 0.45, 0.3)
    assert stop is not None and y.aside.held
    t_rest = stop.profile.t_end
    x_rest = stop.ox + stop.profile.at(t_rest)[0] * stop.ux
    y_rest = stop.oy + stop.profile.at(t_rest)[0] * stop.uy
    assert 0.5 < y_rest < 2.0  # stopped between refuge and leg
    y.set_traffic(_order(1, 10.0), frozenset())  # refused, no refuge: it waits there
    assert y.step_aside(lp, t_rest + 0.1, stop, []) is None and y.aside.stage == "back"
    y.set_traffic(_order(1, 10.0, refuge=(11.0, 2.5)), frozenset())
    events: list = []
    out = y.step_aside(lp, t_rest + 0.2, stop, events)
    assert isinstance(out, Line) and isinstance(events[-1], RefugeTaken)
    assert y.aside.stage == "out" and not y.aside.held and y.aside.s_from == 10.0
    assert math.isclose(out.ox, x_rest, abs_tol=1e-9) and math.isclose(out.oy, y_rest, abs_tol=1e-9)
    end = out.profile.at(out.profile.t_end)[0]
    assert math.isclose(out.ox + end * out.ux, 11.0, abs_tol=1e-6)
    assert math.isclose(out.oy + end * out.uy, 2.5, abs_tol=1e-6)


def test_stopped_on_its_way_back_it_goes_back_where_the_order_now_says() -> None:
    """It left its refuge for the point the order gave then; a robot came up behind that
    point and its lasers stopped it. Told by a new order to go back onto its leg farther on
    (clear of that robot), it turns there from where it stands; told the same point again,
    it waits where it is. (Aimed at the old point for good, it stood in front of the robot
    behind, which waited for it in turn: seed 24 of the aisle streams.)"""
    import numpy as np

    from sim.yielding import REAIM_M, Aside

    y = Yielder(CONFIG)
    lp = _run().plan.legs[0]
    y.aside = Aside(10.0, 10.0, 2.0, "back", s_back=10.0)
    line = Line.offset(lp, 10.0, 2.0, 10.0, 0.0, 0.0, CONFIG.rec, 0.0)  # back down to the leg
    stop = y.guard_aside(line, 2.0, np.array([[10.0, 0.3]]), 0.45, 0.3)
    assert stop is not None and y.aside.held
    t_rest = stop.profile.t_end
    x_rest = stop.ox + stop.profile.at(t_rest)[0] * stop.ux
    y_rest = stop.oy + stop.profile.at(t_rest)[0] * stop.uy

    def rejoin(s_m: float) -> Yield:
        hold = Hold(1, s_m, s_m, 0.0)
        return Yield("a", "", hold, ((s_m, 0), (s_m, 0)), "rejoin", 0.0, 0.0, "back")

    y.set_traffic(rejoin(10.0 + REAIM_M / 2), frozenset())  # the same point: it waits
    assert y.step_aside(lp, t_rest + 0.1, stop, []) is None and y.aside.held
    y.set_traffic(rejoin(12.5), frozenset())
    out = y.step_aside(lp, t_rest + 0.2, stop, [])
    assert isinstance(out, Line) and y.aside.stage == "back" and not y.aside.held
    assert y.aside.s_back == 12.5
    assert math.isclose(out.ox, x_rest, abs_tol=1e-9) and math.isclose(out.oy, y_rest, abs_tol=1e-9)
    end = out.profile.at(out.profile.t_end)[0]
    assert math.isclose(out.ox + end * out.ux, 12.5, abs_tol=1e-6)
    assert math.isclose(out.oy + end * out.uy, 0.0, abs_tol=1e-6)
    assert y.step_aside(lp, out.profile.t_end, out, []) == Release(12.5, 0.0)


def test_held_at_the_next_legs_start_a_robot_aside_from_its_legs_end_is_still_refused() -> None:
    """The rules see a robot standing at a leg's end on the next leg's start, and hold it
    there. Sent aside from the end of its first leg, it stays in its refuge while so held
    and goes back once held farther on; stopped by its lasers on its way back, it goes
    aside again when so sent. (It took such an order for none on its leg: two robots aside
    at the aisle's mouth went back together and stood 0.17 m apart for good.)"""
    import numpy as np

    from sim.yielding import Aside

    y = Yielder(CONFIG)
    lp = _run().plan.legs[0]
    end = lp.distance_m
    y.aside = Aside(end, end, 2.0, "out")
    out = Line.offset(lp, end, 0.0, end, 2.0, 0.0, CONFIG.rec, 0.0)  # 2 m to the left
    t_there = out.profile.t_end
    y.set_traffic(_order(2, 0.0), frozenset())
    assert y.step_aside(lp, t_there, out, []) is None and y.aside.stage == "there"
    assert y.step_aside(lp, t_there + 1.0, out, []) is None  # still refused
    y.set_traffic(_order(2, 5.0), frozenset())  # held farther on: it goes back to the end
    back = y.step_aside(lp, t_there + 2.0, out, [])
    assert isinstance(back, Line) and y.aside.stage == "back" and y.aside.s_back == end
    stop = y.guard_aside(back, t_there + 4.0, np.array([[end, 0.5]]), 0.45, 0.3)
    assert stop is not None and y.aside.held
    t_rest = stop.profile.t_end
    y.set_traffic(_order(2, 0.0, refuge=(end + 1.0, 2.5)), frozenset())
    events: list = []
    again = y.step_aside(lp, t_rest + 0.1, stop, events)
    assert isinstance(again, Line) and isinstance(events[-1], RefugeTaken)
    assert y.aside.stage == "out"


def test_on_its_way_back_an_order_to_wait_stops_it_until_the_order_lets_it_go_on() -> None:
    """Driving back onto its leg, the robot's order turns to waiting for a robot where it
    goes back: it brakes to rest where it is, stays there while the order holds it (with
    nothing ahead of its lasers), and drives the rest of the way once the order lets it.
    (Driving on until its lasers stopped it, it stood 0.2 m from the robot it waited for.)"""
    import numpy as np

    from sim.yielding import Aside

    y = Yielder(CONFIG)
    lp = _run().plan.legs[0]
    y.aside = Aside(10.0, 10.0, 2.0, "back", s_back=10.0)
    line = Line.offset(lp, 10.0, 2.0, 10.0, 0.0, 0.0, CONFIG.rec, 0.0)  # back down to the leg
    assert y.step_aside(lp, 1.0, line, []) is None  # no order: on its way
    y.set_traffic(_order(1, 10.0), frozenset())
    stop = y.step_aside(lp, 2.0, line, [])
    assert isinstance(stop, Line) and y.aside.held and y.aside.ordered
    t_rest = stop.profile.t_end
    s_rest, v_rest, _ = stop.profile.at(t_rest)
    assert v_rest == 0.0 and s_rest < line.length
    nothing = np.zeros((0, 2))
    assert y.guard_aside(stop, t_rest + 0.1, nothing, 0.45, 0.3) is None  # still held
    assert y.step_aside(lp, t_rest + 0.2, stop, []) is None and y.aside.stage == "back"
    y.set_traffic(None, frozenset())
    assert y.step_aside(lp, t_rest + 0.3, stop, []) is None and not y.aside.ordered
    on = y.guard_aside(stop, t_rest + 0.4, nothing, 0.45, 0.3)
    assert on is not None and not y.aside.held
    assert math.isclose(on.profile.at(on.profile.t_end)[0], line.length)
