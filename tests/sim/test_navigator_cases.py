"""The navigator on generated missions and obstacles: clearance, stop time, limits, margin."""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from sim import profiles
from sim.events import ObstacleDetected
from sim.fabmap import load_map
from sim.params import SimConfig
from sim.planning import check_on_map, plan_mission
from sim.robot import RobotSim
from sim.runner import RunResult, simulate
from sim.scenarios import ROUTE
from sim.types import Disturbance, MissionSpec, Obstacle, Pose, Waypoint

CONFIG = SimConfig(dt_s=0.02)
"""The real robot at a 50 Hz control period rather than 100 Hz, so that a few hundred
missions fit in a test run (the lasers still scan at 10 Hz)."""
NAV = CONFIG.nav
MAPS = {name: load_map(name) for name in ("open", "paper")}
LASER_PERIOD_S = 1.0 / CONFIG.sensors.laser_hz
SENSING_TOL_M = 0.1
"""How much closer than its distances the true footprint may come: the robot places what
its lasers hit from its estimated pose (3 sigma of 1 cm per axis), the ranges have 1 cm
noise, and the controller tracks the reference within 5 cm."""
LIMIT_TOL = 1e-6
TRUE_SPEED_TOL_MPS = 0.06  # the true speed may exceed the reference's by the tracking


# ------------------------------------------------------------------ generated cases


def _route_point(s_m: float) -> tuple[float, float]:
    """The point of the paper's route `s_m` metres from its start."""
    run = 0.0
    for (x0, y0), (x1, y1) in itertools.pairwise(ROUTE):
        length = math.hypot(x1 - x0, y1 - y0)
        if s_m <= run + length or (x1, y1) == ROUTE[-1]:
            f = min(max((s_m - run) / length, 0.0), 1.0)
            return x0 + f * (x1 - x0), y0 + f * (y1 - y0)
        run += length
    raise AssertionError("unreachable")


def _route_points(a_m: float, b_m: float) -> list[tuple[float, float]]:
    """Points of the paper's route from arc length `a_m` to `b_m`: its start, every corner
    in between, and its end."""
    pts = [_route_point(a_m)]
    run = 0.0
    for (x0, y0), (x1, y1) in itertools.pairwise(ROUTE):
        run += math.hypot(x1 - x0, y1 - y0)
        if a_m + 1.0 < run < b_m - 1.0:
            pts.append((x1, y1))
    pts.append(_route_point(b_m))
    return pts


ROUTE_M = sum(math.hypot(x1 - x0, y1 - y0) for (x0, y0), (x1, y1) in itertools.pairwise(ROUTE))


@st.composite
def missions(draw: st.DrawFn, map_name: str, n_obstacles: tuple[int, int]) -> MissionSpec:
    """A feasible mission of 1 to 4 legs on `map_name`, with generated obstacles."""
    if map_name == "paper":  # along the paper's aisles, corners included
        a = draw(st.floats(0.0, ROUTE_M - 8.0))
        b = min(a + draw(st.floats(8.0, 60.0)), ROUTE_M)
        pts = _route_points(a, b)[:5]
    else:
        pts = [(0.0, 0.0)]
        heading = draw(st.floats(-math.pi, math.pi))
        for _ in range(draw(st.integers(1, 4))):
            heading += draw(st.floats(-2.0, 2.0))
            dist = draw(st.floats(4.0, 25.0))
            pts.append(
                (pts[-1][0] + dist * math.cos(heading), pts[-1][1] + dist * math.sin(heading))
            )
    wps = []
    for (x0, y0), (x1, y1) in itertools.pairwise(pts):
        t_min = profiles.t_min(math.hypot(x1 - x0, y1 - y0), CONFIG.rec)
        wps.append(
            Waypoint(x1, y1, 0.0, math.ceil((t_min + draw(st.floats(0.0, 10.0))) * 100) / 100)
        )
    spec = MissionSpec(Pose(pts[0][0], pts[0][1], 0.0), tuple(wps))
    plan = plan_mission(spec)
    assert not check_on_map(spec, MAPS[map_name]), "the generator made an infeasible mission"
    starts = [lp.planned_start_s for lp in plan.legs]
    ends = [lp.planned_end_s for lp in plan.legs]
    dists: list[Disturbance] = []
    for k in range(draw(st.integers(*n_obstacles))):
        kind = draw(st.sampled_from(["start", "corner", "anywhere", "recovery"]))
        if kind == "recovery" and dists:  # soon after the previous one has left
            prev = dists[-1]
            assert prev.lifetime_s is not None
            at_s = prev.at_s + prev.lifetime_s + draw(st.floats(0.5, 8.0))
            ahead = draw(st.floats(2.0, 8.0))
        elif kind == "start":  # just after a leg starts: the robot is slow
            at_s = starts[draw(st.integers(0, len(starts) - 1))] + draw(st.floats(0.0, 1.5))
            ahead = draw(st.floats(0.8, 6.0))
        elif kind == "corner" and len(ends) > 1:  # around a corner, on either leg
            at_s = max(ends[draw(st.integers(0, len(ends) - 2))] - draw(st.floats(0.0, 4.0)), 0)
            ahead = draw(st.floats(0.8, 4.0))
        else:  # anywhere; closer than 3.2 m ahead is inside the stopping distance
            at_s = draw(st.floats(0.0, ends[-1] * 0.9))
            ahead = draw(st.floats(2.0, 8.0))
        dists.append(
            Disturbance(
                at_s=round(at_s, 2),
                width_m=draw(st.sampled_from([0.4, 0.8, 1.2, 2.0, 6.0])),
                depth_m=draw(st.sampled_from([0.3, 0.8, 1.5])),
                lifetime_s=draw(st.floats(2.0, 30.0)),
                ahead_m=round(ahead, 2),
                offset_m=draw(st.sampled_from([0.0, 0.0, 0.2, -0.3])),
            )
        )
        del k
    policy = draw(st.sampled_from(["asap", "deadline"]))
    return MissionSpec(spec.start, spec.waypoints, policy, tuple(dists))


