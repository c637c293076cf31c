"""The shared world through the service: robots on two workers see each other and yield by
margin (in process, the real simulation on two workers of one process)."""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from cli.benchmarks.traffic import aisle_fleet
from service.clock import ManualClock
from service.fleet.traffic import (
    DECIDE_DUTY,
    DECIDE_EVERY,
    DECIDE_MAX_DUTY,
    DECIDER_NICE,
    FleetTraffic,
)
from service.workers.backend import Placement
from service.workers.commands import ShardCommands
from service.workers.process import Worker, WorkerConfig
from service.workers.protocol import (
    AddRobot,
    Command,
    StartMission,
    TrafficOrder,
    WorldShared,
)
from service.workers.sim import REAL_SIM
from sim.fabmap import load_map
from sim.planning import plan_mission
from sim.traffic import TrafficParams
from sim.types import MissionSpec, Pose, Waypoint
from tests.service.inprocess import InProcessService

P, Q = (50.0, 50.0), (90.0, 0.0)  # the paper map's narrow aisle


@pytest.fixture
def svc(tmp_path: Path) -> Iterator[InProcessService]:
    s = InProcessService(tmp_path, workers=2)
    yield s
    s.close()


def _wp(x: float, y: float, d: float) -> dict[str, float]:
    return {"x": x, "y": y, "theta": 0.0, "duration_s": d}


def test_two_robots_on_two_workers_meet_head_on_and_the_larger_margin_yields(
    svc: InProcessService,
) -> None:
    for rid, (x, y) in (("a", (50, 56)), ("b", (96, -1))):
        r = svc.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": y, "theta": 0}})
        assert r.status_code == 201, r.text
    workers = {w["index"]: w["robots"] for w in svc.http.get("/healthz").json()["workers"]}
    assert sorted(map(tuple, workers.values())) == [("a",), ("b",)]  # one robot each
    tel = svc.subscribe("telemetry")
    ids = {}
    for rid, wps in (
        ("a", [_wp(*P, 15), _wp(*Q, 85), _wp(90, -8, 15)]),
        ("b", [_wp(*Q, 15), _wp(*P, 70), _wp(44, 56, 15)]),
    ):
        m = svc.http.post("/missions", json={"robot_id": rid, "waypoints": wps})
        assert m.status_code == 201, m.text
        ids[rid] = m.json()["id"]
    yields: dict[str, list[str]] = {"a": [], "b": []}
    shown: list[dict[str, Any]] = []
    for _ in range(2000):
        svc.advance(0.1)
        for text in tel.drain():
            msg = json.loads(text)
            if msg["type"] == "event" and msg["kind"] == "yield_started":
                yields[msg["robot_id"]].append(msg["data"]["for_robot"])
            if msg["type"] == "traffic":
                shown.append(msg)
        done = [svc.http.get(f"/missions/{i}").json() for i in ids.values()]
        if all(m["status"] == "completed" for m in done):
            break
    assert [m["status"] for m in done] == ["completed", "completed"]
    # a waits for b at the aisle's mouth, b never (from the missions' own events)
    for rid, want in (("a", {"b"}), ("b", set())):
        events = svc.http.get(f"/missions/{ids[rid]}").json()["events"]
        # (a wait for nobody: at the start, until the rules have seen the route)
        started = {e["data"]["for_robot"] for e in events if e["kind"] == "yield_started"}
        assert started - {""} == want, rid
    # the streams showed the yield while it held, then its end
    first = next(m["yields"][0] for m in shown if m["yields"])
    assert first["robot_id"] == "a" and first["for_robot"] == "b"
    assert shown[-1]["yields"] == []
    # and the stretches held: b the aisle while a waited, then a the aisle
    held = [{r["robot_id"] for r in m["reservations"]} for m in shown]
    assert {"b"} in held and any("a" in h for h in held)
    at_first_yield = next(m for m in shown if m["yields"])
    b_path = next(r["path"] for r in at_first_yield["reservations"] if r["robot_id"] == "b")
    assert any(math.dist(p, P) < 1.0 for p in b_path)  # b's stretch runs to the far mouth
    a = svc.http.get(f"/missions/{ids['a']}").json()
    causes = {c["cause"]: c["lateness_share_s"] for c in a["causes"]}
    assert a["lateness_s"] > 5
    # the wait for b is booked to b from its decision on (the margin shows it before a
    # brakes): all of a's lateness; the shares sum to the lateness
    assert causes["robot:b"] == pytest.approx(a["lateness_s"], abs=0.01)
    assert sum(causes.values()) == pytest.approx(a["lateness_s"], abs=0.01)
    b = svc.http.get(f"/missions/{ids['b']}").json()
    assert b["lateness_s"] == pytest.approx(0.0, abs=0.05)


