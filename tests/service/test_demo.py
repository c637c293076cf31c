"""`ontime serve --demo`: three robots on the paper's scenarios 2, 3 and 4, repeating."""

from __future__ import annotations

from collections.abc import Callable

from tests.service.conftest import Server, wait_for


def test_the_demo_replans_alerts_and_starts_over(make_server: Callable[..., Server]) -> None:
    srv = make_server(demo=True, speed=50.0)
    with srv.ws("/ws/alerts") as alerts, srv.ws("/ws/telemetry") as tel:
        wait_for(tel, lambda m: m["type"] == "snapshot")
        wait_for(tel, lambda m: m["type"] == "event" and m["kind"] == "replanned")
        late = wait_for(alerts, lambda m: m["type"] == "margin_negative")
        assert late["robot_id"] in ("scenario-3", "scenario-4")
        first = wait_for(alerts, lambda m: m["type"] == "mission_completed", timeout_s=300)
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
    assert sorted(r["id"] for r in srv.http.get("/robots").json()) == [
        "scenario-2",
        "scenario-3",
        "scenario-4",
    ]