# ------------------------------------------------------------------ one observed run


@dataclass
class _Trace:
    """Every control period of a run: what the checks need."""

    t: list[float] = field(default_factory=list)
    state: list[tuple[float, ...]] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)
    v_ref: list[float] = field(default_factory=list)
    margin: list[float | None] = field(default_factory=list)
    obstacles: dict[str, Obstacle] = field(default_factory=dict)

    def __call__(self, robot: RobotSim, world: Sequence[Obstacle], t_s: float) -> None:
        tel = robot.telemetry()
        self.t.append(t_s)
        self.state.append(robot.true_state())
        self.mode.append(tel.mode)
        self.v_ref.append(tel.v_ref_mps)
        self.margin.append(tel.margin_s)
        for o in world:
            self.obstacles.setdefault(o.id, o)


def _rect_points(cx: np.ndarray, cy: np.ndarray, yaw: np.ndarray, hl: float, hw: float, n: int):
    """(N, n_points, 2) points on the perimeter of rectangles (corners included)."""
    u = np.linspace(-1.0, 1.0, n)
    side = np.concatenate(
        [
            np.stack([u * hl, np.full(n, hw)], 1),
            np.stack([u * hl, np.full(n, -hw)], 1),
            np.stack([np.full(n, hl), u * hw], 1),
            np.stack([np.full(n, -hl), u * hw], 1),
        ]
    )
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack(
        [
            cx[:, None] + c * side[:, 0] - s * side[:, 1],
            cy[:, None] + s * side[:, 0] + c * side[:, 1],
        ],
        2,
    )


def _to_rect(px: np.ndarray, py: np.ndarray, cx, cy, yaw, hl: float, hw: float) -> np.ndarray:
    """Distance of points to a rectangle (zero inside)."""
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = px - cx, py - cy
    u, v = c * dx + s * dy, -s * dx + c * dy
    return np.hypot(np.maximum(np.abs(u) - hl, 0.0), np.maximum(np.abs(v) - hw, 0.0))


def footprint_distance(states: np.ndarray, o: Obstacle) -> np.ndarray:
    """[m] per row of `states` (x, y, θ, ...): distance of the true chassis to `o`."""
    r = CONFIG.robot
    hl, hw = r.length_m / 2, r.width_m / 2
    x, y, th = states[:, 0], states[:, 1], states[:, 2]
    rect = o.rect
    ohl, ohw = rect.length_m / 2, rect.width_m / 2
    perim = _rect_points(x, y, th, hl, hw, 17)  # 5 cm apart at most
    d1 = _to_rect(perim[..., 0], perim[..., 1], rect.cx, rect.cy, rect.yaw, ohl, ohw).min(1)
    corners = np.array(rect.corners())
    d2 = _to_rect(
        corners[None, :, 0], corners[None, :, 1], x[:, None], y[:, None], th[:, None], hl, hw
    ).min(1)
    return np.minimum(d1, d2)


