"""The robot end to end: tracking, obstacle decisions on crafted maps, policies, margin,
checkpoints, and the paper's scenarios."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
import pytest

from sim.fabmap import FabMap, load_map
from sim.planning import PlanError
from sim.robot import RobotSim
from sim.runner import simulate
from sim.scenarios import PAPER_FINAL_DELAY_S, paper_mission
from sim.types import Disturbance, MissionSpec, Obstacle, Pose, Rect, Waypoint

PAPER = load_map("paper")


def corridor(left_m: float | None, right_m: float | None) -> FabMap:
    """A 60 m straight aisle along +x; walls whose faces stand this far from the path."""
    walls = []
    if left_m is not None:
        walls.append(Rect(30.0, left_m + 0.5, 50.0, 1.0, 0.0, "equipment", "left row"))
    if right_m is not None:
        walls.append(Rect(30.0, -right_m - 0.5, 50.0, 1.0, 0.0, "equipment", "right row"))
    return FabMap("corridor", (-5.0, -10.0, 65.0, 10.0), tuple(walls))


def one_leg(
    width: float = 0.8, lifetime: float | None = 8.0, policy: str = "asap", duration: float = 60.0
) -> MissionSpec:
    return MissionSpec(
        start=Pose(0.0, 0.0, 0.0),
        waypoints=(Waypoint(50.0, 0.0, 0.0, duration),),
        policy="deadline" if policy == "deadline" else "asap",
        disturbances=(
            Disturbance(at_s=12.0, width_m=width, depth_m=0.8, lifetime_s=lifetime, ahead_m=3.0),
        ),
    )


@pytest.mark.parametrize(
    ("left", "right", "action"),
    [
        (None, None, "bypass_left"),  # open floor: the left is preferred
        (4.0, 4.0, "bypass_left"),
        (1.0, 4.0, "bypass_right"),  # equipment close on the left
        (1.0, 1.0, "wait"),  # a narrow aisle
    ],
)
def test_left_right_wait_from_the_map(left: float | None, right: float | None, action: str) -> None:
    r = simulate(one_leg(), corridor(left, right))
    assert [o["action"] for o in r.obstacles] == [action]
    assert r.status == "completed"
    assert r.legs[0]["actual_end_s"] > 0


def test_an_obstacle_wider_than_the_bypass_limit_is_waited_out() -> None:
    r = simulate(one_leg(width=6.0), corridor(None, None))
    assert [o["action"] for o in r.obstacles] == ["wait"]


def test_wait_lasts_as_long_as_the_obstacle() -> None:
    r = simulate(one_leg(lifetime=20.0), corridor(1.0, 1.0))
    waiting = [
        t for t, m in zip(r.timeline["t_s"], r.timeline["mode"], strict=True) if m == "waiting"
    ]
    # it appears at 12 s and stays 20 s; the robot needs a few seconds to stop in front of it,
    # and goes on once its lasers have seen the way clear for 0.5 s
    assert waiting[0] == pytest.approx(15.5, abs=1.0)
    assert waiting[-1] == pytest.approx(32.5, abs=0.2)


def test_removing_the_obstacle_lets_the_waiting_robot_go_on() -> None:
    fab = corridor(1.0, 1.0)
    spec = MissionSpec(Pose(0, 0, 0), (Waypoint(40.0, 0.0, 0.0, 60.0),))
    robot = RobotSim(spec.start, fab, seed=1)
    robot.start_mission(spec, "m")
    blocker = Obstacle("o1", Rect(20.0, 0.0, 0.8, 0.8, 0.0, "obstacle"), 0.0, None)
    world = [blocker]
    t, waited = 0.0, 0.0
    while robot.mission_active and t < 300:
        robot.step(world, t)
        t += 0.01
        if robot.telemetry().mode == "waiting":
            waited += 0.01
            if waited > 5.0:
                world = []  # an operator moved it away
    assert waited == pytest.approx(5.0 + 0.5, abs=0.15)  # and 0.5 s to see the way clear
    assert not robot.mission_active
    assert robot.telemetry().mode == "done"


def test_braking_for_an_obstacle_it_stops_at_a_traffic_hold_that_comes_first() -> None:
    """A robot braking for an obstacle its lasers saw far ahead, then told by the traffic
    rules to hold short of a stretch another robot was given, stops at the hold, not at
    the obstacle (it once kept driving to the obstacle, into the other robot's way)."""
    from sim.traffic import Hold, Yield

    fab = corridor(1.0, 1.0)
    spec = MissionSpec(Pose(0, 0, 0), (Waypoint(40.0, 0.0, 0.0, 60.0),))
    robot = RobotSim(spec.start, fab, seed=1)
    robot.start_mission(spec, "m")
    world = [Obstacle("o1", Rect(25.0, 0.0, 0.8, 0.8, 0.0, "obstacle"), 0.0, None)]
    t, hold_s = 0.0, None
    while t < 60.0:
        robot.step(world, t)
        t += 0.01
        mode = robot.telemetry().mode
        if hold_s is None and mode == "stopping":
            x = float(robot.true_state()[0])
            hold_s = x + 2.5  # room to stop at the recommended limits from 1 m/s or so
            order = Yield(
                "r",
                "b",
                Hold(1, hold_s, hold_s, 0.0),
                ((hold_s, 0.0), (30.0, 0.0)),
                "follow",
                t,
                t + 60.0,
                "behind b",
            )
            robot.set_traffic(order)
    assert hold_s is not None and hold_s < 25.0 - 0.4 - 0.6 - 0.4 - 1.0  # well short of it
    x, _, _, vx, *_ = robot.true_state()
    assert abs(float(vx)) < 0.02  # at rest
    assert float(x) <= hold_s + 0.05


def test_tracking_stays_within_5_cm_without_obstacles() -> None:
    r = simulate(paper_mission(1), PAPER)
    assert r.max_tracking_error_m < 0.05
    assert r.final_lateness_s == pytest.approx(0.0, abs=1e-6)
    assert [leg["actual_end_s"] for leg in r.legs] == pytest.approx([60.0, 120.0, 180.0], abs=0.02)
    assert max(r.timeline["v_ref_mps"]) <= 1.36


def test_paper_scenarios_within_tolerance() -> None:
    actions = {}
    for n in (1, 2, 3, 4):
        r = simulate(paper_mission(n), PAPER)
        tol = 0.5 if n <= 2 else 2.0
        assert r.final_lateness_s == pytest.approx(PAPER_FINAL_DELAY_S[n], abs=tol), n
        assert r.max_tracking_error_m < 0.05
        assert r.peak_speed_mps < 1.85  # the max limit, plus what tracking adds
        actions[n] = [o["action"] for o in r.obstacles]
        assert all(math.isfinite(m) for m in r.timeline["margin_s"] if m is not None)
    assert actions == {
        1: [],
        2: ["bypass_left", "wait", "bypass_right"],
        3: ["bypass_left", "wait", "bypass_right"],
        4: ["bypass_left", "wait"],
    }


def test_deadline_policy_ends_the_leg_on_time_with_a_lower_peak() -> None:
    fab = corridor(1.0, 1.0)
    asap = simulate(one_leg(lifetime=12.0, duration=60.0), fab)
    deadline = simulate(one_leg(lifetime=12.0, duration=60.0, policy="deadline"), fab)
    for r in (asap, deadline):
        assert r.final_lateness_s == pytest.approx(0.0, abs=0.05)
    after = [
        v
        for t, v in zip(deadline.timeline["t_s"], deadline.timeline["v_ref_mps"], strict=True)
        if t > 30
    ]
    after_asap = [
        v for t, v in zip(asap.timeline["t_s"], asap.timeline["v_ref_mps"], strict=True) if t > 30
    ]
    assert max(after) < max(after_asap)


def test_a_delay_not_absorbed_carries_into_the_next_leg() -> None:
    fab = corridor(1.0, 1.0)
    spec = MissionSpec(
        Pose(0, 0, 0),
        (Waypoint(25.0, 0.0, 0.0, 25.0), Waypoint(50.0, 0.0, 0.0, 40.0)),
        disturbances=(
            Disturbance(at_s=8.0, width_m=0.8, depth_m=0.8, lifetime_s=10.0, ahead_m=3.0),
        ),
    )
    r = simulate(spec, fab)
    assert r.legs[0]["lateness_s"] > 1.0  # leg 1 could not absorb it
    assert r.legs[1]["lateness_s"] == pytest.approx(0.0, abs=0.05)  # leg 2 did


def _random_mission(rng: np.random.Generator) -> MissionSpec:
    pts = [(0.0, 0.0)]
    wps = []
    for _ in range(int(rng.integers(1, 4))):
        ang, dist = rng.uniform(-math.pi, math.pi), rng.uniform(10.0, 35.0)
        x, y = pts[-1][0] + dist * math.cos(ang), pts[-1][1] + dist * math.sin(ang)
        pts.append((x, y))
        from sim.profiles import REC, t_min

        wps.append(Waypoint(x, y, 0.0, t_min(dist, REC) + float(rng.uniform(0.0, 12.0))))
    dists = []
    for _ in range(int(rng.integers(1, 3))):
        dists.append(
            Disturbance(
                at_s=float(rng.uniform(2.0, sum(w.duration_s for w in wps) * 0.7)),
                width_m=float(rng.choice([0.6, 0.8, 5.0])),
                depth_m=0.8,
                lifetime_s=float(rng.uniform(3.0, 25.0)),
                ahead_m=float(rng.uniform(2.0, 4.5)),
            )
        )
    return MissionSpec(Pose(0, 0, 0), tuple(wps), "asap", tuple(dists))


@pytest.mark.parametrize("seed", range(8))
def test_margin_is_honest_once_the_last_obstacle_has_cleared(seed: int) -> None:
    rng = np.random.default_rng(seed)
    spec = _random_mission(rng)
    r = simulate(spec, load_map("open"), seed=seed)
    cleared = [e.t_s for e in r.events if e.kind == "obstacle_cleared"]
    detected = [e.t_s for e in r.events if e.kind == "obstacle_detected"]
    t_last = 0.0 if not cleared or len(cleared) != len(detected) else cleared[-1]
    after = [
        m
        for t, m in zip(r.timeline["t_s"], r.timeline["margin_s"], strict=True)
        if t > t_last + 0.2 and m is not None
    ]
    assert after, "no margin sampled after the last obstacle"
    assert max(0.0, -after[0]) == pytest.approx(r.final_lateness_s, abs=0.5)


def test_checkpoint_resumes_exactly() -> None:
    spec = paper_mission(2)
    a = RobotSim(spec.start, PAPER, seed=3)
    a.start_mission(spec, "m")
    world: list[Obstacle] = []
    for k in range(3500):  # into the first bypass
        out = a.step(world, k * 0.01)
        world.extend(out.spawned)
    b = RobotSim.restore(a.checkpoint(), PAPER)
    for k in range(3500, 6000):
        a.step(world, k * 0.01)
        b.step(world, k * 0.01)
    assert a.true_state() == b.true_state()
    assert a.telemetry() == b.telemetry()


def test_a_mission_must_start_where_the_robot_is() -> None:
    robot = RobotSim(Pose(5.0, 5.0, 0.0), PAPER)
    with pytest.raises(ValueError, match="the robot is at"):
        robot.start_mission(paper_mission(1), "m")


def test_infeasible_mission_names_each_bad_leg() -> None:
    spec = MissionSpec(
        Pose(0, 0, 0), (Waypoint(50.0, 50.0, 0.0, 40.0), Waypoint(90.0, 0.0, 0.0, 45.0))
    )
    with pytest.raises(PlanError) as exc:
        RobotSim(spec.start, PAPER).start_mission(spec, "m")
    messages = [p.message for p in exc.value.problems]
    assert messages == [
        "leg 1 needs at least 55.88 s at the recommended limits; 40 s was planned",
        "leg 2 needs at least 50.97 s at the recommended limits; 45 s was planned",
    ]


def test_heading_follows_the_waypoints() -> None:
    spec = MissionSpec(
        Pose(0, 0, 0), (Waypoint(30.0, 0.0, 1.2, 40.0), Waypoint(30.0, 20.0, -0.5, 30.0))
    )
    r = simulate(spec, load_map("open"))
    assert r.final_lateness_s == pytest.approx(0.0, abs=1e-6)
    assert r.max_tracking_error_m < 0.05
    at_40 = r.timeline["t_s"].index(40.0)
    assert r.timeline["theta"][at_40] == pytest.approx(1.2, abs=0.02)
    assert r.timeline["theta"][-1] == pytest.approx(-0.5, abs=0.02)


def test_another_missions_scripted_obstacle_is_not_met() -> None:
    fab = corridor(1.0, 1.0)
    spec = MissionSpec(Pose(0, 0, 0), (Waypoint(40.0, 0.0, 0.0, 60.0),))
    rect = Rect(20.0, 0.0, 0.8, 0.8, 0.0, "obstacle")
    theirs = Obstacle("other-d0", rect, 0.0, None, owner="other")
    mine = Obstacle("m-d0", rect, 0.0, None, owner="m")
    for world, blocked in (([theirs], False), ([mine], True)):
        robot = RobotSim(spec.start, fab, seed=1)
        robot.start_mission(spec, "m")
        modes = set()
        for k in range(3000):
            robot.step(world, k * 0.01)
            modes.add(robot.telemetry().mode)
        assert ("waiting" in modes) is blocked


def test_someone_stepping_into_the_bypass_stops_the_robot_until_they_leave() -> None:
    spec = MissionSpec(
        Pose(0, 0, 0),
        (Waypoint(50.0, 0.0, 0.0, 60.0),),
        disturbances=(
            Disturbance(at_s=12.0, width_m=0.8, depth_m=0.8, lifetime_s=None, ahead_m=3.0),
            # a person steps onto the bypass line while the robot is stepping aside
            Disturbance(at_s=17.0, width_m=0.4, depth_m=0.3, lifetime_s=6.0, x=14.4, y=1.0),
        ),
    )
    r = simulate(spec, corridor(None, None))
    kinds = [e.kind for e in r.events]
    assert "bypass_held" in kinds and "bypass_resumed" in kinds
    held = next(e.t_s for e in r.events if e.kind == "bypass_held")
    resumed = next(e.t_s for e in r.events if e.kind == "bypass_resumed")
    assert resumed == pytest.approx(23.0 + 0.5, abs=0.2)  # it left at 23 s, seen clear 0.5 s
    for t, x, y in zip(r.timeline["t_s"], r.timeline["x"], r.timeline["y"], strict=True):
        if held + 1.5 < t < resumed:
            assert math.hypot(x - 14.4, y - 1.0) > 1.2  # stopped well short of the person
    assert [o["action"] for o in r.obstacles] == ["bypass_left"]
    assert r.final_lateness_s == pytest.approx(0.0, abs=0.05)


def _near_the_end(x_m: float, lifetime_s: float) -> MissionSpec:
    """Two legs of 20 m along the aisle; an obstacle on the first, `x_m` along it."""
    return MissionSpec(
        Pose(0, 0, 0),
        (Waypoint(20.0, 0.0, 0.0, 40.0), Waypoint(40.0, 0.0, 0.0, 30.0)),
        disturbances=(
            Disturbance(at_s=5.0, width_m=0.8, depth_m=0.8, lifetime_s=lifetime_s, x=x_m, y=0.0),
        ),
    )


def test_an_obstacle_near_the_end_of_a_leg_is_bypassed_where_the_map_allows() -> None:
    # its far side is 1.1 m short of the waypoint: closer than the depth the robot assumes
    r = simulate(_near_the_end(18.5, 30.0), corridor(None, None))
    assert [o["action"] for o in r.obstacles] == ["bypass_left"]
    assert r.final_lateness_s == pytest.approx(0.0, abs=0.05)
    narrow = simulate(_near_the_end(18.5, 30.0), corridor(1.0, 1.0))
    assert [o["action"] for o in narrow.obstacles] == ["wait"]


def test_a_bypass_waits_beside_a_waypoint_that_the_obstacle_occupies() -> None:
    r = simulate(_near_the_end(20.3, 50.0), corridor(None, None))
    assert [o["action"] for o in r.obstacles] == ["bypass_left"]
    held = [e for e in r.events if e.kind == "bypass_held"]
    resumed = [e for e in r.events if e.kind == "bypass_resumed"]
    assert [e.stage for e in held] == ["back"] and len(resumed) == 1
    assert resumed[0].t_s == pytest.approx(55.0 + 0.5, abs=0.2)  # it left at 55 s
    for t, y in zip(r.timeline["t_s"], r.timeline["y"], strict=True):
        if held[0].t_s < t < resumed[0].t_s:
            assert y > 0.8  # aside, clear of the obstacle on the waypoint
    assert r.legs[0]["actual_end_s"] > 55.5 and len(r.legs) == 2


def test_an_obstacle_seen_while_slow_is_approached_at_speed() -> None:
    # 3 m ahead 0.5 s after the start: the robot used to crawl to it at 0.175 m/s for 14 s
    spec = MissionSpec(
        Pose(0, 0, 0),
        (Waypoint(50.0, 50.0, 0.0, 60.0),),
        disturbances=(
            Disturbance(at_s=0.5, width_m=0.8, depth_m=0.8, lifetime_s=20.0, ahead_m=3.0),
        ),
    )
    r = simulate(spec, load_map("open"))
    stopping = [
        t for t, m in zip(r.timeline["t_s"], r.timeline["mode"], strict=True) if m == "stopping"
    ]
    assert stopping[-1] - stopping[0] < 5.0  # the time-optimal approach takes 4.8 s
    assert [o["action"] for o in r.obstacles] == ["bypass_left"]
    assert min(m for m in r.timeline["margin_s"] if m is not None) > -0.01  # no alert
    assert r.final_lateness_s == pytest.approx(0.0, abs=0.05)  # the bypass is absorbed


def test_deadline_ends_scenario_3_as_asap_does_with_the_obstacles_where_asap_met_them() -> None:
    spec = paper_mission(3)
    met: dict[str, Obstacle] = {}

    def keep(robot: RobotSim, world: Sequence[Obstacle], t_s: float) -> None:
        for o in world:
            met.setdefault(o.id, o)

    asap = simulate(spec, PAPER, observe=keep)
    placed = tuple(
        Disturbance(
            at_s=d.at_s,
            width_m=d.width_m,
            depth_m=d.depth_m,
            lifetime_s=d.lifetime_s,
            x=o.rect.cx,
            y=o.rect.cy,
            yaw_rad=o.rect.yaw,
        )
        for d, o in zip(spec.disturbances, met.values(), strict=True)
    )
    deadline = simulate(
        MissionSpec(spec.start, spec.waypoints, "deadline", placed), PAPER, observe=None
    )
    assert [o["action"] for o in deadline.obstacles] == ["bypass_left", "wait", "bypass_right"]
    assert deadline.final_lateness_s == pytest.approx(asap.final_lateness_s, abs=1.0)


def test_deadline_ends_the_papers_scenario_3_within_a_second_of_asap() -> None:
    """Issue's case: the obstacles placed ahead of the robot wherever it is at their time.
    Leg 2 starts 8 s late; coasting to its planned end left the robot behind the plan when
    the second obstacle blocked it (12.83 s late against 8.91 s)."""
    spec = paper_mission(3)
    asap = simulate(spec, PAPER, observe=None)
    deadline = simulate(
        MissionSpec(spec.start, spec.waypoints, "deadline", spec.disturbances), PAPER, observe=None
    )
    assert [o["action"] for o in deadline.obstacles] == ["bypass_left", "wait", "bypass_right"]
    assert deadline.final_lateness_s == pytest.approx(asap.final_lateness_s, abs=1.0)
    assert len(deadline.legs) == 3


def _along_paper_route(x: float, y: float) -> float:
    """[m] along the paper's route: at the nearest point of its nearest leg."""
    from sim.scenarios import ROUTE

    best, along, start = math.inf, 0.0, 0.0
    for (ax, ay), (bx, by) in itertools.pairwise(ROUTE):
        length = math.dist((ax, ay), (bx, by))
        ux, uy = (bx - ax) / length, (by - ay) / length
        s = min(max((x - ax) * ux + (y - ay) * uy, 0.0), length)
        d = math.hypot(x - (ax + ux * s), y - (ay + uy * s))
        if d < best:
            best, along = d, start + s
        start += length
    return along


@pytest.mark.parametrize("scenario", [2, 3])
def test_a_late_robot_meets_each_scenario_obstacle_where_the_paper_has_it(scenario: int) -> None:
    """The scenarios' obstacles step in at their time, or once the robot has come to where
    the paper's robot meets them: on its own the robot is there at each obstacle's time
    (so the paper's results stand), and a robot held up by others (in a shared world) meets
    each at its place, not the last leg's, meant to be bypassed, in the narrow aisle."""
    import dataclasses

    from sim.mission import MissionRun
    from sim.scenarios import PAPER_PLACE_M

    spec = paper_mission(scenario)
    timed = dataclasses.replace(
        spec, disturbances=tuple(dataclasses.replace(d, at_m=None) for d in spec.disturbances)
    )
    solo = simulate(timed, PAPER, observe=None)
    t = np.asarray(solo.timeline["t_s"])
    for d, place in zip(spec.disturbances, PAPER_PLACE_M[scenario], strict=True):
        i = int(np.searchsorted(t, d.at_s))
        x, y = solo.timeline["x"][i], solo.timeline["y"][i]
        assert _along_paper_route(x, y) == pytest.approx(place, abs=0.05)
        assert d.at_m is not None and place - 0.5 < d.at_m < place
    robot = RobotSim(spec.start, load_map("paper"))
    run = MissionRun.start("m", spec, robot.start_mission(spec, "m"), 0.0, robot.config.max)
    for k, d in enumerate(spec.disturbances):
        assert d.at_m is not None
        assert run.due_disturbances(300.0, d.at_m - 0.1) == []
        assert run.due_disturbances(300.0, d.at_m + 0.01) == [(k, d)]
