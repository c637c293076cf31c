"""The navigator's events (sim/events.py): one type per kind, and their wire form."""

from __future__ import annotations

import math
from typing import get_args

from sim import events
from sim.causes import Cause
from sim.events import NavEvent, ObstacleDetected, SpeedProfile, YieldEnded, YieldStarted, wire


def test_each_kind_is_one_type() -> None:
    kinds = [t.kind for t in get_args(NavEvent)]
    assert len(set(kinds)) == len(kinds) == 13


def test_the_wire_rounds_as_the_history_has_it_and_names_the_cause() -> None:
    ev = ObstacleDetected(
        30.0, 1, 3.47249, 1.253349, 2.394449, Cause.of_obstacle("m-d0"), 25.0004, -0.0
    )
    assert wire(ev) == (
        "obstacle_detected",
        {
            "leg": 1,
            "distance_m": 3.472,
            "speed_mps": 1.2533,
            "stop_in_m": 2.3944,
            "cause": "obstacle:m-d0",
            "x": 25.0,
            "y": -0.0,
        },
    )
    assert wire(ObstacleDetected(1.0, 2, 1.0, 0.5, 0.4, None, 0.0, 0.0))[1]["cause"] == "unknown"


def test_keys_that_the_struct_spells_otherwise() -> None:
    started = YieldStarted(5.0, 2, "", "reserve", "its grant", 1.23456, -math.inf)
    assert list(wire(started)[1]) == [
        "leg", "for_robot", "kind", "reason", "hold_in_m", "release_t_s"
    ]  # fmt: skip
    assert wire(started)[1]["kind"] == "reserve" and wire(started)[1]["release_t_s"] == -math.inf
    kind, data = wire(SpeedProfile(0.5, "reconfigured", (0.5, 2.0), (1.0, 0.0)))
    assert (kind, data) == (
        "profile",
        {"reason": "reconfigured", "t_s": [0.5, 2.0], "v_mps": [1.0, 0.0]},
    )
    assert wire(YieldEnded(9.0, None, 1.5)) == ("yield_ended", {"for_robot": None, "delay_s": 1.5})
    assert events.RefugeLeft(1.0, 3).kind == "refuge_left"
