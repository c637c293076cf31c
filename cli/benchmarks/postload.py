"""POST /missions open loop with 100 robots live, and /healthz during dispatches over 200.

Each figure runs a fresh `ontime serve` (on the open map, --speed 1) on a free port; the
client shares the machine with it. `compare(before)` runs every figure on this build and
on the checkout `before`, one after the other for each figure, in the same run.
"""

from __future__ import annotations

import asyncio
import functools
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from cli.benchmarks.service import _pct, _serve

LOAD_RATES_HZ = (100.0, 200.0, 500.0)
LOAD_ROBOTS = 100
LOAD_WINDOW_S = 10.0  # [s] wall of requests sent at each rate
ANSWER_WITHIN_S = 60.0  # [s] wall: a request not answered by then counts as unanswered
DISPATCH_ROBOTS = 200
DISPATCHES = 5
HEALTH_PERIOD_S = 0.02  # [s] wall between two /healthz probes


def grid_fleet(n: int) -> list[tuple[str, dict[str, float], list[dict[str, float]]]]:
    """`n` robots on the open map, 12 m apart in rows of 10 (of 20 past 100 robots), each
    driving 10 m east and back in its own cell (30 s a leg): no two routes meet, every
    queue ends where it began."""
    cols, x0 = (10, -60.0) if n <= 100 else (20, -110.0)
    out = []
    for i in range(n):
        x, y = x0 + 12.0 * (i % cols), x0 + 12.0 * (i // cols)
        legs = [(x + 10.0, y), (x, y)]
        waypoints = [{"x": ex, "y": ey, "theta": 0.0, "duration_s": 30.0} for ex, ey in legs]
        out.append((f"g{i:03d}", {"x": x, "y": y, "theta": 0.0}, waypoints))
    return out


@dataclass
class Load:
    """What an open-loop load got back."""

    sent: int = 0
    latencies_ms: list[float] = field(default_factory=list)  # of the answered, from send
    unanswered: int = 0  # no answer within ANSWER_WITHIN_S
    refused: int = 0  # answered, but not with 201
    last_answer_s: float = 0.0  # [s] wall after the first send

    def figures(self, prefix: str) -> dict[str, Any]:
        n = len(self.latencies_ms)
        return {
            f"{prefix}_sent": self.sent,
            f"{prefix}_answered": n,
            f"{prefix}_unanswered": self.unanswered,
            f"{prefix}_refused": self.refused,
            f"{prefix}_answered_per_s": round(n / self.last_answer_s, 1) if n else 0.0,
            f"{prefix}_p50_ms": round(_pct(self.latencies_ms, 50), 2),
            f"{prefix}_p99_ms": round(_pct(self.latencies_ms, 99), 2),
        }


async def open_loop(base: str, bodies: list[dict[str, Any]], rate_hz: float) -> Load:
    """POST /missions, one body every 1/rate s whatever the answers; each latency counted
    from the instant its request was due (a client queue counts against the service)."""
    out = Load(sent=len(bodies))
    limits = httpx.Limits(max_connections=1000, max_keepalive_connections=200)
    timeout = httpx.Timeout(ANSWER_WITHIN_S)
    async with httpx.AsyncClient(base_url=base, timeout=timeout, limits=limits) as client:
        start = time.perf_counter()

        async def one(b: dict[str, Any], due: float) -> None:
            try:
                r = await client.post("/missions", json=b)
            except httpx.HTTPError:
                out.unanswered += 1
                return
            now = time.perf_counter()
            if now - due > ANSWER_WITHIN_S:
                out.unanswered += 1
            elif r.status_code != 201:
                out.refused += 1
            else:
                out.latencies_ms.append((now - due) * 1000)
                out.last_answer_s = max(out.last_answer_s, now - start)

        tasks = []
        for i, b in enumerate(bodies):
            due = start + i / rate_hz
            delay = due - time.perf_counter()
            if delay > 0:
                await asyncio.sleep(delay)
            tasks.append(asyncio.create_task(one(b, due)))
        await asyncio.gather(*tasks)
    return out


def _setup(http: httpx.Client, n: int) -> list[tuple[str, dict[str, float], list[Any]]]:
    """`n` robots of `grid_fleet`, each on its first mission."""
    fleet = grid_fleet(n)
    for rid, pose, _ in fleet:
        http.post("/robots", json={"id": rid, "pose": pose}).raise_for_status()
    for rid, _, waypoints in fleet:
        http.post("/missions", json={"robot_id": rid, "waypoints": waypoints}).raise_for_status()
    return fleet


def bench_post_load(
    rate_hz: float,
    n_robots: int = LOAD_ROBOTS,
    window_s: float = LOAD_WINDOW_S,
    tree: Path | None = None,
) -> dict[str, Any]:
    """POST /missions open loop at `rate_hz` for `window_s`, round robin over `n_robots`
    robots each running a mission; a fresh server (`tree`: another build's)."""
    with (
        tempfile.TemporaryDirectory() as tmp,
        _serve(Path(tmp) / "l.db", "--speed", "1", "--map", "open", tree=tree) as (base, _),
        httpx.Client(base_url=base, timeout=ANSWER_WITHIN_S) as http,
    ):
        fleet = _setup(http, n_robots)
        time.sleep(1.0)  # every robot under way
        n = int(rate_hz * window_s)
        bodies = [
            {"robot_id": fleet[i % n_robots][0], "waypoints": fleet[i % n_robots][2]}
            for i in range(n)
        ]
        load = asyncio.run(open_loop(base, bodies, rate_hz))
    key = f"post_{int(rate_hz)}hz"
    return {f"{key}_robots": n_robots, **load.figures(key)}


def bench_dispatch_health(
    n_robots: int = DISPATCH_ROBOTS, dispatches: int = DISPATCHES, tree: Path | None = None
) -> dict[str, Any]:
    """`dispatches` missions posted without a robot, one after the other, over `n_robots`
    robots each running a mission; /healthz probed every HEALTH_PERIOD_S meanwhile."""
    with (
        tempfile.TemporaryDirectory() as tmp,
        _serve(Path(tmp) / "d.db", "--speed", "1", "--map", "open", tree=tree) as (base, _),
        httpx.Client(base_url=base, timeout=ANSWER_WITHIN_S) as http,
    ):
        _setup(http, n_robots)
        time.sleep(1.0)
        health_ms: list[float] = []
        stop = threading.Event()

        def probe() -> None:
            with httpx.Client(base_url=base, timeout=ANSWER_WITHIN_S) as c:
                while not stop.is_set():
                    t0 = time.perf_counter()
                    c.get("/healthz").raise_for_status()
                    health_ms.append((time.perf_counter() - t0) * 1000)
                    time.sleep(HEALTH_PERIOD_S)

        prober = threading.Thread(target=probe, daemon=True)
        prober.start()
        time.sleep(0.5)
        took_ms = []
        for k in range(dispatches):
            # each to another place: no dispatch reuses the forecasts of the one before
            to = {"x": 1.0 + 2.0 * k, "y": 1.0, "theta": 0.0, "duration_s": 200.0}
            body = {"waypoints": [to]}
            t0 = time.perf_counter()
            http.post("/missions", json=body).raise_for_status()
            took_ms.append((time.perf_counter() - t0) * 1000)
        stop.set()
        prober.join(ANSWER_WITHIN_S)
    return {
        "dispatch_robots": n_robots,
        "dispatches": dispatches,
        "dispatch_p50_ms": round(_pct(took_ms, 50), 1),
        "dispatch_max_ms": round(max(took_ms), 1),
        "dispatch_healthz_probes": len(health_ms),
        "dispatch_healthz_p50_ms": round(_pct(health_ms, 50), 2),
        "dispatch_healthz_p99_ms": round(_pct(health_ms, 99), 2),
        "dispatch_healthz_max_ms": round(max(health_ms), 2),
    }


def bench_post_loads(tree: Path | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for rate in LOAD_RATES_HZ:
        out.update(bench_post_load(rate, tree=tree))
    out.update(bench_dispatch_health(tree=tree))
    return out


def compare(before: Path) -> dict[str, dict[str, Any]]:
    """Every figure of `bench_post_loads` on this build and on the checkout `before`, the
    two runs of each figure one right after the other (each printed to stderr as done)."""
    out: dict[str, dict[str, Any]] = {"after": {}, "before": {}}
    runs: list[tuple[str, Callable[[Path | None], dict[str, Any]]]] = [
        *((f"post {rate:g}/s", functools.partial(_post_at, rate)) for rate in LOAD_RATES_HZ),
        ("dispatch", lambda tree: bench_dispatch_health(tree=tree)),
    ]
    for name, run in runs:
        for build, tree in (("after", None), ("before", before)):
            figures = run(tree)
            print(f"{name}, {build}: {figures}", file=sys.stderr, flush=True)
            out[build].update(figures)
    return out


def _post_at(rate_hz: float, tree: Path | None) -> dict[str, Any]:
    return bench_post_load(rate_hz, tree=tree)
