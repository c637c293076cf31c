"""A plan with a deadline of its own: a late start recovered at the max limits, slack kept."""

from __future__ import annotations

import pytest

from sim.fabmap import load_map
from sim.planning import on_schedule, plan_mission
from sim.robot import RobotSim
from sim.types import MissionSpec, Pose, Waypoint

OPEN = load_map("open")
SPEC = MissionSpec(
    Pose(0.0, 0.0, 0.0), (Waypoint(40.0, 0.0, 0.0, 45.0), Waypoint(40.0, 30.0, 0.0, 40.0))
)


def run(deadline_s: float) -> tuple[float, float, float]:
    """(end [s since start], lateness, margin at the start) of SPEC due `deadline_s`."""
    plan = on_schedule(plan_mission(SPEC), deadline_s)
    robot = RobotSim(SPEC.start, OPEN)
    robot.start_mission(SPEC, "m", plan)
    margin0 = robot.telemetry().margin_s
    assert margin0 is not None
    while robot.mission_active:
        robot.step()
    final = robot.telemetry()
    assert final.t_s is not None and final.lateness_s is not None
    return final.t_s, final.lateness_s, margin0


def test_a_plan_on_its_own_schedule_is_the_same_plan_when_nothing_changes() -> None:
    plan = plan_mission(SPEC)
    assert on_schedule(plan, plan.deadline_s) is plan
    later = on_schedule(plan, plan.deadline_s + 30.0)
    assert later.legs is plan.legs and later.deadline_s == plan.deadline_s + 30.0
    assert later.margin_start_s == pytest.approx(plan.margin_start_s + 30.0)
    late = on_schedule(plan, plan.deadline_s - 10.0)
    assert late.legs[0].planned_start_s == pytest.approx(-10.0)
    assert on_schedule(late, late.deadline_s) is late  # idempotent


def test_a_late_start_is_recovered_at_the_max_limits() -> None:
    plan = plan_mission(SPEC)
    t_max = plan.min_duration_s
    assert t_max == pytest.approx(sum(leg.t_min_max_s for leg in plan.legs))
    # 5 s behind a schedule with 85 - t_max s of slack at the max limits: caught up
    end, lateness, margin0 = run(plan.deadline_s - 5.0)
    assert end == pytest.approx(plan.deadline_s - 5.0, abs=0.05) and lateness < 0.05
    assert margin0 == pytest.approx(plan.deadline_s - 5.0 - t_max, abs=1e-6)
    # further behind than the max limits can make up: it ends at the max limits' best
    end, lateness, margin0 = run(t_max - 12.0)
    assert end == pytest.approx(t_max, abs=0.1)
    assert lateness == pytest.approx(12.0, abs=0.1) and margin0 == pytest.approx(-12.0)


def test_slack_before_the_deadline_keeps_the_planned_profile() -> None:
    plan = plan_mission(SPEC)
    end, lateness, margin0 = run(plan.deadline_s + 20.0)
    assert end == pytest.approx(plan.deadline_s, abs=0.05) and lateness == 0.0
    assert margin0 == pytest.approx(plan.margin_start_s + 20.0)
