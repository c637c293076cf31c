"""The chart arrays and the ranges the charts use: pure numpy, checked without a browser."""

from __future__ import annotations

import numpy as np

from tests.web.messages import bare_pose, profile
from web import charts
from web.state import FleetState


def _track_with_profiles() -> FleetState:
    state = FleetState()
    state.apply(profile("planned", [0, 2, 8, 10], [0, 1, 1, 0]))
    state.apply(profile("reconfigured", [5, 6, 9], [0, 1.5, 0]))
    for k in range(40):
        t = 0.1 * k
        state.apply(
            bare_pose("r1", "m1", t, x=t, speed_mps=min(1.0, t / 2), mode="following",
                      margin_s=3.0 - t)
        )  # fmt: skip
    return state


def test_velocity_series_shares_one_sorted_x_and_is_nan_only_outside_each_span() -> None:
    track = _track_with_profiles().robots["r1"]
    s = charts.velocity_series(track)
    assert s.labels == ("planned", "reconfigured", "measured")
    assert np.all(np.diff(s.x) > 0)
    assert all(y.shape == s.x.shape for y in s.ys)
    for y in s.ys:
        finite = np.flatnonzero(np.isfinite(y))
        assert finite.size > 0
        # One contiguous finite run: uPlot would join across an inner NaN.
        assert np.all(np.isfinite(y[finite[0] : finite[-1] + 1]))
    planned, reconf, measured = s.ys
    assert planned[s.x == 8.0][0] == 1.0
    assert np.isnan(reconf[s.x < 5]).all() and reconf[s.x == 6.0][0] == 1.5
    assert np.isnan(measured[s.x > 3.95]).all()
    lo, hi = charts.VELOCITY.roomy_range(*s.finite_range())
    assert lo == 0.0 and hi >= 1.5


def test_reconfigured_profiles_chain_into_one_line_the_latest_winning() -> None:
    state = _track_with_profiles()
    state.apply(profile("reconfigured", [7, 8, 9.5], [0.5, 1.8, 0]))
    s = charts.velocity_series(state.robots["r1"])
    assert s.labels == ("planned", "reconfigured", "measured")
    reconf = s.ys[1]
    assert reconf[s.x == 6.0][0] == 1.5  # the first re-plan, before the second starts
    assert reconf[s.x == 8.0][0] == 1.8  # the second re-plan from its start on
    finite = np.flatnonzero(np.isfinite(reconf))
    assert np.all(np.isfinite(reconf[finite[0] : finite[-1] + 1]))


def test_margin_series_ends_at_the_latest_sample_and_ranges_below_zero() -> None:
    track = _track_with_profiles().robots["r1"]
    s = charts.margin_series(track)
    assert s.x[-1] == track.hist_t_s[-1]
    assert s.labels == ("margin", "deadline")
    assert np.all(s.ys[1] == 0)
    lo, hi = charts.MARGIN.roomy_range(*s.finite_range())
    assert lo < 0 < hi


def test_series_of_a_long_history_stay_small() -> None:
    state = FleetState()
    for k in range(3 * charts.MAX_POINTS):
        state.apply(bare_pose("r1", "m1", 0.1 * k, speed_mps=1.0, margin_s=1.0))
    track = state.robots["r1"]
    assert charts.velocity_series(track).x.size <= charts.MAX_POINTS + 1
    assert charts.margin_series(track).x.size <= charts.MAX_POINTS + 1


def test_empty_track_gives_plottable_ranges() -> None:
    state = FleetState()
    state.apply(bare_pose("r1", None, None))
    s = charts.velocity_series(state.robots["r1"])
    lo, hi = charts.VELOCITY.roomy_range(*s.finite_range())
    assert hi > lo
