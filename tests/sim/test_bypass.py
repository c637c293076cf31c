"""The watch that the way has been seen clear (sim/bypass.py), without a robot."""

from __future__ import annotations

from sim.bypass import ClearWatch
from sim.params import NavParams

CLEAR_S = NavParams().clear_s
SCAN_S = 0.1  # [s] the lasers' period


def test_one_clear_scan_is_not_enough_the_way_must_stay_clear_for_clear_s() -> None:
    watch = ClearWatch()
    scans = [k * SCAN_S for k in range(round(CLEAR_S / SCAN_S) + 1)]
    seen = [watch.seen_clear(tau, None, CLEAR_S) for tau in scans]
    assert seen == [False] * (len(scans) - 1) + [True]
    assert watch.since_s is None  # once seen clear, the watch starts again


def test_a_hit_in_between_starts_the_watch_again() -> None:
    watch = ClearWatch()
    assert not watch.seen_clear(0.0, None, CLEAR_S)
    assert not watch.seen_clear(CLEAR_S - SCAN_S, 2.0, CLEAR_S)  # someone between two beams
    assert watch.since_s is None
    assert not watch.seen_clear(CLEAR_S, None, CLEAR_S)
    assert watch.seen_clear(2 * CLEAR_S, None, CLEAR_S)