@pytest.fixture
def open_svc(tmp_path: Path) -> Iterator[InProcessService]:
    s = InProcessService(tmp_path, workers=2, map_name="open")
    yield s
    s.close()


@pytest.mark.parametrize("alone", [False, True])
def test_a_robot_sets_off_before_a_traffic_decision_only_if_the_api_started_it_alone(
    alone: bool,
) -> None:
    """No grant, no entry: a robot whose worker has heard of no other robot yet (the others'
    states reach it through the API, late under load, and not at all from far away) still
    waits where it stands until a traffic decision has seen its route, unless the API
    started it as the fleet's only robot. (Through `ontime serve` under load, two robots on
    two workers each set off before the decider's first decision, met head-on inside the
    narrow aisle, and waited there for each other for good.)"""
    clock = ManualClock()
    worker = Worker(
        WorkerConfig(0, "open", clock, 10.0, 10.0, 1.0, (0.0, 0.5)), REAL_SIM, load_map("open")
    )
    start = Pose(-140.0, -136.0, 0.0)
    worker.handle(AddRobot("r0", start))
    spec = MissionSpec(start, (Waypoint(start.x + 10.0, start.y, 0.0, 20.0),))
    worker.handle(StartMission("r0", "m0", spec, plan_mission(spec), 60.0, 0.0, alone))

    def moved_m(seconds: float) -> float:
        for _ in range(round(seconds / 0.01)):
            clock.advance(0.01)
            worker.step_due()
        worker.take_output()
        return worker.robots["r0"].sim.pose().x - start.x

    assert (moved_m(3.0) > 0.5) == alone
    if not alone:  # a decision that saw its route, and holds it nowhere
        worker.handle(WorldShared((), (TrafficOrder("r0", None, (), 0.5),), 1))
        assert moved_m(3.0) > 0.5


def test_the_api_starts_a_robot_as_alone_only_when_the_fleet_has_no_other() -> None:
    """`alone` comes from the API's placement of every robot on every worker (and the
    vehicles a bridge adds), never from what one worker has heard of."""

    class Sent(ShardCommands):
        def __init__(self) -> None:
            self._placement = Placement(2)
            self.sent: list[Command] = []

        @property
        def _shards(self) -> int:
            return 2

        def _send(self, index: int, cmd: Command) -> None:
            self.sent.append(cmd)

    backend = Sent()
    spec = MissionSpec(Pose(0.0, 0.0, 0.0), (Waypoint(5.0, 0.0, 0.0, 10.0),))
    plan = plan_mission(spec)
    backend.add_robot("a", spec.start)
    backend.start_mission("a", "m1", spec, plan, 60.0, 0.0)
    backend.start_mission("a", "m2", spec, plan, 60.0, 0.0, others=1)  # a vehicle too
    backend.add_robot("b", Pose(90.0, 0.0, 0.0))  # on the other worker
    backend.start_mission("a", "m3", spec, plan, 60.0, 0.0)
    alone = {c.mission_id: c.alone for c in backend.sent if isinstance(c, StartMission)}
    assert alone == {"m1": True, "m2": False, "m3": False}


