"""The navigator's state enum and the telemetry's mode spell the same values."""

from __future__ import annotations

from typing import get_args

from sim.navigator import Navigator, NavState
from sim.types import Mode


def test_every_state_is_a_mode_and_idle_is_the_only_other() -> None:
    assert {s.value for s in NavState} == set(get_args(Mode)) - {"idle"}


def test_every_state_of_a_running_mission_has_a_handler() -> None:
    assert set(Navigator._HANDLERS) == set(NavState) - {NavState.DONE}
