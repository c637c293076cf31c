"""The relay between workers sends each worker only the other workers' robots near its own,
and a robot coming close is seen in time."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from service.workers.backend import RELAY_REACH_M, Placement, worlds_for
from service.workers.protocol import TrafficOrder
from sim.shared import RobotState
from tests.service.inprocess import InProcessService


def _states(rng: np.random.Generator, n: int, spread_m: float) -> tuple[RobotState, ...]:
    out = []
    for i in range(n):
        x, y = (float(v) for v in rng.uniform(-spread_m, spread_m, 2))
        if i % 17 == 0:  # on a cell's edge
            x = RELAY_REACH_M * round(x / RELAY_REACH_M)
        out.append(RobotState(f"r{i:03d}", x, y, 0.0, 1.0, 0.0))
    return tuple(out)


@pytest.mark.parametrize("seed", range(5))
def test_every_robot_within_reach_of_one_of_a_workers_own_is_sent_to_it(seed: int) -> None:
    rng = np.random.default_rng(seed)
    placement = Placement(3)
    states = _states(rng, 300, 120.0)
    for s in states:
        placement.place(s.id)
    orders = {s.id: TrafficOrder(s.id, None, (), 0.0) for s in states}
    sent_in_all = 0
    for index, shared in enumerate(worlds_for(placement, 3, states, orders)):
        own = [s for s in states if placement.worker_of(s.id) == index]
        others = [s for s in states if placement.worker_of(s.id) != index]
        sent = {s.id for s in shared.states}
        near = {
            o.id
            for o in others
            if any(math.hypot(o.x - m.x, o.y - m.y) <= RELAY_REACH_M for m in own)
        }
        assert near <= sent  # all within reach ...
        assert not sent & {m.id for m in own}  # ... none of its own ...
        for o in (s for s in others if s.id in sent):  # ... and none beyond two cells
            assert any(math.hypot(o.x - m.x, o.y - m.y) <= 3 * RELAY_REACH_M for m in own)
        assert shared.elsewhere == len(others)
        assert {o.robot_id for o in shared.orders} == {m.id for m in own}
        assert [s.id for s in shared.states] == [o.id for o in others if o.id in sent]
        sent_in_all += len(sent)
    assert 0 < sent_in_all < 2 * len(states)  # some are sent, not all to everyone


def test_a_robot_lost_or_nowhere_is_counted_but_not_sent() -> None:
    placement = Placement(2)
    states = (
        RobotState("a", 0.0, 0.0, 0.0, 0.0, 0.0),
        RobotState("b", 1.0, 0.0, 0.0, 0.0, 0.0),
        RobotState("lost", math.nan, 0.0, 0.0, 0.0, 0.0),
    )
    for s in states:
        placement.place(s.id)  # a on 0, b on 1, lost on 0
    shared = worlds_for(placement, 2, states, {})[1]
    assert [s.id for s in shared.states] == ["a"] and shared.elsewhere == 2


@pytest.fixture
def open_svc(tmp_path: Path) -> Iterator[InProcessService]:
    s = InProcessService(tmp_path, workers=2, map_name="open")
    yield s
    s.close()


def _wp(x: float, y: float, d: float) -> dict[str, float]:
    return {"x": x, "y": y, "theta": 0.0, "duration_s": d}


def test_a_robot_on_another_worker_is_relayed_before_it_comes_into_view(
    open_svc: InProcessService,
) -> None:
    """b, on the other worker, drives from 60 m away to 3 m beside a: a's worker is not told
    of b while it is far, and is told of it before it comes within the view radius, so
    that from then on b is in a's view at every tick (and the other way round)."""
    svc = open_svc
    for rid, x in (("a", 0.0), ("b", 60.0)):
        r = svc.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": 3.0, "theta": 0}})
        assert r.status_code == 201, r.text
    workers = {w["index"]: w["robots"] for w in svc.http.get("/healthz").json()["workers"]}
    assert sorted(map(tuple, workers.values())) == [("a",), ("b",)]
    of = {rid: svc.backend._slots[i].worker for i, ids in workers.items() for rid in ids}
    m = svc.http.post("/missions", json={"robot_id": "b", "waypoints": [_wp(3.0, 3.0, 60.0)]})
    assert m.status_code == 201, m.text
    truth = svc.fleet.traffic.world
    radius = of["a"].world.view_radius_m
    far_ticks = near_ticks = 0
    for _ in range(900):
        svc.advance(0.1)
        a, b = truth.states["a"], truth.states["b"]
        gap = math.hypot(a.x - b.x, a.y - b.y)
        if gap > 3 * RELAY_REACH_M:
            assert "b" not in of["a"].world.states  # far: not relayed
            far_ticks += 1
        if gap <= radius:
            assert "robot:b" in {o.id for o in of["a"].world.view("a")}
            assert "robot:a" in {o.id for o in of["b"].world.view("b")}
            near_ticks += 1
        assert of["a"].elsewhere == of["b"].elsewhere == 1
        if svc.http.get(f"/missions/{m.json()['id']}").json()["status"] == "completed":
            break
    assert far_ticks > 10 and near_ticks > 10