def test_a_robot_on_another_worker_is_followed_and_makes_room(open_svc: InProcessService) -> None:
    """b follows a on one line, faster: b waits behind a (on the other worker) rather than
    driving through it or around it; once a stands at its goal, on b's way, a makes room
    and b goes on, held short of it meanwhile. (The lasers seeing a robot of another
    worker: tests/service/test_stuck.py, a robot idle in the aisle.)"""
    svc = open_svc
    for rid, x in (("a", 10.0), ("b", 5.0)):
        r = svc.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": 30, "theta": 0}})
        assert r.status_code == 201, r.text
    workers = {w["index"]: w["robots"] for w in svc.http.get("/healthz").json()["workers"]}
    assert sorted(map(tuple, workers.values())) == [("a",), ("b",)]
    tel = svc.subscribe("telemetry")
    ids = {
        rid: svc.http.post(
            "/missions", json={"robot_id": rid, "waypoints": [_wp(x, 30, d)]}
        ).json()["id"]
        for rid, x, d in (("a", 40.0, 90.0), ("b", 46.0, 40.0))
    }
    gap = float("inf")
    xy: dict[str, tuple[float, float]] = {}
    yields: list[dict[str, Any]] = []
    for _ in range(3000):
        svc.advance(0.1)
        for text in tel.drain():
            msg = json.loads(text)
            if msg["type"] == "pose":
                xy[msg["robot_id"]] = (msg["x"], msg["y"])
                if len(xy) == 2:
                    gap = min(gap, math.dist(xy["a"], xy["b"]))
            if msg["type"] == "event" and msg["robot_id"] == "b" and msg["kind"] == "yield_started":
                yields.append(msg["data"])
        done = [svc.http.get(f"/missions/{i}").json()["status"] for i in ids.values()]
        if done == ["completed", "completed"]:
            break
    assert done == ["completed", "completed"]
    # for a, and at its start for the rules' first decision on its route (for nobody yet)
    assert yields and {y["for_robot"] for y in yields} in ({"a"}, {"", "a"}), yields
    # behind it, the centres keep two half lengths and the protection distance (1.4 m);
    # beside it, two half widths and the clearance (0.85 m); less the sensing noise
    assert gap > 0.85 - 0.1


@pytest.mark.alone
@pytest.mark.e2e
def test_through_ontime_serve_robots_on_two_worker_processes_yield(tmp_path: Path) -> None:
    """The head-on meeting in the narrow aisle, through a real `ontime serve` whose two
    robots run in two worker processes. The missions start one after the other on the
    wall clock, so the one that asks first may hold the aisle before the other has a
    mission (a grant is re-ordered only for a margin smaller by 5 s that would be late):
    which one waits is decided in process (the test above); here exactly one waits for the
    other, the other never waits for it, and the wait is the waiting one's cause."""
    from tests.service.conftest import wait_for
    from tests.service.test_e2e import ServeProcess

    srv = ServeProcess(tmp_path / "ontime.db", speed=10.0)
    try:
        for rid, (x, y) in (("a", (50, 56)), ("b", (96, -1))):
            r = srv.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": y, "theta": 0}})
            assert r.status_code == 201, r.text
        workers = srv.http.get("/healthz").json()["workers"]
        assert sorted(tuple(w["robots"]) for w in workers) == [("a",), ("b",)]
        assert len({w["pid"] for w in workers}) == 2
        with srv.ws("/ws/telemetry") as ws:
            ids = {}
            for rid, wps in (
                ("a", [_wp(*P, 15), _wp(*Q, 85), _wp(90, -8, 15)]),
                ("b", [_wp(*Q, 15), _wp(*P, 70), _wp(44, 56, 15)]),
            ):
                m = srv.http.post("/missions", json={"robot_id": rid, "waypoints": wps})
                assert m.status_code == 201, m.text
                ids[rid] = m.json()["id"]
            completed: set[str] = set()
            waited: set[tuple[str, str]] = set()  # (who, for whom) of the yields to a robot

            def both_done(msg: dict[str, Any]) -> bool:
                event = msg if msg["type"] == "event" else {}
                if event.get("kind") == "yield_started" and event["data"]["for_robot"]:
                    waited.add((event["robot_id"], event["data"]["for_robot"]))
                m = msg.get("mission") if msg["type"] == "mission" else None
                if m is not None and m["status"] == "completed":
                    completed.add(m["id"])
                return completed >= set(ids.values())

            wait_for(ws, both_done, timeout_s=180)
        assert len(waited) == 1, waited  # one waited for the other, never both
        ((waiter, other),) = waited
        assert {waiter, other} == {"a", "b"}
        w = srv.http.get(f"/missions/{ids[waiter]}").json()
        o = srv.http.get(f"/missions/{ids[other]}").json()
        assert w["lateness_s"] > 5
        causes = {c["cause"]: c["lateness_share_s"] for c in w["causes"]}
        assert causes[f"robot:{other}"] > 0
        assert sum(causes.values()) == pytest.approx(w["lateness_s"], abs=0.01)
        waits = [e for e in o.get("events", []) if e["kind"] == "yield_started"]
        assert [e for e in waits if e["data"]["for_robot"]] == []
    finally:
        srv.stop()


