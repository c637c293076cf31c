"""`ontime serve --demo`: three robots on the paper's scenarios 2, 3 and 4, repeating, and a
shuttle that meets them in the aisle of their second leg."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from service.demo import ROBOT_IDS, SHUTTLE
from tests.service.conftest import Server, wait_for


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
