"""/readyz: 200 only with the store's writer and every worker up; 503 with the reasons."""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from service.workers.backend import WorkerStatus
from tests.service.inprocess import InProcessService
from tests.service.test_e2e import ServeProcess

READY_BOUND_S = 60  # [s] a bound that stops a broken test, not a measurement


@pytest.fixture
def srv(tmp_path: Path) -> Iterator[InProcessService]:
    server = InProcessService(tmp_path)
    yield server
    server.close()


def test_ready_when_the_store_and_the_workers_are_up(srv: InProcessService) -> None:
    r = srv.http.get("/readyz")
    assert r.status_code == 200
    assert r.json() == {"status": "ready", "reasons": [], "store": True, "workers_ready": 1,
                        "workers": 1}  # fmt: skip
    assert srv.http.get("/healthz").status_code == 200


def test_a_worker_down_is_503_naming_it(
    srv: InProcessService, monkeypatch: pytest.MonkeyPatch
) -> None:
    up = srv.backend.status()
    for down, words in (
        ({"alive": False, "ready": False}, "Worker 0 died and is being restarted"),
        ({"ready": False, "restarts": 1}, "Worker 0 was restarted and has not reported yet"),
    ):
        statuses = [dataclasses.replace(up[0], **down)]  # type: ignore[arg-type]

        def status(statuses: list[WorkerStatus] = statuses) -> list[WorkerStatus]:
            return statuses

        monkeypatch.setattr(srv.backend, "status", status)
        r = srv.http.get("/readyz")
        assert r.status_code == 503
        body = r.json()
        assert body["status"] == "not_ready" and body["workers_ready"] == 0
        assert len(body["reasons"]) == 1 and body["reasons"][0].startswith(words)
        assert srv.http.get("/healthz").status_code == 200  # liveness is another question


def test_a_stopping_service_and_a_dead_store_are_not_ready(srv: InProcessService) -> None:
    srv.services.stopping = True
    r = srv.http.get("/readyz")
    assert r.status_code == 503 and "stopping" in r.json()["reasons"][0]
    srv.services.stopping = False
    srv.services.store.close()  # the lifespan's own close comes later and does nothing
    r = srv.http.get("/readyz")
    assert r.status_code == 503
    assert r.json()["store"] is False and "writer thread" in r.json()["reasons"][0]


def test_readyz_needs_no_token(tmp_path: Path) -> None:
    srv = InProcessService(tmp_path, token="s3cret")
    try:
        assert srv.http.get("/readyz").status_code == 200
        assert srv.http.get("/robots").status_code == 401
    finally:
        srv.close()


def _until_ready(http: httpx.Client) -> None:
    deadline = time.monotonic() + READY_BOUND_S
    while http.get("/readyz").status_code != 200:
        assert time.monotonic() < deadline, "ontime serve never became ready"
        time.sleep(0.01)  # the worker processes start on their own: there is no clock to drive


@pytest.mark.e2e
def test_a_worker_killed_is_not_ready_until_restarted(tmp_path: Path) -> None:
    serve = ServeProcess(tmp_path / "ontime.db")
    try:
        _until_ready(serve.http)
        robot = {"id": "amr-1", "pose": {"x": 0, "y": 0}}
        assert serve.http.post("/robots", json=robot).status_code == 201
        worker = next(
            w for w in serve.http.get("/healthz").json()["workers"] if "amr-1" in w["robots"]
        )
        # A prober as tight as it can be: the restart takes a few tens of milliseconds.
        answers: list[tuple[int, list[str]]] = []
        stop = threading.Event()

        def probe() -> None:
            with httpx.Client(base_url=serve.base, timeout=30) as http:
                while not stop.is_set():
                    r = http.get("/readyz")
                    answers.append((r.status_code, r.json()["reasons"]))

        prober = threading.Thread(target=probe, daemon=True)
        prober.start()
        try:
            while not answers:
                time.sleep(0.001)
            os.kill(worker["pid"], signal.SIGKILL)
            deadline = time.monotonic() + READY_BOUND_S
            while not (any(s == 503 for s, _ in answers) and answers[-1][0] == 200):
                assert time.monotonic() < deadline, f"no 503 then 200: {answers[-3:]}"
                time.sleep(0.005)
        finally:
            stop.set()
            prober.join(30)
        refused = [reasons for s, reasons in answers if s == 503]
        assert all(
            reasons and all(f"Worker {worker['index']} " in r for r in reasons)
            for reasons in refused
        ), refused[:3]
        first_503 = next(i for i, (s, _) in enumerate(answers) if s == 503)
        assert all(s == 200 for s, _ in answers[:first_503])  # ready before the kill
        health = serve.http.get("/healthz").json()
        assert health["workers"][worker["index"]]["restarts"] == 1
        assert health["workers"][worker["index"]]["pid"] != worker["pid"]
    finally:
        assert serve.stop() == 0