@pytest.mark.alone
@pytest.mark.parametrize("case", ["swap", "platoon"])
def test_through_ontime_serve_the_aisle_cases_are_as_late_as_offline(case: str) -> None:
    """Two robots swapping the narrow aisle's ends, and the platoon of three against two
    oncoming robots, through a real `ontime serve` with two worker processes (at twice real
    time): every mission completes, their total lateness is the offline run's within 2 s,
    and no two robots come inside the protective field."""
    from cli.benchmarks.traffic import aisle_specs, served_case
    from sim.fabmap import load_map
    from sim.fleetrun import simulate_fleet

    spec = aisle_specs()[case]
    offline = simulate_fleet(spec, load_map("paper"), max_s=900.0)
    offline_total = sum(m["final_lateness_s"] for o in offline.robots.values() for m in o.missions)
    served = served_case(spec)
    assert served["status"] == ["completed"] * len(spec.missions), served
    assert served["total_lateness_s"] == pytest.approx(offline_total, abs=2.0), served
    assert served["min_robot_gap_m"] >= TrafficParams().field_m, served


def test_robots_sent_to_one_goal_make_room_for_each_other_through_the_workers(
    svc: InProcessService,
) -> None:
    """Three robots one behind the other, all to (150, 1): the first to arrive ends its
    mission there and, without a mission now, drives aside for the next (a worker steps a
    robot without a mission while it moves to its refuge), and so on: all three complete,
    never inside the protective field, the first two standing beside the goal."""
    goal = (150.0, 1.0)
    ids = []
    for rid, x in (("r0", 100.0), ("r1", 94.0), ("r2", 88.0)):
        r = svc.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": (x - 90) / 60}})
        assert r.status_code == 201, r.text
    for rid in ("r0", "r1", "r2"):
        m = svc.http.post("/missions", json={"robot_id": rid, "waypoints": [_wp(*goal, 60)]})
        assert m.status_code == 201, m.text
        ids.append(m.json()["id"])
    svc.until(
        lambda: all(svc.http.get(f"/missions/{i}").json()["status"] == "completed" for i in ids),
        within_s=240,
    )
    poses = {r["id"]: r["pose"] for r in svc.http.get("/robots").json()}
    assert math.dist((poses["r2"]["x"], poses["r2"]["y"]), goal) < 0.3
    for rid in ("r0", "r1"):  # aside, off the goal
        assert 0.8 < math.dist((poses[rid]["x"], poses[rid]["y"]), goal) < 6.0, poses[rid]
    assert svc.fleet.traffic.least_gap_m >= TrafficParams().field_m


def test_robots_put_down_inside_the_narrow_aisle_face_to_face_all_complete(
    svc: InProcessService,
) -> None:
    """Through the API: two robots put down 16 m apart inside the narrow aisle, each sent
    through the other and on. One backs out of the aisle, the other passes, and both
    complete, never inside the protective field. (Before, neither ever moved.)"""
    placed = {"a": ((60.0, 37.5), [Q, (97.0, -1.0)]), "b": ((70.0, 25.0), [P, (47.5, 53.1)])}
    ids = []
    for rid, (at, _) in placed.items():
        pose = {"x": at[0], "y": at[1], "theta": 0.0}
        assert svc.http.post("/robots", json={"id": rid, "pose": pose}).status_code == 201
    for rid, (at, goals) in placed.items():
        m = svc.http.post("/missions", json={"robot_id": rid, "waypoints": _legs([at, *goals])})
        assert m.status_code == 201, m.text
        ids.append(m.json()["id"])
    svc.until(
        lambda: all(svc.http.get(f"/missions/{i}").json()["status"] == "completed" for i in ids),
        within_s=400,
    )
    assert svc.fleet.traffic.least_gap_m >= TrafficParams().field_m


def _in_aisle(svc: InProcessService, prefix: int) -> set[str]:
    """The first `prefix` letters of the ids of the robots on a mission inside the narrow
    aisle now, from their true states (as the traffic rules last had them: the poses on the
    API are as old as the last telemetry published)."""
    ux, uy = (Q[0] - P[0]) / math.dist(P, Q), (Q[1] - P[1]) / math.dist(P, Q)
    out = set()
    for st in svc.fleet.traffic.world.states.values():
        dx, dy = st.x - P[0], st.y - P[1]
        if st.route and 2 < dx * ux + dy * uy < 62 and abs(dy * ux - dx * uy) < 1.5:
            out.add(st.id[:prefix])
    return out


