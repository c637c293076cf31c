"""The obstacle model's history: what a completed mission's events count (each obstacle the
lasers saw, over the exposure where one could have been met), the model kept as missions
complete equal to the one learned over the whole history at once, and the rates it learns
from a world that hides obstacles as the real one does."""

from __future__ import annotations

import random

import pytest

from service.fleet.zonehistory import HIDDEN_SHARE, TAIL_M, ZoneHistory, exposure_of, sightings_of
from service.store.records import CompletedRoute, EventRecord
from service.workers.sim import REAL_SIM
from sim.obstacle_model import ObstacleModel, Sighting, blocking_of_wait
from sim.params import NavParams
from sim.zones import ZoneGrid


def ev(t_s: float | None, kind: str, **data: object) -> EventRecord:
    return EventRecord("m-1", "r1", t_s, "2025-01-02T03:04:05.000Z", kind, dict(data))


def test_a_wait_counts_its_blocking_time_and_a_bypass_a_bound_below_it() -> None:
    clear_s = NavParams().clear_s
    events = [
        ev(10.0, "obstacle_detected", x=1.0, y=2.0, cause="obstacle:o1"),
        ev(13.0, "obstacle_action", action="wait"),
        ev(50.0, "obstacle_cleared", action="wait", delay_s=38.0),
        ev(60.0, "obstacle_detected", x=3.0, y=4.0, cause="obstacle:o2"),
        ev(63.0, "obstacle_action", action="bypass_left"),
        ev(75.0, "obstacle_cleared", action="bypass_left", delay_s=12.0),
        # it left before the robot was at rest: no action, and no clear_s to take off
        ev(80.0, "obstacle_detected", x=5.0, y=6.0, cause="unknown"),
        ev(81.5, "obstacle_cleared", action="wait", delay_s=0.4),
    ]
    assert sightings_of(events) == [
        Sighting(1.0, 2.0, "wait", pytest.approx(40.0 - clear_s)),
        Sighting(3.0, 4.0, "bypass_left", None, 3.0),  # still there 3 s after detection
        Sighting(5.0, 6.0, "wait", pytest.approx(1.5)),
    ]
    assert blocking_of_wait(10.0, 50.0, True) == pytest.approx(40.0 - clear_s)


def test_robots_events_without_a_place_and_others_are_left_out() -> None:
    events = [
        ev(1.0, "leg_completed", index=1),
        ev(5.0, "obstacle_detected", x=1.0, y=1.0, cause="robot:r2"),  # traffic
        ev(6.0, "obstacle_action", action="wait"),
        ev(30.0, "obstacle_cleared", action="wait", cause="robot:r2"),
        ev(40.0, "obstacle_detected", cause="obstacle:o1"),  # stored before x, y were
        ev(41.0, "obstacle_action", action="wait"),
        ev(60.0, "obstacle_cleared", action="wait"),
        ev(70.0, "obstacle_detected", x=9.0, y=9.0, cause="obstacle:o2"),
        ev(72.0, "obstacle_action", action="wait"),  # the mission ended before it cleared
    ]
    assert sightings_of(events) == [Sighting(9.0, 9.0, "wait", None)]


