"""The reads of a large history through a real `ontime serve`: p50 / p99 of the missions'
pages, of a recent and an old trace, and of GET /history/lateness and the first page of
GET /history/lateness/causes over three windows."""

from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx

from cli.benchmarks.service import stop_server
from service.clock import iso_from_unix

REQUESTS = 200  # per endpoint, for the latency
LATENESS_REQUESTS = 20  # per window of GET /history/lateness (about 1 s each at 30 days)
WINDOWS = ("24h", "7d", "30d")  # of the lateness reads, the names of `latency`'s figures


def latency(
    base: str, requests: int = REQUESTS, requests_of: dict[str, int] | None = None
) -> dict[str, dict[str, float]]:
    """p50 / p99 [ms] of each read, `requests` times each (or as `requests_of` names),
    through the service at `base`."""
    with httpx.Client(base_url=base, timeout=60) as http:
        newest = http.get("/missions", params={"limit": 1}).json()["missions"][0]
        rid = newest["robot_id"]
        page = http.get("/missions", params={"robot_id": rid, "limit": 500}).json()
        oldest = page["missions"][-1]["id"]
        until = newest["ended_at"]
        paths: dict[str, tuple[str, dict[str, Any]]] = {
            "missions_default": ("/missions", {}),
            "missions_robot_completed": ("/missions", {"robot_id": rid, "status": "completed"}),
            "trace_recent": (f"/missions/{newest['id']}/trace", {}),
            "trace_old": (f"/missions/{oldest}/trace", {}),
        }
        for name, hours in (("24h", 24), ("7d", 168), ("30d", 720)):
            since = iso_from_unix(_unix(until) - hours * 3600.0)
            window = {"since": since, "until": until}
            paths[f"lateness_{name}"] = ("/history/lateness", window)
            paths[f"causes_{name}"] = ("/history/lateness/causes", window)
        out = {}
        for name, (path, params) in paths.items():
            http.get(path, params=params).raise_for_status()  # warm
            ms = []
            for _ in range((requests_of or {}).get(name, requests)):
                t = time.perf_counter()
                http.get(path, params=params).raise_for_status()
                ms.append((time.perf_counter() - t) * 1000)
            ms.sort()
            out[name] = {
                "p50_ms": round(statistics.median(ms), 1),
                "p99_ms": round(ms[min(len(ms) - 1, math.ceil(0.99 * len(ms)) - 1)], 1),
            }
        return out


@contextmanager
def serve(db: Path, tree: Path | None = None, up_within_s: float = 900.0) -> Iterator[str]:
    """`ontime serve` on `db` (of the checkout `tree`, this one when None) with its retention
    jobs idle (nothing is old enough for them), its base URL once /healthz answers: on a
    month of history it takes minutes to start (it learns the obstacle model from it)."""
    from cli.benchmarks.service import SERVE, _free_port

    port = _free_port()
    keep = ["--history-days", "45", "--history-full-hours", "12"]
    if tree is None:  # a checkout before --history-detail-days has no such option
        keep += ["--history-detail-days", "45"]
    env = None if tree is None else {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.Popen(
        [sys.executable, "-m", *SERVE, "--port", str(port), "--db", str(db), "--no-dashboard",
         "--log-level", "warning", *keep],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tree, env=env,
    )  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + up_within_s
        while True:
            if proc.poll() is not None:
                raise RuntimeError("ontime serve exited during the benchmark")
            try:
                if httpx.get(base + "/healthz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"ontime serve did not come up within {up_within_s:g} s")
            time.sleep(0.5)
        yield base
    finally:
        stop_server(proc, 60.0)


def _unix(iso: str) -> float:
    return datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp()
