"""`ontime serve --demo`: three robots on the paper's scenarios 2, 3 and 4, repeating, and a
shuttle that meets them in the aisle of their second leg."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from service.demo import ROBOT_IDS, SHUTTLE
from sim.traffic import TrafficParams
from tests.service.conftest import Server, receive, wait_for


def test_the_demo_replans_alerts_and_starts_over(make_server: Callable[..., Server]) -> None:
    srv = make_server(demo=True, speed=50.0)
    with srv.ws("/ws/alerts") as alerts, srv.ws("/ws/telemetry") as tel:
        snapshot = wait_for(tel, lambda m: m["type"] == "snapshot")
        # a robot re-plans, and a robot yields to another: the traffic message names both
        # (or the snapshot did, when the yield was in force already); either may come first
        seen: dict[str, dict[str, Any]] = {}
        if snapshot.get("yields"):
            seen["traffic"] = snapshot

        def both(m: dict[str, Any]) -> bool:
            if m["type"] == "event" and m["kind"] == "replanned":
                seen.setdefault("replanned", m)
            if m["type"] == "traffic" and m["yields"]:
                seen.setdefault("traffic", m)
            return len(seen) == 2

        if len(seen) < 2:
            wait_for(tel, both, timeout_s=300)  # a bound: a loaded machine runs it slower
        shown = seen["traffic"]
        y = shown["yields"][0]
        assert {y["robot_id"], y["for_robot"]} <= set(ROBOT_IDS)
        late = wait_for(alerts, lambda m: m["type"] == "margin_negative")
        assert late["robot_id"] in ROBOT_IDS
        first = wait_for(
            alerts,
            lambda m: m["type"] == "mission_completed" and m["robot_id"] != SHUTTLE,
            timeout_s=300,
        )
        # the robot that finished is put back at the start and runs its scenario again
        again = wait_for(
            tel,
            lambda m: (
                m["type"] == "mission"
                and m["mission"]["robot_id"] == first["robot_id"]
                and m["mission"]["status"] == "running"
                and m["mission"]["id"] != first["mission_id"]
            ),
            timeout_s=60,
        )
    assert again["mission"]["start"] == {"x": 0, "y": 0, "theta": 0}
    assert sorted(r["id"] for r in srv.http.get("/robots").json()) == sorted(ROBOT_IDS)


DEMO_WORLD_S = 1500.0  # [s] of world time: 25 min, a dozen runs of every scenario robot
DEMO_SPEED = 25.0  # world seconds per wall second


def _metric(text: str, name: str) -> float:
    for line in text.splitlines():
        if line.startswith(name + " "):
            return float(line.split()[1])
    raise AssertionError(f"{name} is not in /metrics")


@pytest.mark.alone
def test_the_demo_never_gridlocks_and_keeps_the_protective_field(
    make_server: Callable[..., Server],
) -> None:
    """25 min of world time: every robot completes run after run to the end, none stands
    still on a mission for more than 60 s with no obstacle in its way (robot_stuck: a robot
    queued behind one that waits for an obstacle is held by that obstacle), and no two
    chassis ever come closer than the protective field."""
    srv = make_server(demo=True, speed=DEMO_SPEED)
    completed: dict[str, list[float]] = {rid: [] for rid in ROBOT_IDS}
    with srv.ws("/ws/alerts") as alerts:
        while (world := srv.http.get("/healthz").json()["world_t_s"]) < DEMO_WORLD_S:
            try:
                msg = receive(alerts, timeout_s=5)
            except TimeoutError:
                continue  # a quiet spell: the clock still moves
            if msg["type"] == "mission_completed":
                completed[msg["robot_id"]].append(world)
    stuck = srv.http.get("/alerts", params={"type": "robot_stuck"}).json()["alerts"]
    assert stuck == []
    # run after run, to the end: no robot goes 500 s of world time without completing one
    # (a scenario run is planned for 180 s; the pause between runs is 3 s of wall time)
    for rid, ends in completed.items():
        assert len(ends) >= 3, (rid, ends)
        gaps = [b - a for a, b in zip([0.0, *ends], [*ends, world], strict=True)]
        assert max(gaps) < 500.0, (rid, ends)
    metrics = srv.http.get("/metrics").text
    assert _metric(metrics, "ontime_robot_gap_least_meters") >= TrafficParams().field_m