def test_the_model_kept_zone_by_zone_is_the_model_learned_at_once() -> None:
    fab_map = REAL_SIM.load_map("paper")
    rng = random.Random(7)
    routes = []
    for _ in range(40):
        pts = tuple((rng.uniform(-5, 155), rng.uniform(-10, 60)) for _ in range(3))
        events: list[EventRecord] = []
        t = 0.0
        for _ in range(rng.randint(0, 3)):
            x, y = rng.choice(pts)
            wait = rng.random() < 0.6
            events += [
                ev(t, "obstacle_detected", x=x, y=y, cause="obstacle:o"),
                ev(t + 3, "obstacle_action", action="wait" if wait else "bypass_right"),
                ev(t + 3 + rng.uniform(1, 60), "obstacle_cleared"),
            ]
            t += 100.0
        routes.append(CompletedRoute(pts, tuple(events)))
    kept = ZoneHistory(fab_map)
    kept.learn(routes[:10])
    shown_before = kept.public(with_history=True)
    for route in routes[10:]:  # one completion at a time, as the service learns
        kept.add(route)
        kept.relearn()
    grid = ZoneGrid.of_map(fab_map)
    travelled: dict[str, float] = {}
    for route in routes:
        for zone, metres in exposure_of(route, grid).items():
            travelled[zone] = travelled.get(zone, 0.0) + metres
    at_once = ObstacleModel.learn(
        grid, travelled, [s for r in routes for s in sightings_of(r.events)]
    )
    assert [(z.zone.id, z.metres, z.obstacles, z.blockings) for z in kept.model.all()] == [
        (z.zone.id, pytest.approx(z.metres), z.obstacles, z.blockings) for z in at_once.all()
    ]
    assert [z.rate_per_m for z in kept.model.all()] == pytest.approx(
        [z.rate_per_m for z in at_once.all()]
    )
    assert kept.missions == 40
    after = kept.public(with_history=True)
    assert len(after.zones) > len(shown_before.zones)  # more zones with history
    assert sum(z.obstacles for z in after.zones) == sum(len(sightings_of(r.events)) for r in routes)


def test_a_cluster_passed_in_one_bypass_counts_each_of_its_obstacles() -> None:
    events = [
        ev(10.0, "obstacle_detected", x=25.0, y=13.0, cause="obstacle:a", stop_in_m=2.4),
        ev(14.0, "obstacle_action", action="bypass_left"),
        ev(27.0, "obstacle_cleared", action="bypass_left", seen=["obstacle:a", "obstacle:b"]),
        # b again, met anew further on (it moved): still one obstacle of this mission
        ev(40.0, "obstacle_detected", x=28.0, y=13.0, cause="obstacle:b", stop_in_m=2.4),
        ev(44.0, "obstacle_action", action="bypass_left"),
        ev(57.0, "obstacle_cleared", action="bypass_left", seen=["obstacle:b"]),
    ]
    assert sightings_of(events) == [
        Sighting(25.0, 13.0, "bypass_left", None, 4.0),
        Sighting(25.0, 13.0, "bypass_left", None),
    ]
    history = ZoneHistory(REAL_SIM.load_map("paper"))
    history.learn([CompletedRoute(((20.5, 13.0), (29.5, 13.0), (29.5, 17.5)), tuple(events))])
    zone = history.model.of("z3-2")
    assert zone.obstacles == 2
    # a bypass hides nothing: the whole route counts but for its tail
    assert zone.metres == pytest.approx(9.0 + 4.5 - TAIL_M)


def test_a_wait_for_a_cluster_counts_both_and_one_blocking_time() -> None:
    events = [
        ev(10.0, "obstacle_detected", x=25.0, y=13.0, cause="obstacle:a", stop_in_m=2.4),
        ev(12.0, "obstacle_action", action="wait"),
        ev(40.0, "obstacle_cleared", action="wait", seen=["obstacle:a", "obstacle:b"]),
    ]
    clear_s = NavParams().clear_s
    assert sightings_of(events) == [
        Sighting(25.0, 13.0, "wait", pytest.approx(30.0 - clear_s)),
        Sighting(25.0, 13.0, "wait", None),
    ]


