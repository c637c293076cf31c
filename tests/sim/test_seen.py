"""What the lasers saw in the way of an encounter (`ObstacleCleared.seen`): each of the
fab's obstacles the robot dealt with, so that the obstacle model counts each."""

from __future__ import annotations

from sim.events import ObstacleCleared, ObstacleDetected
from sim.fabmap import load_map
from sim.params import SimConfig
from sim.profiles import REC, t_min
from sim.runner import simulate
from sim.types import Disturbance, MissionSpec, Pose, Waypoint

OPEN = load_map("open")
CONFIG = SimConfig(dt_s=0.02)


def _run(*disturbances: Disturbance) -> tuple[list[ObstacleDetected], list[ObstacleCleared]]:
    spec = MissionSpec(
        Pose(0.0, 0.0, 0.0),
        (Waypoint(40.0, 0.0, 0.0, round(t_min(40.0, REC) * 1.5, 2)),),
        "asap",
        disturbances,
    )
    events = simulate(spec, OPEN, CONFIG).events
    return (
        [e for e in events if isinstance(e, ObstacleDetected)],
        [e for e in events if isinstance(e, ObstacleCleared)],
    )


def _ahead(at_m: float, lifetime_s: float = 60.0, offset_m: float = 0.0) -> Disturbance:
    return Disturbance(
        at_s=0.0, width_m=0.8, depth_m=0.8, lifetime_s=lifetime_s, ahead_m=3.0,
        offset_m=offset_m, at_m=at_m,
    )  # fmt: skip


def test_a_cluster_passed_in_one_bypass_is_seen_obstacle_by_obstacle() -> None:
    detected, cleared = _run(_ahead(10.0), _ahead(11.0))
    assert len(detected) == 1 and len(cleared) == 1  # one manoeuvre...
    assert cleared[0].action == "bypass_left"
    assert cleared[0].seen == ("obstacle:offline-d0", "obstacle:offline-d1")  # ...two obstacles


def test_one_obstacle_is_seen_alone_and_one_off_the_path_not_at_all() -> None:
    beside = Disturbance(at_s=0.0, width_m=0.8, depth_m=0.8, x=14.0, y=3.5)  # 3.5 m aside
    detected, cleared = _run(_ahead(10.0), beside)
    assert len(detected) == 1
    assert cleared[0].seen == ("obstacle:offline-d0",)