def _legs(points: list[tuple[float, float]], speed_mps: float = 0.8) -> list[dict[str, float]]:
    """Waypoints after the first point, each leg planned at `speed_mps` plus 4 s."""
    return [
        _wp(*b, round(math.dist(a, b) / speed_mps + 4.0, 1)) for a, b in itertools.pairwise(points)
    ]


def test_thirty_robots_through_the_blocked_aisle_from_both_ends_all_complete(
    tmp_path: Path,
) -> None:
    """25 robots in two files in the corridor south-east of the aisle, bound for the north
    through it, and 5 north of it bound for the south-east; an obstacle blocks the aisle for
    the first 60 s. Every mission completes, the aisle drains one direction at a time (never
    a robot of each inside), no ring of waits is left, and no two robots come inside the
    protective field."""
    svc = InProcessService(tmp_path, workers=2)
    try:
        routes = dict(aisle_fleet())
        for rid, pts in routes.items():
            pose = {"x": pts[0][0], "y": pts[0][1], "theta": 0.0}
            assert svc.http.post("/robots", json={"id": rid, "pose": pose}).status_code == 201
        yaw = math.atan2(Q[1] - P[1], Q[0] - P[0])
        blocked = {"x": 70.0, "y": 25.0, "yaw": yaw, "width_m": 1.2, "depth_m": 0.5}
        assert svc.http.post("/obstacles", json={**blocked, "lifetime_s": 60}).status_code == 201
        ids = []
        for rid, pts in routes.items():
            m = svc.http.post("/missions", json={"robot_id": rid, "waypoints": _legs(pts)})
            assert m.status_code == 201, m.text
            ids.append(m.json()["id"])
        both: list[float] = []
        t = 0.0
        while t < 1200.0:
            for _ in range(20):  # the service's own pace: a traffic decision every 0.5 s
                svc.advance(0.1)
            t += 2.0
            if len(_in_aisle(svc, 2)) == 2:
                both.append(t)
            listed = svc.http.get("/missions", params={"limit": 100}).json()["missions"]
            status = {m["id"]: m["status"] for m in listed}
            if all(status.get(i) == "completed" for i in ids):
                break
        assert [status.get(i) for i in ids] == ["completed"] * 30, status
        assert both == []
        assert [d for d in svc.fleet.traffic.deadlocks] == []
        # (two robots sent aside at the north-west mouth's leg end, (50, 50), went back
        # together and stopped 0.17-0.22 m apart: each took its order, held at the next
        # leg's start, for one not on its leg)
        assert svc.fleet.traffic.least_gap_m >= TrafficParams().field_m
    finally:
        svc.close()


def test_a_starved_api_delays_grants_but_never_lets_robots_into_the_aisle_head_on(
    svc: InProcessService,
) -> None:
    """The platoon of three against two oncoming robots, with the API's traffic decisions
    and relays only every 10 s of world time (the fleet ticks once per 2 s advanced; it
    decides every fifth tick): the workers hold each robot to its last order, so the
    robots wait longer at the mouths, but no robot of each direction is ever inside the
    aisle at once, and every mission completes."""
    starts = {"p1": P, "p2": (47.5, 53.1), "p3": (45.0, 56.25), "o1": (90.0, -8.0)}
    starts["o2"] = (97.0, -1.0)
    for rid, (x, y) in starts.items():
        r = svc.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": y}})
        assert r.status_code == 201, r.text
    ids = []
    for rid in starts:
        wps = [_wp(*Q, 60), _wp(150, 1, 60)] if rid[0] == "p" else [_wp(*Q, 10), _wp(*P, 60)]
        m = svc.http.post("/missions", json={"robot_id": rid, "waypoints": wps})
        assert m.status_code == 201, m.text
        ids.append(m.json()["id"])
    both = []
    for _ in range(600):
        svc.advance(2.0)
        if len(_in_aisle(svc, 1)) == 2:
            both.append(svc.clock.now())
        listed = svc.http.get("/missions", params={"limit": 100}).json()["missions"]
        status = {m["id"]: m["status"] for m in listed}
        if all(status.get(i) == "completed" for i in ids):
            break
    assert [status.get(i) for i in ids] == ["completed"] * 5
    assert both == []
    # Not asserted: the protective field, nor even no contact. With a follower's hold 10 s
    # old and the other worker's robots 2 s old to its lasers, two robots have touched in
    # some runs (a finding for the next issue: the lasers do not stop what stale relays hide).


