"""Profiles: closed form against ruckig, limits, exact arrival, the paper's t_min."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim import profiles, ruckig_profiles
from sim.profiles import MAX, REC, InfeasibleError, Limits, Profile

PAPER_LEGS_M = (math.hypot(50, 50), math.hypot(40, 50), math.hypot(60, 1))

lengths = st.floats(min_value=0.05, max_value=400.0)
speeds = st.floats(min_value=0.0, max_value=1.36)
slack = st.floats(min_value=0.0, max_value=200.0)


def _sampled(p: Profile, n: int = 400) -> list[tuple[float, float, float, float]]:
    out = []
    for i in range(n + 1):
        t = p.t0 + p.duration * i / n
        s, v, a = p.at(t)
        out.append((t, s, v, a))
    return out


def _within(p: Profile, lim: Limits, tol: float = 1e-9) -> None:
    for _, s, v, a in _sampled(p):
        assert all(map(math.isfinite, (s, v, a)))
        assert -tol <= v <= lim.v_mps + tol
        assert -lim.d_mps2 - tol <= a <= lim.a_mps2 + tol


def test_t_min_at_the_stated_parameters() -> None:
    assert [round(profiles.t_min(d, REC), 2) for d in PAPER_LEGS_M] == [55.88, 50.97, 48.01]


def test_paper_t_min_column_is_reproduced_with_v_rec_1_30() -> None:
    lim = Limits(1.30, 0.35, 0.35)
    ours = [profiles.t_min(d, lim) for d in PAPER_LEGS_M]
    assert ours == pytest.approx([58.2, 53.0, 49.8], abs=0.1)


def test_planned_profile_uses_the_lowest_cruise_speed() -> None:
    p = profiles.rest_to_rest(PAPER_LEGS_M[0], 60.0, REC)
    assert p.t_end == pytest.approx(60.0, abs=1e-9)
    assert p.s_end == pytest.approx(PAPER_LEGS_M[0], abs=1e-9)
    # any lower cruise speed with the same accelerations could not end in 60 s
    vc = p.v_peak
    assert vc == pytest.approx(1.2533, abs=1e-4)
    _within(p, REC)


def test_infeasible_leg_says_by_how_much() -> None:
    with pytest.raises(InfeasibleError, match=r"at least 50\.97 s") as exc:
        profiles.rest_to_rest(PAPER_LEGS_M[1], 45.0, REC)
    assert exc.value.needed_s == pytest.approx(50.967, abs=1e-3)


@settings(max_examples=200, deadline=None)
@given(length=lengths, extra=slack)
def test_rest_to_rest_closed_form_equals_ruckig(length: float, extra: float) -> None:
    duration = profiles.t_min(length, REC) + extra
    ours = profiles.rest_to_rest(length, duration, REC)
    theirs = ruckig_profiles.rest_to_rest(length, duration, REC)
    assert ours.t_end == pytest.approx(duration, abs=1e-7)
    assert theirs.t_end == pytest.approx(duration, abs=1e-6)
    assert ours.s_end == pytest.approx(length, abs=1e-7)
    _within(ours, REC)
    for i in range(41):
        t = duration * i / 40
        assert ours.at(t)[0] == pytest.approx(theirs.at(t)[0], abs=2e-4 * max(1.0, length))


@settings(max_examples=200, deadline=None)
@given(length=lengths, s_frac=st.floats(0.0, 0.95), v0=speeds)
def test_min_time_from_a_moving_state_equals_ruckig(
    length: float, s_frac: float, v0: float
) -> None:
    s0 = length * s_frac
    if v0 * v0 / (2 * MAX.d_mps2) > length - s0:  # cannot stop in time: no limit-abiding answer
        return
    ours = profiles.min_time(s0, v0, length, MAX)
    theirs = ruckig_profiles.min_time(s0, v0, length, MAX)
    assert ours.duration == pytest.approx(theirs.duration, abs=1e-6)
    assert profiles.min_time_s(s0, v0, length, MAX) == pytest.approx(ours.duration, abs=1e-9)
    assert ours.s_end == pytest.approx(length, abs=1e-7)
    assert abs(ours.v_end) < 1e-9
    _within(ours, MAX)


@settings(max_examples=200, deadline=None)
@given(length=lengths, s_frac=st.floats(0.0, 0.95), v0=speeds, extra=slack)
def test_fit_duration_arrives_exactly_and_agrees_with_ruckig(
    length: float, s_frac: float, v0: float, extra: float
) -> None:
    s0 = length * s_frac
    if v0 * v0 / (2 * MAX.d_mps2) > length - s0:
        return
    duration = profiles.min_time_s(s0, v0, length, MAX) + extra
    ours = profiles.fit_duration(s0, v0, length, duration, MAX)
    assert ours.duration == pytest.approx(duration, abs=1e-7)
    assert ours.s_end == pytest.approx(length, abs=1e-6)
    _within(ours, MAX)
    if duration < ruckig_profiles.MAX_DURATION_S:
        theirs = ruckig_profiles.fit_duration(s0, v0, length, duration, MAX)
        assert theirs.duration == pytest.approx(duration, abs=1e-6)
        # both choose the lowest peak speed that arrives on time
        assert ours.v_peak == pytest.approx(theirs.v_peak, abs=1e-4)  # ruckig: ~1e-5 near triangles


@settings(max_examples=300, deadline=None)
@given(
    length=st.floats(5.0, 200.0),
    extra=st.floats(0.0, 60.0),
    t_frac=st.floats(0.0, 1.0),
    s_frac=st.floats(0.0, 1.0),
    v0=speeds,
)
def test_catch_up_rejoins_the_plan_or_ends_as_early_as_possible(
    length: float, extra: float, t_frac: float, s_frac: float, v0: float
) -> None:
    plan = profiles.rest_to_rest(length, profiles.t_min(length, REC) + extra, REC)
    t0 = plan.t_end * t_frac
    s_plan, v_plan, _ = plan.at(t0)
    s0 = s_plan * s_frac  # behind the plan (a delay to recover), and no faster than it
    v0 = min(v0, v_plan)
    if v0 * v0 / (2 * MAX.d_mps2) > length - s0:
        return
    rec = profiles.catch_up(plan, s0, v0, t0, length, MAX)
    _within(rec, MAX, tol=1e-7)
    assert rec.s_end == pytest.approx(length, abs=1e-6)
    fastest = profiles.min_time_s(s0, v0, length, MAX)
    if t0 + fastest >= plan.t_end:
        assert rec.t_end == pytest.approx(t0 + fastest, abs=1e-6)  # late: as fast as it can
    else:
        assert rec.t_end == pytest.approx(plan.t_end, abs=1e-6)  # on time
        if (
            profiles.t_min(length, REC) + extra - plan.v_peak * (1 / REC.a_mps2 + 1 / REC.d_mps2)
            < 1e-6
        ):
            return  # a leg too short to cruise: it ends on time, not on the plan's curve
        # never ahead of the plan, and once joined it stays on it
        joined = False
        for t, s, v, _ in _sampled(rec):
            sp, vp, _ = plan.at(t)
            assert s <= sp + 1e-6, (length, extra, t0, s0, v0, t)
            close = abs(s - sp) < 1e-6 and abs(v - vp) < 1e-6
            assert close or not joined
            joined = joined or close


def test_catch_up_meets_the_plan_in_its_cruise() -> None:
    plan = profiles.rest_to_rest(PAPER_LEGS_M[0], 60.0, REC)
    rec = profiles.catch_up(plan, 20.0, 0.0, 25.0, PAPER_LEGS_M[0], MAX)
    assert rec.v_peak == pytest.approx(MAX.v_mps)
    # after the meeting point the two coincide
    for t in (50.0, 55.0, 58.0, 59.9):
        assert rec.at(t)[0] == pytest.approx(plan.at(t)[0], abs=1e-6)


def test_the_approach_speeds_up_when_the_stop_point_is_far() -> None:
    # the crawl: 0.175 m/s just after a leg's start, the stop point 2.4 m ahead
    p = profiles.stop_at(0.0, 0.175, 2.4, REC, 0.5, brake_mps2=1.0)
    assert p.s_end == pytest.approx(2.4, abs=1e-9)
    assert p.v_end == pytest.approx(0.0, abs=1e-12)
    assert p.duration == pytest.approx(4.79, abs=0.01)  # not 2.4 / 0.175 = 13.7 s
    assert p.v_peak > 0.9
    _within(p, REC)


def test_the_approach_brakes_at_d_when_just_far_enough_and_harder_when_closer() -> None:
    v0 = 1.2
    at_d = profiles.stop_at(10.0, v0, 10.0 + v0 * v0 / (2 * REC.d_mps2), REC, 5.0, 1.0)
    assert at_d.accels == pytest.approx((-REC.d_mps2,))
    close = profiles.stop_at(10.0, v0, 10.5, REC, 5.0, brake_mps2=1.0)
    assert min(close.accels) == pytest.approx(-1.0)  # brakes as hard as allowed


@settings(max_examples=200, deadline=None)
@given(dist=st.floats(0.01, 12.0), v0=st.floats(0.0, 1.8))
def test_the_approach_is_time_optimal_and_never_passes_the_stop_point(
    dist: float, v0: float
) -> None:
    p = profiles.stop_at(3.0, v0, 3.0 + dist, REC, 0.0, brake_mps2=1.0)
    assert abs(p.v_end) < 1e-9
    for _, s, v, a in _sampled(p):
        assert s <= 3.0 + max(dist, v0 * v0 / 2.0) + 1e-9
        assert v >= -1e-9
        assert a <= REC.a_mps2 + 1e-12 and a >= -1.0 - 1e-12
    if v0 * v0 < 2 * REC.d_mps2 * dist:  # it can stop in time: time-optimal, exactly there
        assert p.s_end == pytest.approx(3.0 + dist, abs=1e-7)
        if v0 <= REC.v_mps:
            theirs = ruckig_profiles.min_time(3.0, v0, 3.0 + dist, REC)
            assert p.duration == pytest.approx(theirs.duration, abs=1e-6)
            _within(p, REC)


def test_ruckig_errors_are_ours() -> None:
    with pytest.raises(ruckig_profiles.RuckigError, match="over ruckig's limit"):
        ruckig_profiles.rest_to_rest(10_000.0, 8000.0, REC)


def test_ruckig_is_never_asked_to_overshoot_and_reverse() -> None:
    with pytest.raises(ruckig_profiles.RuckigError, match="overshoot"):
        ruckig_profiles.min_time(9.5, 1.5, 10.0, MAX)


def test_ruckig_finite_jerk_is_smooth_and_on_time() -> None:
    traj = ruckig_profiles.smooth(0.0, 0.0, 50.0, REC, jerk_mps3=0.5, duration_s=60.0)
    assert traj.duration == pytest.approx(60.0)
    p, v, _ = traj.at_time(60.0)
    assert p[0] == pytest.approx(50.0, abs=1e-6)
    assert abs(v[0]) < 1e-6


def test_time_at_inverts_position() -> None:
    p = profiles.rest_to_rest(30.0, 40.0, REC, t0=10.0)
    for t in (10.5, 20.0, 45.0, 49.9):
        assert p.time_at(p.at(t)[0]) == pytest.approx(t, abs=1e-6)
