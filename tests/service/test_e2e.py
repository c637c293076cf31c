"""End to end: `ontime serve` as a process on free ports with a real database file and the
real simulation; the paper's scenario 4 through POST /missions at --speed 50."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.sync.client import connect

from tests.service.conftest import free_port, mission_status, wait_for

pytestmark = pytest.mark.e2e


class ServeProcess:
    def __init__(
        self,
        db: Path,
        speed: float = 50.0,
        extra: Sequence[str] = (),
        env: Mapping[str, str] | None = None,
    ) -> None:
        """`ontime serve` on `db` at `speed`, with `extra` options and `env` for its
        environment (this process's by default)."""
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "cli.main",
                "serve",
                "--port",
                str(self.port),
                "--db",
                str(db),
                "--speed",
                str(speed),
                "--no-dashboard",
                "--workers",
                "2",
                "--log-level",
                "warning",
                *extra,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=None if env is None else dict(env),
        )
        deadline = time.monotonic() + 60
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"ontime serve exited: {self.proc.stdout.read()}")  # type: ignore[union-attr]
            try:
                if httpx.get(self.base + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("ontime serve did not come up")
            time.sleep(0.05)  # waiting for a process to bind: there is no clock to drive
        self.http = httpx.Client(base_url=self.base, timeout=30)

    def ws(self, path: str) -> Any:
        return connect(f"ws://127.0.0.1:{self.port}{path}", open_timeout=10)

    def stop(self) -> int:
        self.http.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(30)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait(5)
            if self.proc.stdout is not None:
                self.proc.stdout.close()


@pytest.fixture
def db(tmp_path: Path) -> Path:
    return tmp_path / "ontime.db"


@pytest.fixture
def serve(db: Path) -> Iterator[ServeProcess]:
    srv = ServeProcess(db)
    yield srv
    srv.stop()


def scenario_body(n: int, robot_id: str) -> dict[str, Any]:
    from service.schemas import mission_to_dict
    from sim.scenarios import paper_mission

    body = mission_to_dict(paper_mission(n))
    body["robot_id"] = robot_id
    return body


def offline_lateness(n: int, tmp_path: Path) -> float:
    from service.schemas import mission_to_dict
    from sim.scenarios import paper_mission

    path = tmp_path / f"scenario{n}.json"
    path.write_text(json.dumps(mission_to_dict(paper_mission(n))))
    done = subprocess.run(
        [sys.executable, "-m", "cli.main", "simulate", str(path), "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    return float(json.loads(done.stdout)["final_lateness_s"])


def test_scenario_4_alerts_completes_like_simulate_and_survives_a_restart(
    serve: ServeProcess, db: Path, tmp_path: Path
) -> None:
    assert (
        serve.http.post("/robots", json={"id": "amr-4", "pose": {"x": 0, "y": 0}}).status_code
        == 201
    )
    with serve.ws("/ws/alerts") as alerts, serve.ws("/ws/telemetry?robot_id=amr-4") as tel:
        assert wait_for(tel, lambda m: True)["type"] == "snapshot"
        created = serve.http.post("/missions", json=scenario_body(4, "amr-4"))
        assert created.status_code == 201, created.text
        mid = created.json()["id"]
        alert = wait_for(alerts, lambda m: m["type"] == "margin_negative", timeout_s=300)
        assert alert["mission_id"] == mid and alert["robot_id"] == "amr-4"
        assert alert["margin_s"] < 0 and alert["predicted_lateness_s"] > 0
        assert alert["time"].endswith("Z") and "late" in alert["message"]
        done = wait_for(tel, mission_status(mid, "completed"), timeout_s=300)["mission"]
        last = wait_for(alerts, lambda m: m["type"] == "mission_completed", timeout_s=60)
        assert last["mission_id"] == mid
    expected = offline_lateness(4, tmp_path)
    assert expected > 10  # the paper's scenario 4 ends late
    assert done["lateness_s"] == pytest.approx(expected, abs=0.5)

    detail = serve.http.get(f"/missions/{mid}").json()
    kinds = [e["kind"] for e in detail["events"]]
    assert "obstacle_detected" in kinds and "replanned" in kinds and "margin_negative" in kinds
    assert [leg["actual_end_s"] is not None for leg in detail["legs"]] == [True, True, True]
    report = serve.http.get("/history/lateness", params={"robot_id": "amr-4"}).json()
    (row,) = report["robots"]
    assert row["completed"] == 1 and row["late"] == 1
    assert row["max_lateness_s"] == pytest.approx(done["lateness_s"])
    assert row["delay_by_cause_s"]["wait"] > 0
    # its forecasts, the 201's and the one made in the pool from its real start, judged late
    calibration = serve.http.get("/history/forecast", params={"robot_id": "amr-4"}).json()
    assert calibration["completed"] == 1
    for at in ("at_submit", "at_start"):
        judged = calibration[at]
        assert judged["n"] == 1 and judged["late_share"] == 1.0, calibration
        assert judged["brier"] == pytest.approx((1 - judged["mean_p_late"]) ** 2, abs=1e-3)
        assert judged["brier_skill"] is None  # one mission: no climatology to beat
    assert calibration["at_submit"]["mean_p_late"] == created.json()["forecast"]["p_late"]

    assert serve.stop() == 0  # a clean stop on SIGTERM
    again = ServeProcess(db)
    try:
        kept = again.http.get(f"/missions/{mid}").json()
        assert kept["status"] == "completed"
        assert kept["lateness_s"] == pytest.approx(done["lateness_s"])
        assert [r["id"] for r in again.http.get("/robots").json()] == ["amr-4"]
        assert again.http.get("/history/forecast").json() == calibration
    finally:
        again.stop()


def test_a_worker_killed_mid_mission_the_mission_completes_with_the_fault(
    serve: ServeProcess,
) -> None:
    assert (
        serve.http.post("/robots", json={"id": "amr-2", "pose": {"x": 0, "y": 0}}).status_code
        == 201
    )
    with serve.ws("/ws/telemetry?robot_id=amr-2") as tel, serve.ws("/ws/alerts") as alerts:
        wait_for(tel, lambda m: True)
        mid = serve.http.post("/missions", json=scenario_body(2, "amr-2")).json()["id"]
        wait_for(tel, lambda m: m["type"] == "pose" and (m["t_s"] or 0) > 40, timeout_s=300)
        worker = next(
            w for w in serve.http.get("/healthz").json()["workers"] if "amr-2" in w["robots"]
        )
        os.kill(worker["pid"], signal.SIGKILL)
        fault = wait_for(alerts, lambda m: m["type"] == "worker_failed", timeout_s=30)
        assert fault["mission_id"] == mid and str(worker["pid"]) in fault["message"]
        done = wait_for(tel, mission_status(mid, "completed"), timeout_s=300)["mission"]
    assert done["lateness_s"] is not None
    detail = serve.http.get(f"/missions/{mid}").json()
    faults = [e for e in detail["events"] if e["kind"] == "worker_failed"]
    assert len(faults) == 1 and faults[0]["data"]["pid"] == worker["pid"]
    assert [e["kind"] for e in detail["events"]].count("mission_completed") == 1
    health = serve.http.get("/healthz").json()
    assert health["status"] == "ok" and health["workers"][worker["index"]]["restarts"] == 1


def test_running_missions_end_interrupted_after_the_process_is_killed(db: Path) -> None:
    srv = ServeProcess(db)
    try:
        srv.http.post("/robots", json={"id": "amr-3", "pose": {"x": 0, "y": 0}})
        with srv.ws("/ws/telemetry?robot_id=amr-3") as tel:
            wait_for(tel, lambda m: True)
            mid = srv.http.post("/missions", json=scenario_body(3, "amr-3")).json()["id"]
            seen = wait_for(tel, lambda m: m["type"] == "pose" and (m["t_s"] or 0) > 20)
        srv.proc.kill()  # no clean shutdown: the next start finds the mission running
        srv.proc.wait(10)
    finally:
        srv.stop()
    again = ServeProcess(db)
    try:
        m = again.http.get(f"/missions/{mid}").json()
        assert m["status"] == "interrupted"
        assert m["t_s"] >= seen["t_s"] - 5  # the last 2 Hz history row before the kill
        assert m["ended_at"] >= m["started_at"] and m["lateness_s"] is None
    finally:
        again.stop()


def test_a_mission_queued_behind_a_late_one_is_predicted_late_while_queued(
    db: Path,
) -> None:
    """The schedule's truth through `ontime serve`: A meets scenario 4's obstacles and ends
    about 19 s late; B, queued behind it, is due 5 s after A's deadline plus B's least
    time, so it holds only if A is on time."""
    from datetime import UTC, datetime, timedelta

    from sim.planning import plan_mission
    from sim.types import MissionSpec, Pose, Waypoint
    from tests.service.conftest import receive

    speed = 20.0
    srv = ServeProcess(db, speed=speed)
    try:
        assert srv.http.post("/robots", json={"id": "r1", "pose": {"x": 0, "y": 0}}).is_success
        back = {"x": 110.0, "y": 1.0, "theta": 0.0, "duration_s": 45.0}
        t_max_b = plan_mission(MissionSpec(Pose(150, 1, 0), (Waypoint(**back),))).min_duration_s
        with srv.ws("/ws/alerts") as alerts, srv.ws("/ws/telemetry?robot_id=r1") as tel:
            assert wait_for(tel, lambda m: True)["type"] == "snapshot"
            a = srv.http.post("/missions", json=scenario_body(4, "r1")).json()
            due = datetime.fromisoformat(a["deadline_at"]) + timedelta(
                seconds=(t_max_b + 5.0) / speed
            )
            body = {
                "robot_id": "r1",
                "waypoints": [back],
                "due_at": due.astimezone(UTC).isoformat(),
            }
            created = srv.http.post("/missions", json=body)
            assert created.status_code == 201, created.text
            b = created.json()
            assert b["status"] == "queued" and b["margin_s"] == pytest.approx(5.0, abs=0.05)
            starts = datetime.fromisoformat(b["predicted_start_at"])
            assert (starts - datetime.fromisoformat(a["predicted_end_at"])).total_seconds() * (
                speed
            ) == pytest.approx(0.0, abs=0.05)  # B starts when A is predicted to end
            cleared = 0
            predicted: float | None = None
            deadline = time.monotonic() + 300
            while True:
                assert time.monotonic() < deadline, "B never completed"
                msg = receive(tel, 60)
                if msg["type"] == "event" and msg["mission_id"] == a["id"]:
                    cleared += msg["kind"] == "obstacle_cleared"
                if msg["type"] != "mission" or msg["mission"]["id"] != b["id"]:
                    continue
                shown = msg["mission"]
                if cleared == 2 and predicted is None:
                    # the first prediction made after A's last obstacle cleared
                    assert shown["status"] == "queued"
                    predicted = shown["predicted_lateness_s"]
                if shown["status"] == "completed":
                    done = shown
                    break
            flag = wait_for(
                alerts,
                lambda m: m["type"] == "mission_predicted_late" and m["mission_id"] == b["id"],
                timeout_s=30,
            )
        assert flag["time"] < done["started_at"]  # raised while B was still queued
        assert a["id"] in flag["message"] and flag["margin_s"] < 0
        assert predicted is not None and done["lateness_s"] > 10
        assert done["lateness_s"] == pytest.approx(predicted, abs=0.5)
        causes = {c["cause"]: c["lateness_share_s"] for c in done["causes"]}
        assert causes[f"queue:{a['id']}"] > 10
        assert sum(causes.values()) == pytest.approx(done["lateness_s"])
        assert srv.http.get(f"/missions/{b['id']}").json()["causes"] == done["causes"]
    finally:
        srv.stop()
