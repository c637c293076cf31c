"""Benchmarks of the service: 100 live robots at --speed 1, and POST /missions under load
(cli/benchmarks/postload.py: open loop with 100 robots live, /healthz during dispatches).

Each figure runs a real `ontime serve` process on free 127.0.0.1 ports with its own
database file; the client here shares the machine with it, as a real client would.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from cli.benchmarks.baseline import PARSE_PATH

FLEET_ROBOTS = 100
FLEET_WINDOW_S = 30.0  # [s] wall, measured once every robot runs
POST_RATE_HZ = 100.0
POST_WINDOW_S = 10.0  # [s] wall, per endpoint
POST_ROBOTS = 10


def row_fleet(n: int, legs: int) -> list[tuple[dict[str, float], list[dict[str, float]]]]:
    """`n` robots' poses and missions on the paper map: rows of 20, 1.2 m apart (more than
    a robot's clearance) in its south-west corridor, each driving `legs` 40 m legs out and
    back along its row, 60 s each."""
    out = []
    for i in range(n):
        x, y = -8.0 + 1.2 * (i % 20), -10.6 + 1.2 * (i // 20 % 5)
        ends = [(x + 40.0, y), (x, y)]
        waypoints = [
            {"x": ends[k % 2][0], "y": y, "theta": 0.0, "duration_s": 60.0} for k in range(legs)
        ]
        out.append(({"x": x, "y": y, "theta": 0.0}, waypoints))
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


# `ontime serve` as a module run, and the same with the baseline route of the POST figures
SERVE = ("cli.main", "serve")
SERVE_WITH_BASELINE = ("cli.benchmarks.baseline",)


@contextmanager
def _serve(
    db: Path, *extra: str, command: tuple[str, ...] = SERVE, tree: Path | None = None
) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """`ontime serve` on a free port; `tree`: a checkout of another build to run instead
    (its own `cli` and `service` packages, for a figure measured before and after)."""
    port = _free_port()
    env = None
    if tree is not None:
        env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            *command,
            "--port",
            str(port),
            "--db",
            str(db),
            "--no-dashboard",
            "--log-level",
            "warning",
            *extra,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=tree,
        env=env,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        wait_up(base, proc)
        yield base, proc
    finally:
        stop_server(proc, 30.0)


def wait_up(base: str, proc: subprocess.Popen[bytes], timeout_s: float = 60.0) -> None:
    """Until the served process at `base` answers /healthz; RuntimeError when it exits or
    does not answer within `timeout_s` [s] wall."""
    deadline = time.monotonic() + timeout_s
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"ontime serve exited with {proc.returncode} before it came up")
        try:
            if httpx.get(base + "/healthz", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise RuntimeError("ontime serve did not come up")
        time.sleep(0.05)


def stop_server(proc: subprocess.Popen[bytes], grace_s: float) -> None:
    """Stop a served process: SIGTERM, `grace_s` [s] to shut down, then SIGKILL."""
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)


def periods_on_time(
    before: list[dict[str, Any]], after: list[dict[str, Any]]
) -> tuple[int, float | None]:
    """Control periods stepped between two /healthz readings of the workers, and the share
    of them on time [%]."""
    steps = sum(a["steps"] - b["steps"] for a, b in zip(after, before, strict=True))
    late = sum(a["late_steps"] - b["late_steps"] for a, b in zip(after, before, strict=True))
    return steps, round(100.0 * (1 - late / steps), 3) if steps else None


def _rss_mib(pid: int) -> float:
    """Resident memory of `pid` and all its descendants [MiB]."""
    total_kib = 0
    pids = [pid]
    seen: set[int] = set()
    while pids:
        p = pids.pop()
        if p in seen:
            continue
        seen.add(p)
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total_kib += int(line.split()[1])
            # children of every thread: the workers' fork server is started from one
            for task in Path(f"/proc/{p}/task").iterdir():
                pids += [int(c) for c in (task / "children").read_text().split()]
        except (OSError, ValueError):
            continue
    return total_kib / 1024


def _pct(values: list[float], q: float) -> float:
    """The q-th percentile, linear between closest ranks (as the lateness report's); NaN if none."""
    return float(np.percentile(values, q)) if values else float("nan")


def _unix(iso: str) -> float:
    return datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp()


def bench_fleet(n_robots: int = FLEET_ROBOTS, window_s: float = FLEET_WINDOW_S) -> dict[str, Any]:
    """n robots running a 3-leg, 180 s mission (no obstacles) at --speed 1."""
    from websockets.sync.client import connect

    fleet = row_fleet(n_robots, legs=3)
    with (
        tempfile.TemporaryDirectory() as tmp,
        _serve(Path(tmp) / "b.db", "--speed", "1") as (
            base,
            proc,
        ),
    ):
        http = httpx.Client(base_url=base, timeout=30)
        for i, (pose, _) in enumerate(fleet):
            http.post("/robots", json={"id": f"b{i:03d}", "pose": pose}).raise_for_status()
        for i, (_, waypoints) in enumerate(fleet):
            r = http.post("/missions", json={"robot_id": f"b{i:03d}", "waypoints": waypoints})
            r.raise_for_status()
        time.sleep(2.0)  # let every robot get going before measuring
        lat_ms: list[float] = []
        stop = threading.Event()

        def listen() -> None:
            with connect(base.replace("http", "ws") + "/ws/telemetry") as ws:
                while not stop.is_set():
                    try:
                        raw = ws.recv(timeout=0.5)
                    except TimeoutError:
                        continue
                    now = time.time()
                    for line in str(raw).split("\n"):  # a frame: one message per line
                        msg = json.loads(line)
                        if msg["type"] == "pose" and msg["t_s"] is not None:
                            lat_ms.append((now - _unix(msg["time"])) * 1000)

        before = http.get("/healthz").json()["workers"]
        t = threading.Thread(target=listen, daemon=True)
        t.start()
        time.sleep(window_s)
        stop.set()
        t.join(5)
        after = http.get("/healthz").json()["workers"]
        rss = _rss_mib(proc.pid)
        running = sum(1 for r in http.get("/robots").json() if r["mission_id"] is not None)
        http.close()
    steps, on_time = periods_on_time(before, after)
    return {
        "fleet_robots": n_robots,
        "fleet_robots_running_at_end": running,
        "fleet_window_s": window_s,
        "fleet_control_periods": steps,
        "fleet_on_time_pct": on_time,
        "fleet_telemetry_messages": len(lat_ms),
        "fleet_telemetry_latency_p50_ms": round(_pct(lat_ms, 50), 2),
        "fleet_telemetry_latency_p99_ms": round(_pct(lat_ms, 99), 2),
        "fleet_rss_mib": round(rss, 1),
    }


async def _load(base: str, path: str, bodies: list[dict[str, Any]], rate_hz: float) -> list[float]:
    """Open-loop load: one request every 1/rate s whatever the answers; latencies [ms]."""
    lat: list[float] = []
    async with httpx.AsyncClient(base_url=base, timeout=30) as client:

        async def one(b: dict[str, Any]) -> None:
            t0 = time.perf_counter()
            r = await client.post(path, json=b)
            lat.append((time.perf_counter() - t0) * 1000)
            if r.status_code >= 300:
                raise RuntimeError(f"{path} answered {r.status_code}: {r.text}")

        tasks = []
        start = time.perf_counter()
        for i, b in enumerate(bodies):
            delay = start + i / rate_hz - time.perf_counter()
            if delay > 0:
                await asyncio.sleep(delay)
            tasks.append(asyncio.create_task(one(b)))
        await asyncio.gather(*tasks)
    return lat


def bench_post(rate_hz: float = POST_RATE_HZ, window_s: float = POST_WINDOW_S) -> dict[str, Any]:
    """POST /missions at `rate_hz`, then the bare parsing endpoint at the same rate."""
    fleet = row_fleet(POST_ROBOTS, legs=2)  # out and back: each queue ends where it began
    n = int(rate_hz * window_s)
    with (
        tempfile.TemporaryDirectory() as tmp,
        _serve(Path(tmp) / "p.db", "--speed", "1", command=SERVE_WITH_BASELINE) as (base, _proc),
        httpx.Client(base_url=base, timeout=30) as http,
    ):
        for i, (pose, _) in enumerate(fleet):
            http.post("/robots", json={"id": f"p{i}", "pose": pose}).raise_for_status()
        bodies = [
            {"robot_id": f"p{i % POST_ROBOTS}", "waypoints": fleet[i % POST_ROBOTS][1]}
            for i in range(n)
        ]
        # Warm up both paths (imports, first plans) before measuring.
        asyncio.run(_load(base, "/missions", bodies[:200], rate_hz))
        asyncio.run(_load(base, PARSE_PATH, bodies[:200], rate_hz))
        missions = asyncio.run(_load(base, "/missions", bodies, rate_hz))
        bare = asyncio.run(_load(base, PARSE_PATH, bodies, rate_hz))
    m50, b50 = statistics.median(missions), statistics.median(bare)
    return {
        "post_missions_rate_hz": rate_hz,
        "post_missions_requests": len(missions),
        "post_missions_p50_ms": round(m50, 2),
        "post_missions_p99_ms": round(_pct(missions, 99), 2),
        "post_bare_p50_ms": round(b50, 2),
        "post_bare_p99_ms": round(_pct(bare, 99), 2),
        "post_missions_over_bare_p50": round(m50 / b50, 2),
    }


def bench_service() -> dict[str, Any]:
    from cli.benchmarks.postload import bench_post_loads

    out: dict[str, Any] = {"cores": os.cpu_count()}
    out.update(bench_post())
    out.update(bench_post_loads())  # 100 robots live, 100 to 500 requests/s; a dispatch
    out.update(bench_fleet())
    return out
