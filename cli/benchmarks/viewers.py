"""Benchmark of many viewers: 200 /ws/telemetry clients on 100 running robots, then 10 000 queued.

A real `ontime serve` process on free 127.0.0.1 ports with its own database file; the
clients run here, in one asyncio loop, and count what they receive without decoding it.
Everything is bounded: a fixed number of clients, fixed windows, then the server stops.
"""

from __future__ import annotations

import asyncio
import os
import re
import statistics
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from cli.benchmarks.service import _serve

VIEWER_ROBOTS = 100
VIEWER_CLIENTS = 200
VIEWER_WINDOW_S = 20.0  # [s] wall, with and without the clients
QUEUED_MISSIONS = 10_000
HANDSHAKE_TIMEOUT_S = 30.0  # [s] a client without its snapshot by then counts as timed out
SAMPLED_CLIENTS = 4  # clients whose poses are told apart, to count the poses published
TELEMETRY_HZ = 10.0

_POSE = re.compile(
    rb'"type":"pose","robot_id":"([^"]*)","mission_id":[^,]*,"t_s":[^,]*,"time":"([^"]*)"'
)


def _api_rss_mib(pid: int) -> float:
    """Resident memory of the API process alone, without its workers [MiB]."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _cpu_s(pid: int) -> float:
    """CPU time (user + system) the process has used so far [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class RssSampler:
    """The API process's resident memory, sampled every 0.2 s in a thread."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.peak_mib = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(0.2):
            self.peak_mib = max(self.peak_mib, _api_rss_mib(self.pid))

    def __enter__(self) -> RssSampler:
        self.peak_mib = _api_rss_mib(self.pid)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2)


@dataclass
class Viewer:
    """One client's counts: poses received in the window, and when its snapshot came."""

    sampled: bool
    poses: int = 0
    seen: set[tuple[bytes, bytes]] = field(default_factory=set)
    snapshot_s: float | None = None  # [s] from connecting to the snapshot
    snapshot_bytes: int = 0
    failed: str | None = None


def _lanes(n: int) -> list[float]:
    return [-140.0 + 280.0 * i / max(1, n - 1) for i in range(n)]  # [m] y of each robot


def _mission(robot_id: str, y: float) -> dict[str, Any]:
    return {
        "robot_id": robot_id,
        "waypoints": [
            {"x": 100, "y": y, "theta": 0, "duration_s": 120},
            {"x": 0, "y": y, "theta": 0, "duration_s": 120},
        ],
    }


def _on_time(before: list[dict[str, Any]], after: list[dict[str, Any]]) -> float | None:
    steps = sum(a["steps"] - b["steps"] for a, b in zip(after, before, strict=True))
    late = sum(a["late_steps"] - b["late_steps"] for a, b in zip(after, before, strict=True))
    return round(100.0 * (1 - late / steps), 3) if steps else None


def _send_blocked_pct(
    before: list[dict[str, Any]], after: list[dict[str, Any]], wall_s: float
) -> float:
    """The share of wall time the workers spent blocked writing to the API [%], mean of all."""
    blocked = sum(
        a.get("send_blocked_s", 0.0) - b.get("send_blocked_s", 0.0)
        for a, b in zip(after, before, strict=True)
    )
    return round(100.0 * blocked / (wall_s * len(after)), 1) if after else 0.0


async def _viewers(
    ws_url: str, viewers: list[Viewer], counting: asyncio.Event, done: asyncio.Event
) -> None:
    """One client per viewer; each counts the poses of its frames while `counting` is set."""
    from websockets.asyncio.client import connect

    async def one(v: Viewer) -> None:
        t0 = time.monotonic()
        try:
            async with asyncio.timeout(HANDSHAKE_TIMEOUT_S):
                ws = await connect(ws_url, max_size=None, open_timeout=HANDSHAKE_TIMEOUT_S)
                first = await ws.recv(decode=False)
            v.snapshot_s = time.monotonic() - t0
            v.snapshot_bytes = len(first)
        except Exception as exc:  # a client that never got in (timeout, refused)
            v.failed = type(exc).__name__
            return
        try:
            while not done.is_set():
                try:
                    async with asyncio.timeout(0.5):
                        frame = await ws.recv(decode=False)
                except TimeoutError:
                    continue
                if not counting.is_set():
                    continue
                assert isinstance(frame, bytes)
                if v.sampled:
                    found = _POSE.findall(frame)
                    v.seen.update(found)
                    v.poses += len(found)
                else:
                    v.poses += frame.count(b'"type":"pose"')
        except Exception as exc:  # the server dropped it
            v.failed = type(exc).__name__
        finally:
            await ws.close()

    await asyncio.gather(*(one(v) for v in viewers))


def _run_viewers(
    ws_url: str, n: int, window_s: float, during: Any = None, at_window: Any = None
) -> tuple[list[Viewer], float]:
    """Connect n clients, count for `window_s` once all are in, then close them all.

    Returns the viewers and the time all handshakes took [s]; `during()` runs in a thread
    while the clients count (to ask the REST API something meanwhile), `at_window()` in a
    thread as the window opens, before the clients count."""

    viewers = [Viewer(sampled=i < SAMPLED_CLIENTS) for i in range(n)]

    async def main() -> tuple[list[Viewer], float]:
        counting, done = asyncio.Event(), asyncio.Event()
        task = asyncio.create_task(_viewers(ws_url, viewers, counting, done))
        # all handshakes done (or timed out) before the window opens
        while not all(v.snapshot_s is not None or v.failed for v in viewers):
            await asyncio.sleep(0.1)
        handshakes_s = max((v.snapshot_s or 0.0) for v in viewers)
        if at_window is not None:
            await asyncio.to_thread(at_window)
        counting.set()
        extra = asyncio.to_thread(during) if during is not None else asyncio.sleep(0)
        await asyncio.gather(asyncio.sleep(window_s), extra)
        counting.clear()
        done.set()
        await task
        return viewers, handshakes_s

    return asyncio.run(main())


def _shares(viewers: list[Viewer], due: int) -> dict[str, Any]:
    got = [v.poses / due for v in viewers if v.failed is None] if due else []
    return {
        "clients_in": sum(1 for v in viewers if v.snapshot_s is not None),
        "clients_dropped_or_failed": sum(1 for v in viewers if v.failed is not None),
        "pose_share_min_pct": round(100 * min(got), 1) if got else None,
        "pose_share_median_pct": round(100 * statistics.median(got), 1) if got else None,
        "clients_failed_by": dict(Counter(v.failed for v in viewers if v.failed is not None)),
    }


def bench_viewers(
    n_robots: int = VIEWER_ROBOTS,
    n_clients: int = VIEWER_CLIENTS,
    window_s: float = VIEWER_WINDOW_S,
    n_queued: int | None = None,
) -> dict[str, Any]:
    """The viewers figures; `n_queued` 0 (or ONTIME_BENCH_VIEWERS_QUEUED=0) skips the long
    queue, the slow part, to iterate on the 100-robot figures alone."""
    if n_queued is None:
        n_queued = int(os.environ.get("ONTIME_BENCH_VIEWERS_QUEUED", QUEUED_MISSIONS))
    out: dict[str, Any] = {"robots": n_robots, "clients": n_clients, "window_s": window_s}
    with (
        tempfile.TemporaryDirectory() as tmp,
        _serve(
            Path(tmp) / "v.db", "--speed", "1", "--map", "open", "--telemetry-hz", str(TELEMETRY_HZ)
        ) as (base, proc),
        httpx.Client(base_url=base, timeout=60) as http,
    ):
        ws_url = base.replace("http", "ws", 1) + "/ws/telemetry"
        ids = [f"v{i:03d}" for i in range(n_robots)]
        for rid, y in zip(ids, _lanes(n_robots), strict=True):
            http.post("/robots", json={"id": rid, "pose": {"x": 0, "y": y}}).raise_for_status()
        for rid, y in zip(ids, _lanes(n_robots), strict=True):
            http.post("/missions", json=_mission(rid, y)).raise_for_status()
        time.sleep(3.0)  # every robot under way
        out["rss_api_start_mib"] = round(_api_rss_mib(proc.pid), 1)

        # 1. no clients
        before, t0 = http.get("/healthz").json()["workers"], time.monotonic()
        time.sleep(window_s)
        after = http.get("/healthz").json()["workers"]
        out["on_time_pct_without_clients"] = _on_time(before, after)
        out["worker_send_blocked_pct_without_clients"] = _send_blocked_pct(
            before, after, time.monotonic() - t0
        )

        # 2. n clients
        with RssSampler(proc.pid) as rss:
            before = http.get("/healthz").json()["workers"]
            # the handshakes and the window are told apart: the window starts here
            window: dict[str, Any] = {}

            def window_opens() -> None:
                window["workers"] = http.get("/healthz").json()["workers"]
                window["api_cpu_s"], window["own_cpu_s"] = _cpu_s(proc.pid), time.process_time()
                window["t_s"] = time.monotonic()

            viewers, handshakes_s = _run_viewers(
                ws_url, n_clients, window_s, at_window=window_opens
            )
            after = http.get("/healthz").json()["workers"]
            wall_s = time.monotonic() - window["t_s"]
            api_cpu_s = _cpu_s(proc.pid) - window["api_cpu_s"]
            out["api_cpu_pct_with_clients"] = round(100 * api_cpu_s / wall_s, 1)
            own_cpu_s = time.process_time() - window["own_cpu_s"]
            out["clients_cpu_pct"] = round(100 * own_cpu_s / wall_s, 1)
        out["on_time_pct_during_handshakes"] = _on_time(before, window["workers"])
        out["on_time_pct_with_clients"] = _on_time(window["workers"], after)
        out["worker_send_blocked_pct_with_clients"] = _send_blocked_pct(
            window["workers"], after, wall_s
        )
        running = sum(1 for r in http.get("/robots").json() if r["mission_id"] is not None)
        union: set[tuple[bytes, bytes]] = set()
        for v in viewers:
            union |= v.seen
        out["handshakes_s"] = round(handshakes_s, 2)
        out["poses_due_per_client"] = len(union)
        out["poses_nominal_per_client"] = int(running * TELEMETRY_HZ * window_s)
        out.update(_shares(viewers, len(union)))
        out["rss_api_peak_mib"] = round(rss.peak_mib, 1)
        time.sleep(5.0)
        out["rss_api_after_mib"] = round(_api_rss_mib(proc.pid), 1)

        if n_queued <= 0:
            return out
        # 3. a long queue: n_queued missions behind the running ones, then n clients at once
        per_robot = n_queued // n_robots

        async def post_all() -> None:
            async with httpx.AsyncClient(base_url=base, timeout=60) as client:
                sem = asyncio.Semaphore(8)

                async def post(rid: str, y: float) -> None:
                    async with sem:
                        (await client.post("/missions", json=_mission(rid, y))).raise_for_status()

                await asyncio.gather(
                    *(
                        post(rid, y)
                        for _ in range(per_robot)
                        for rid, y in zip(ids, _lanes(n_robots), strict=True)
                    )
                )

        print(f"  viewers: {out}", file=sys.stderr, flush=True)
        t0 = time.monotonic()
        try:
            asyncio.run(post_all())
        except httpx.HTTPError as exc:
            exit_code = proc.poll()
            raise RuntimeError(
                f"POST /missions failed while queueing ({exc!r}); server exit code {exit_code}"
            ) from exc
        out["queued_post_s"] = round(time.monotonic() - t0, 1)
        robots_ms: list[float] = []

        def ask_robots() -> None:
            for _ in range(10):
                t = time.perf_counter()
                http.get("/robots").raise_for_status()
                robots_ms.append((time.perf_counter() - t) * 1000)
                time.sleep(0.2)

        with RssSampler(proc.pid) as rss:
            viewers, handshakes_s = _run_viewers(ws_url, n_clients, 5.0, during=ask_robots)
        sizes = [v.snapshot_bytes for v in viewers if v.snapshot_s is not None]
        out["queued_missions"] = per_robot * n_robots
        out["queued_clients_in"] = sum(1 for v in viewers if v.snapshot_s is not None)
        out["queued_handshakes_timed_out"] = sum(1 for v in viewers if v.snapshot_s is None)
        out["queued_handshakes_s"] = round(handshakes_s, 2)
        out["queued_snapshot_kib"] = round(max(sizes) / 1024, 1) if sizes else None
        out["queued_get_robots_max_ms"] = round(max(robots_ms), 1) if robots_ms else None
        out["queued_rss_api_peak_mib"] = round(rss.peak_mib, 1)
    return out
