"""Request ids and `--log-format json`: one JSON object per line, the ids where they apply."""

from __future__ import annotations

import io
import json
import logging
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from service.logs import ContextFields, json_formatter, request_id
from tests.service.conftest import free_port
from tests.service.inprocess import InProcessService

BOUND_S = 120  # [s] a bound that stops a broken test, not a measurement
ROBOT = {"id": "amr-1", "pose": {"x": 0, "y": 0, "theta": 0}}
MISSION = {"robot_id": "amr-1", "waypoints": [{"x": 5, "y": 0, "theta": 0, "duration_s": 30}]}


@pytest.fixture
def srv(tmp_path: Path) -> Iterator[InProcessService]:
    server = InProcessService(tmp_path)
    yield server
    server.close()


def test_a_sane_request_id_is_echoed_and_any_other_replaced(srv: InProcessService) -> None:
    r = srv.http.get("/robots", headers={"X-Request-ID": "mes-42.a:b"})
    assert r.status_code == 200 and r.headers["x-request-id"] == "mes-42.a:b"
    made = [srv.http.get("/robots").headers["x-request-id"] for _ in range(2)]
    assert made[0] != made[1] and all(len(m) == 32 for m in made)
    for bad in ("a b", "x" * 129, "<script>", ""):
        given = srv.http.get("/robots", headers={"X-Request-ID": bad}).headers["x-request-id"]
        assert given != bad and len(given) == 32


def test_a_refusal_carries_its_request_id_too(tmp_path: Path) -> None:
    srv = InProcessService(tmp_path, token="s3cret")
    try:
        r = srv.http.get("/robots", headers={"X-Request-ID": "probe-1"})
        assert r.status_code == 401 and r.headers["x-request-id"] == "probe-1"
    finally:
        srv.close()


def test_a_json_line_has_the_fields_and_the_request_id() -> None:
    out = io.StringIO()
    handler = logging.StreamHandler(out)
    handler.setFormatter(json_formatter())
    handler.addFilter(ContextFields())
    logger = logging.getLogger("ontime.test.json")
    logger.addHandler(handler)
    logger.propagate = False
    logger.setLevel(logging.INFO)
    token = request_id.set("req-7")
    try:
        logger.info("Mission %s: %s.", "m-1", "running", extra={"robot_id": "amr-1",
                                                                "mission_id": "m-1"})  # fmt: skip
    finally:
        request_id.reset(token)
        logger.removeHandler(handler)
    logger.info("outside any request")  # no handler now: nothing more in `out`
    lines = out.getvalue().splitlines()
    assert len(lines) == 1
    line = json.loads(lines[0])
    assert line["message"] == "Mission m-1: running."
    assert line["level"] == "INFO" and line["logger"] == "ontime.test.json"
    assert line["time"].endswith("+00:00")  # ISO 8601, UTC
    assert (line["robot_id"], line["mission_id"], line["request_id"]) == ("amr-1", "m-1", "req-7")


def _serve_json(db: Path, out: Any) -> tuple[subprocess.Popen[bytes], str]:
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli.main", "serve", "--port", str(port), "--db", str(db),
         "--speed", "50", "--no-dashboard", "--workers", "1", "--log-format", "json"],
        stdout=out,
        stderr=subprocess.STDOUT,
    )  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + BOUND_S
    while True:
        assert proc.poll() is None, "ontime serve exited"
        try:
            if httpx.get(base + "/readyz", timeout=1).status_code == 200:
                return proc, base
        except httpx.HTTPError:
            pass
        assert time.monotonic() < deadline, "ontime serve did not come up"
        time.sleep(0.05)  # waiting for a process to bind: there is no clock to drive


@pytest.mark.e2e
def test_serve_with_json_logs(tmp_path: Path) -> None:
    log_path = tmp_path / "serve.log"
    with log_path.open("wb") as out:
        proc, base = _serve_json(tmp_path / "ontime.db", out)
        try:
            with httpx.Client(base_url=base, timeout=30) as http:
                listed = http.get("/robots", headers={"X-Request-ID": "mes-list-1"})
                assert listed.headers["x-request-id"] == "mes-list-1"
                added = http.post("/robots", json=ROBOT)
                made = http.post("/missions", json=MISSION)
                assert added.status_code == 201 and made.status_code == 201, made.text
                mission_id = made.json()["id"]
                deadline = time.monotonic() + BOUND_S
                while http.get(f"/missions/{mission_id}").json()["status"] != "completed":
                    assert time.monotonic() < deadline, "the mission never completed"
                    time.sleep(0.05)  # a server in another process: no clock to drive
        finally:
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(30) == 0
    text = log_path.read_text()
    lines = [json.loads(line) for line in text.splitlines() if line.strip()]  # every one
    assert lines and all({"time", "level", "logger", "message"} <= line.keys() for line in lines)
    assert not [line for line in lines if "color_message" in line]
    access = [line for line in lines if line["logger"] == "uvicorn.access"]
    mine = [line for line in access if line.get("request_id") == "mes-list-1"]
    assert len(mine) == 1 and "GET /robots" in mine[0]["message"]
    assert mine[0]["method"] == "GET" and mine[0]["path"] == "/robots"
    assert mine[0]["status"] == 200
    assert all(line.get("request_id") for line in access)
    about = [line for line in lines if line.get("mission_id") == mission_id]
    assert [line["status"] for line in about] == ["queued", "running", "completed"]
    assert all(line["robot_id"] == "amr-1" for line in about)
    # the mission's queued line was written while its POST was served: it has that id
    assert about[0]["request_id"] == made.headers["x-request-id"]
