"""The booking of a mission's lateness to its causes (`service.fleet.causes`)."""

from __future__ import annotations

import pytest

from service.fleet.causes import UNKNOWN, Attribution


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