def _approach_s(v: float, dist: float) -> float:
    """[s] the time-optimal approach to rest `dist` ahead from `v`, at the recommended
    limits (braking harder, up to the brake limit, inside the stopping distance)."""
    rec = CONFIG.rec
    if v * v < 2 * rec.d_mps2 * dist:
        return profiles.min_time_s(0.0, v, dist, rec)
    if v <= 1e-9:
        return 0.0
    dec = min(
        max(v * v / (2 * dist) if dist > 1e-9 else NAV.brake_mps2, rec.d_mps2), NAV.brake_mps2
    )
    return v / dec


def check_case(spec: MissionSpec, map_name: str, seed: int = 0) -> RunResult:
    """Run `spec` and assert every property of the navigator on it."""
    trace = _Trace()
    r = simulate(spec, MAPS[map_name], CONFIG, seed=seed, observe=trace)
    dt = CONFIG.dt_s

    # every case ends completed, at every waypoint
    assert r.status == "completed"
    assert len(r.legs) == len(spec.waypoints)
    final = trace.state[-1]
    wp = spec.waypoints[-1]
    assert math.hypot(final[0] - wp.x, final[1] - wp.y) < 0.1

    t = np.array(trace.t)
    states = np.array(trace.state)
    modes = np.array(trace.mode)
    v_ref = np.array(trace.v_ref)

    # limits: the reference within v_max, its rate within a_max / d_max, or the brake
    # limit while braking for an obstacle; the true speed within v_max plus the tracking
    mx = CONFIG.max
    assert v_ref.max() <= mx.v_mps + LIMIT_TOL
    rate = np.abs(np.diff(v_ref)) / dt
    braking = np.isin(modes[1:], ["stopping", "bypassing"]) | np.isin(modes[:-1], ["stopping"])
    a_lim = max(mx.a_mps2, mx.d_mps2)
    assert (rate[~braking] <= a_lim + 1e-4).all(), rate[~braking].max()
    assert (rate <= max(a_lim, NAV.brake_mps2) + 1e-4).all(), rate.max()
    assert np.hypot(states[:, 3], states[:, 4]).max() <= mx.v_mps + TRUE_SPEED_TOL_MPS

    # clearance: never closer to an obstacle than the protection distance while stopping
    # for it or waiting, nor than the lateral clearance while passing it, less the
    # sensing tolerance; for an obstacle that appears inside the braking distance, no
    # closer than braking at the brake limit from one laser period after it appeared allows
    for o in trace.obstacles.values():
        alive = np.array([o.alive(tt) for tt in t])
        if not alive.any():
            continue
        d = footprint_distance(states[alive], o)
        i0 = int(np.argmax(alive))
        v0 = math.hypot(states[i0, 3], states[i0, 4])
        gap0 = float(d[0])
        reachable = gap0 - v0 * (LASER_PERIOD_S + 2 * dt) - v0 * v0 / (2 * NAV.brake_mps2)
        held = np.isin(modes[alive], ["stopping", "waiting"])
        floor_all = min(NAV.clearance_m, reachable) - SENSING_TOL_M
        floor_held = min(NAV.protection_m, reachable) - SENSING_TOL_M
        assert d.min() >= floor_all, (o.id, float(d.min()), floor_all)
        if held.any():
            assert d[held].min() >= floor_held, (o.id, float(d[held].min()), floor_held)

    # time in `stopping` after each detection: at most the time-optimal approach from the
    # speed and stop point of the detection, plus one laser period
    detected = [e for e in r.events if isinstance(e, ObstacleDetected)]
    for e in detected:
        k = int(np.searchsorted(t, e.t_s - 1e-9))
        n = 0
        while k + n < len(modes) and modes[k + n] == "stopping":
            n += 1
        bound = _approach_s(e.speed_mps, e.stop_in_m)
        assert n * dt <= bound + LASER_PERIOD_S + 2 * dt, (e.t_s, n * dt, bound)

    # the margin is honest once the last obstacle has cleared: -margin is the lateness
    cleared = [e.t_s for e in r.events if e.kind == "obstacle_cleared"]
    if len(cleared) == len(detected):
        t_last = max(cleared, default=0.0)
        k = min(int(np.searchsorted(t, t_last + 2 * dt)), len(t) - 1)
        margin = trace.margin[k]
        assert margin is not None
        assert abs(max(0.0, -margin) - r.final_lateness_s) <= 0.1, (margin, r.final_lateness_s)
    return r


