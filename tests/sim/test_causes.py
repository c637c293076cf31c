"""The cause of a delay (sim/causes.py): its wire form, parsed back."""

from __future__ import annotations

import pytest

from sim.causes import Cause, text_of
from sim.shared import robot_obstacle_id, robot_of


def test_a_cause_is_spelled_kind_colon_id_and_parsed_back() -> None:
    for cause in (Cause.of_robot("amr-4"), Cause.of_obstacle("m-3f2a-d1"), Cause.of_robot("a:b")):
        assert Cause.parse(str(cause)) == cause
    assert str(Cause.of_robot("b")) == "robot:b"
    assert Cause.of_robot("b").robot_id == "b" and Cause.of_obstacle("b").robot_id is None
    assert text_of(None) == "unknown" and text_of(Cause.of_obstacle("x")) == "obstacle:x"


@pytest.mark.parametrize("text", ["unknown", "start", "queue:m-1", "robot", "robots:b", ""])
def test_anything_else_is_no_robot_and_no_obstacle(text: str) -> None:
    assert Cause.parse(text) is None


def test_a_robots_footprint_is_named_by_its_cause() -> None:
    assert robot_obstacle_id("b") == "robot:b" and robot_of("robot:b") == "b"
    assert robot_of("m-1-d0") is None and robot_of("obstacle:robot:b") is None
