"""The booking of a mission's lateness to its causes (`service.fleet.causes`)."""

from __future__ import annotations

import pytest

from service.fleet.causes import UNCONFIRMED, UNKNOWN, Attribution


def _shares(a: Attribution, lateness_s: float) -> dict[str, float]:
    return {c.cause: round(c.lateness_share_s, 6) for c in a.final(lateness_s)}


def test_a_wait_decided_ahead_books_the_margin_it_lowers_to_the_robot_waited_for() -> None:
    a = Attribution()
    a.sample(-1.0)  # late for no known reason
    a.expect("robot:b", "aisle")  # the rules tell it to wait for b: the margin drops
    a.sample(-9.0)
    a.begin("robot:b", "aisle")  # it brakes for b: the same cause goes on
    a.sample(-12.0)
    a.end("robot:b", 11.0)
    assert a.current == UNKNOWN
    assert _shares(a, 12.0) == {"unknown": 1.0, "robot:b": 11.0}


def test_a_wait_withdrawn_before_it_began_books_what_follows_to_unknown() -> None:
    a = Attribution()
    a.expect("robot:b")
    a.sample(-4.0)
    a.expect(None)  # the order went: b's share stays, what follows is unknown
    assert a.current == UNKNOWN
    a.sample(-6.0)
    assert _shares(a, 6.0) == {"unknown": 2.0, "robot:b": 4.0}


def test_an_obstacle_at_work_keeps_its_bookings_when_a_wait_is_decided() -> None:
    a = Attribution()
    a.begin("obstacle:o1", None)
    a.expect("robot:b")
    a.sample(-5.0)
    a.expect(None)  # withdrawing a wait that never took over changes nothing
    a.sample(-7.0)
    assert a.current == "obstacle:o1"
    assert _shares(a, 7.0) == pytest.approx({"obstacle:o1": 7.0})


def test_a_wait_for_another_robot_replaces_the_one_decided_before() -> None:
    a = Attribution()
    a.expect("robot:b")
    a.sample(-2.0)
    a.expect("robot:c")
    a.sample(-5.0)
    assert _shares(a, 5.0) == {"robot:c": 3.0, "robot:b": 2.0}


def test_a_wait_begun_before_the_rules_named_its_robot_is_that_robots_once_named() -> None:
    """A robot starting a mission waits for the rules' first decision on its route (a
    yield for nobody yet); the decision then holds it for b, and the robot waits on as one
    wait that ends as a wait for b: all of it is b's (through `ontime serve`, all of it
    went to the unconfirmed wait, and none to b)."""
    a = Attribution()
    a.sample(-1.0)
    a.begin(UNCONFIRMED, "aisle")
    a.expect("robot:b", "aisle")  # another cause at work: it does not take over
    a.sample(-20.0)
    a.confirm("robot:b")  # the wait ended, for b
    a.end(a.current, 19.0)
    a.sample(-21.0)
    assert _shares(a, 21.0) == {"unknown": 2.0, "robot:b": 19.0}
    assert a.delays == {"robot:b": 19.0}


def test_a_wait_for_a_robot_just_after_the_first_decisions_wait_takes_what_it_showed() -> None:
    """The rules' first decision ends the wait for it (unnamed) with an order to wait for b
    a little further on: the margin shows b's wait at once, before the robot begins it; that
    drop is b's, not unknown (through `ontime serve`, b got none of the lateness)."""
    a = Attribution()
    a.begin(UNCONFIRMED, None)
    a.sample(-3.0)
    a.end(UNCONFIRMED, 3.0)
    a.unconfirmed_ended(20.8)
    a.sample(-30.0)  # b's wait predicted
    a.begin("robot:b", None)
    a.begun_after_release("robot:b", 22.7, 5.0)
    a.sample(-30.0)
    a.end("robot:b", 67.0)
    assert _shares(a, 30.0) == {"robot:": 3.0, "robot:b": 27.0}
    late = Attribution()
    late.unconfirmed_ended(0.0)
    late.sample(-4.0)
    late.begin("robot:c", None)
    late.begun_after_release("robot:c", 40.0, 5.0)  # long after: not its sequel
    assert _shares(late, 4.0) == {"unknown": 4.0}