def test_the_stretch_before_a_wait_counts_half_and_the_routes_tail_none() -> None:
    """An obstacle that stepped in behind the one waited for and left before it was seen
    left no event: the stretch where that could happen is only half exposure (one stepping
    in there outstays the one waited for one time in two), and the end of the route, where
    one would stand past the last waypoint, none. A bypass, or a wait that ended before the
    robot was at rest, hides nothing."""
    grid = ZoneGrid.of_map(REAL_SIM.load_map("paper"))
    route = ((21.0, 13.0), (29.0, 13.0))  # 8 m in z3-2
    waited = (
        ev(10.0, "obstacle_detected", x=24.0, y=13.0, cause="obstacle:a", stop_in_m=2.4),
        ev(12.0, "obstacle_action", action="wait"),
        ev(40.0, "obstacle_cleared", action="wait", seen=["obstacle:a"]),
    )
    gone_first = (  # it left while the robot was braking
        ev(10.0, "obstacle_detected", x=24.0, y=13.0, cause="obstacle:a", stop_in_m=2.4),
        ev(11.0, "obstacle_cleared", action="wait", seen=["obstacle:a"]),
    )
    robot = (  # a robot waited for hides what stands behind it as well
        ev(10.0, "obstacle_detected", x=24.0, y=13.0, cause="robot:r2", stop_in_m=2.0),
        ev(12.0, "obstacle_action", action="wait"),
        ev(20.0, "obstacle_cleared", action="wait", cause="robot:r2"),
    )
    full = 8.0 - TAIL_M
    assert exposure_of(CompletedRoute(route, ()), grid) == {"z3-2": pytest.approx(full)}
    assert exposure_of(CompletedRoute(route, waited), grid) == {
        "z3-2": pytest.approx(full - HIDDEN_SHARE * 2.4)
    }
    assert exposure_of(CompletedRoute(route, gone_first), grid) == {"z3-2": pytest.approx(full)}
    assert exposure_of(CompletedRoute(route, robot), grid) == {
        "z3-2": pytest.approx(full - HIDDEN_SHARE * 2.0)
    }
    assert sightings_of(robot) == []
    # the tail is cut from the last leg only, across the zones it runs in
    two_zones = ((21.0, 13.0), (29.0, 13.0), (31.0, 13.0))  # 1 m in each zone at the end
    assert exposure_of(CompletedRoute(two_zones, ()), grid) == {"z3-2": pytest.approx(8.0)}
    further = ((21.0, 13.0), (29.0, 13.0), (33.0, 13.0))  # the tail all in z4-2
    assert exposure_of(CompletedRoute(further, ()), grid) == {
        "z3-2": pytest.approx(9.0),
        "z4-2": pytest.approx(3.0 - TAIL_M),
    }


def test_a_long_history_learned_mission_by_mission_keeps_to_the_model_learned_at_once() -> None:
    """The rates' level is fitted again only once the history grew by REFIT_GROWTH: after
    600 missions one by one the rates are those of the model learned at once, within 2 %."""
    fab_map = REAL_SIM.load_map("paper")
    grid = ZoneGrid.of_map(fab_map)
    rng = random.Random(11)
    kept = ZoneHistory(fab_map)
    routes = []
    for k in range(600):
        pts = tuple((rng.uniform(-5, 155), rng.uniform(-10, 60)) for _ in range(2))
        x, y = pts[0]
        events = (
            (
                ev(1.0, "obstacle_detected", x=x, y=y, cause=f"obstacle:o{k}", stop_in_m=2.4),
                ev(3.0, "obstacle_action", action="wait"),
                ev(20.0, "obstacle_cleared", action="wait", seen=[f"obstacle:o{k}"]),
            )
            if x < 40 or rng.random() < 0.2  # a busy left end
            else ()
        )
        routes.append(CompletedRoute(pts, events))
        kept.add(routes[-1])
        kept.relearn()
    travelled: dict[str, float] = {}
    for route in routes:
        for zone, metres in exposure_of(route, grid).items():
            travelled[zone] = travelled.get(zone, 0.0) + metres
    at_once = ObstacleModel.learn(
        grid, travelled, [s for r in routes for s in sightings_of(r.events)]
    )
    assert [z.rate_per_m for z in kept.model.all()] == pytest.approx(
        [z.rate_per_m for z in at_once.all()], rel=0.02
    )
    assert kept.model.prior.metres == pytest.approx(at_once.prior.metres, rel=0.05)