# `make test` runs the same cases every time (a run of CI must not fail on a case drawn
# for it alone); `make fuzz` (ONTIME_EXPLORE=1) draws new ones. A case that fails in
# either is kept below as a fixed example.
CASES = settings(
    max_examples=80,
    deadline=None,
    derandomize=not os.environ.get("ONTIME_EXPLORE"),
    database=None if not os.environ.get("ONTIME_EXPLORE") else settings.default.database,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


# Found by the generator: the robot passed a 2 m wide obstacle 0.18 m from its edge, which
# lay between two laser beams beyond the outermost hit (the bypass now allows for the gap).
BEAM_GAP_CASE = MissionSpec(
    start=Pose(0.0, 0.0, 0.0),
    waypoints=(
        Waypoint(-8.809241878920476, -19.24803600087572, 0.0, 27.85),
        Waypoint(-24.517146112774384, -38.69698827548615, 0.0, 23.63),
    ),
    policy="asap",
    disturbances=(
        Disturbance(at_s=0.0, width_m=0.8, depth_m=1.5, lifetime_s=2.0, ahead_m=2.0, offset_m=-0.3),
        Disturbance(at_s=30.23, width_m=2.0, depth_m=0.3, lifetime_s=29.0, ahead_m=5.46),
    ),
)
# Found by the generator: an obstacle appeared just beyond a waypoint, outside the lookout
# of the leg ending there, and the robot parked 0.25 m from it (the lookout now reaches the
# protection distance past the footprint on the waypoint).
BEYOND_WAYPOINT_CASE = MissionSpec(
    start=Pose(0.0, 0.0, 0.0),
    waypoints=(
        Waypoint(0.44594153775893836, 8.71527755053846, 0.0, 20.19),
        Waypoint(0.9264555142739395, 18.10622303923826, 0.0, 10.8),
        Waypoint(2.01539419716428, 39.387942846280126, 0.0, 21.76),
    ),
    policy="deadline",
    disturbances=(
        Disturbance(
            at_s=27.56, width_m=1.2, depth_m=0.8, lifetime_s=23.15, ahead_m=3.19, offset_m=0.2
        ),
        Disturbance(
            at_s=1.5, width_m=6.0, depth_m=0.3, lifetime_s=13.87, ahead_m=4.24, offset_m=0.2
        ),
    ),
)
# Found by the generated cases: an obstacle just beyond a waypoint, 0.76 m past it. The
# bypass rejoined at the waypoint, 0.36 m short of it, and had to bypass it again on the
# next leg; it now waits beside the waypoint until the way ahead of it is clear too.
REJOIN_TOO_CLOSE_CASE = MissionSpec(
    start=Pose(0.0, 0.0, 0.0),
    waypoints=(
        Waypoint(4.75, 0.0, 0.0, 8.12),
        Waypoint(9.25, 0.0, 0.0, 7.18),
        Waypoint(26.75, 0.0, 0.0, 16.76),
        Waypoint(30.75, 0.0, 0.0, 6.77),
    ),
    disturbances=(Disturbance(at_s=29.0, width_m=0.4, depth_m=0.3, lifetime_s=11.0, ahead_m=2.0),),
)
# The crawl: an obstacle 3 m ahead just after the start, while the robot is slow.
CRAWL_CASE = MissionSpec(
    start=Pose(0.0, 0.0, 0.0),
    waypoints=(Waypoint(50.0, 50.0, 0.0, 60.0),),
    disturbances=(Disturbance(at_s=0.5, width_m=0.8, depth_m=0.8, lifetime_s=20.0, ahead_m=3.0),),
)


@CASES
@example(spec=BEAM_GAP_CASE)
@example(spec=CRAWL_CASE)
@example(spec=BEYOND_WAYPOINT_CASE)
@example(spec=REJOIN_TOO_CLOSE_CASE)
@given(spec=missions("open", (1, 2)))
def test_generated_cases_on_the_open_map(spec: MissionSpec) -> None:
    check_case(spec, "open")


@CASES
@given(spec=missions("paper", (1, 2)))
def test_generated_cases_on_the_paper_map(spec: MissionSpec) -> None:
    check_case(spec, "paper")


@settings(CASES, max_examples=40)
@given(
    case=st.sampled_from(["open", "paper"]).flatmap(
        lambda name: st.tuples(st.just(name), missions(name, (1, 1)))
    )
)
def test_deadline_is_never_later_than_asap_with_one_obstacle(
    case: tuple[str, MissionSpec],
) -> None:
    name, spec = case
    asap = check_case(MissionSpec(spec.start, spec.waypoints, "asap", spec.disturbances), name)
    deadline = check_case(
        MissionSpec(spec.start, spec.waypoints, "deadline", spec.disturbances), name
    )
    assert deadline.final_lateness_s <= asap.final_lateness_s + 0.1