def test_a_decision_in_progress_holds_neither_the_relay_nor_a_request(
    svc: InProcessService, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The decision runs in its own thread: while one is held up, the ticks go on relaying
    the states with the last orders and the API answers; the view comes in at the first
    tick after the decision is done."""
    import threading

    from sim.traffic import Traffic

    for rid, (x, y) in (("a", (50, 56)), ("b", (96, -1))):
        svc.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": y, "theta": 0}})
    for rid, wps in (
        ("a", [_wp(*P, 15), _wp(*Q, 85)]),
        ("b", [_wp(*Q, 15), _wp(*P, 70)]),
    ):
        svc.http.post("/missions", json={"robot_id": rid, "waypoints": wps})
    svc.advance(1.0)
    traffic = svc.fleet.traffic
    release, began = threading.Event(), threading.Event()
    decide = Traffic.update

    def held_up(self: Traffic, agents: Any, t_s: float) -> Any:
        began.set()
        assert release.wait(60.0)
        return decide(self, agents, t_s)

    monkeypatch.setattr(Traffic, "update", held_up)
    relayed = []
    share = svc.backend.share_world

    def relay(states: Any, orders: Any) -> None:
        relayed.append(orders)
        share(states, orders)

    monkeypatch.setattr(svc.backend, "share_world", relay)
    before = traffic.view

    def tick() -> None:
        svc.backend.advance(0.1)
        svc.fleet.holdups.tick()
        svc.settle()

    # ticks until a decision is due and has started: every fifth tick at the earliest, and
    # later on a loaded machine (no more than DECIDE_MAX_DUTY of the wall time deciding)
    ticks, deadline = 0, time.monotonic() + 60.0
    while not began.wait(0.02):
        assert time.monotonic() < deadline, "no decision started within a minute"
        tick()
        ticks += 1
    for _ in range(10):  # ten more ticks while it stays held up
        tick()
    assert not release.is_set()
    assert len(relayed) == ticks + 10 and traffic.view is before  # relayed, the last orders
    assert relayed[-1]["a"].order == before.yields.get("a")
    assert svc.http.get("/healthz").status_code == 200
    assert svc.http.get("/robots").status_code == 200
    release.set()
    assert traffic.settle()  # done: the view it made is taken up
    assert traffic.view is not before and {"a", "b"} <= set(traffic.view.standing)


def test_a_tick_after_the_traffic_is_closed_does_nothing(
    svc: InProcessService, caplog: pytest.LogCaptureFixture
) -> None:
    """The service's shutdown closes the traffic rules while their ticker may still run
    once: that tick neither decides (the decider is gone) nor relays, and logs nothing."""
    svc.http.post("/robots", json={"id": "a", "pose": {"x": 50, "y": 56, "theta": 0}})
    svc.http.post("/missions", json={"robot_id": "a", "waypoints": [_wp(*P, 15), _wp(*Q, 85)]})
    svc.advance(1.0)
    traffic = svc.fleet.traffic
    traffic.close()
    relayed: list[Any] = []
    svc.backend.share_world = lambda states, orders: relayed.append(orders)  # type: ignore[method-assign]
    with caplog.at_level("WARNING"):
        for _ in range(12):
            svc.backend.advance(0.1)
            assert traffic.tick() is False and traffic.adopt_now() is False
    assert relayed == [] and caplog.records == []


def test_a_robot_waits_where_it_starts_until_the_rules_have_seen_its_route(
    svc: InProcessService,
) -> None:
    """No grant, no entry from a mission's first period: with no traffic decision after
    its start (the API starved), the robot keeps still; the first decision that saw its
    route lets it go."""
    for rid, (x, y) in (("a", (50, 56)), ("b", (96, -1))):
        svc.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": y, "theta": 0}})
    svc.advance(1.0)  # the rules have seen both robots, idle
    m = svc.http.post("/missions", json={"robot_id": "a", "waypoints": [_wp(*P, 15)]})
    assert m.status_code == 201, m.text

    def pose() -> tuple[float, float]:
        r = svc.http.get("/robots/a").json()
        return r["pose"]["x"], r["pose"]["y"]

    for _ in range(30):  # 3 s of world time with no traffic tick
        svc.backend.advance(0.1)
        svc.fleet.tick()
        svc.settle()
    assert svc.http.get(f"/missions/{m.json()['id']}").json()["status"] == "running"
    assert math.dist(pose(), (50, 56)) < 0.05
    for _ in range(30):  # the rules decide again: it goes
        svc.advance(0.1)
    assert math.dist(pose(), (50, 56)) > 0.5


def _head_on(tmp_path: Path, decider: str, kill_at: int | None = None) -> list[float]:
    """Robots a and b head on through the narrow aisle, in process on the test's clock,
    the rules decided by `decider`; with `kill_at`, the decider process is killed at that
    step. The two missions' lateness [s]."""
    import os
    import signal

    tmp_path.mkdir()
    s = InProcessService(tmp_path, workers=2, traffic_decider=decider)
    try:
        for rid, (x, y) in (("a", (50, 56)), ("b", (96, -1))):
            r = s.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": y, "theta": 0}})
            assert r.status_code == 201, r.text
        ids = []
        for rid, wps in (
            ("a", [_wp(*P, 15), _wp(*Q, 85), _wp(90, -8, 15)]),
            ("b", [_wp(*Q, 15), _wp(*P, 70), _wp(44, 56, 15)]),
        ):
            m = s.http.post("/missions", json={"robot_id": rid, "waypoints": wps})
            assert m.status_code == 201, m.text
            ids.append(m.json()["id"])
        pool = s.fleet.traffic._pool
        for step in range(3000):
            if step == kill_at:
                (pid,) = list(pool._processes)  # type: ignore[attr-defined]
                os.kill(pid, signal.SIGKILL)
            s.advance(0.1)
            if step == 20 and decider == "process" and kill_at is None:
                # the decider runs below the workers' priority: their loops come first
                (pid,) = list(s.fleet.traffic._pool._processes)  # type: ignore[attr-defined]
                own = os.getpriority(os.PRIO_PROCESS, 0)
                assert os.getpriority(os.PRIO_PROCESS, pid) == min(own + DECIDER_NICE, 19)
            got = [s.http.get(f"/missions/{i}").json() for i in ids]
            if all(g["status"] == "completed" for g in got):
                break
        assert [g["status"] for g in got] == ["completed", "completed"], got
        assert s.fleet.traffic.deadlocks == []
        if kill_at is not None:
            assert s.fleet.traffic._pool is not pool  # a new decider
        return [g["lateness_s"] for g in got]
    finally:
        s.close()


def test_the_decider_process_decides_as_the_thread_does_and_is_started_again_if_it_dies(
    tmp_path: Path,
) -> None:
    """The service decides in a process of its own: on the test's clock its run is the
    thread's to the bit (a decision is a pure function of the states and the rules' own
    memory); killed mid-run, it is started again and the two robots still pass each
    other, one of them late for the other."""
    thread = _head_on(tmp_path / "t", "thread")
    process = _head_on(tmp_path / "p", "process")
    assert process == thread and max(thread) > 5
    killed = _head_on(tmp_path / "k", "process", kill_at=150)
    assert max(killed) > 5


def test_a_long_decision_is_followed_by_the_next_only_after_twice_its_time() -> None:
    """A decision that took 2 s of wall time (1000 robots) is followed by the next no
    sooner than 4 s after it began, however many ticks have passed: the decider takes at
    most half a core from the robots' control loops. A quick one (20 ms) is followed at the
    next half second of world time as before, or sooner while it takes under a fifth of
    the time since it began."""
    import time

    ft = FleetTraffic.__new__(FleetTraffic)
    ft._since, ft.decided_s = DECIDE_EVERY, 2.0
    ft._began_wall = time.perf_counter() - 3.0
    assert not ft._due(wait=False)
    ft._began_wall = time.perf_counter() - 2.0 / DECIDE_MAX_DUTY - 0.01
    assert ft._due(wait=False)
    ft._since, ft.decided_s = 1, 0.02
    ft._began_wall = time.perf_counter() - 0.05
    assert not ft._due(wait=False)
    ft._began_wall = time.perf_counter() - 0.02 / DECIDE_DUTY - 0.01
    assert ft._due(wait=False)
    ft._began_wall = time.perf_counter()  # the hand-moved clock decides by ticks alone
    assert not ft._due(wait=True)
    ft._since = DECIDE_EVERY
    assert ft._due(wait=True)
