"""How many live robots one machine holds: a ramp of fleets through a real `ontime serve`.

Each step of the ramp starts a fresh `ontime serve --speed 1 --workers 2` on the open map,
places N robots in one of two layouts (two crossing flows, or parallel lanes of robots
driving side by side), sends each a long out-and-back mission, and a few probe robots far
from the fleet whose missions an obstacle makes late (each a forced margin crossing). Once
every robot runs, it measures over a window of wall time:

- control periods on time (the workers' steps and late steps in /healthz);
- telemetry latency (a pose's time to its arrival at a /ws/telemetry client), p50/p99;
- alert latency (a margin crossing's time to its arrival at a /ws/alerts client), p99;
- CPU [% of a core] of the API process and of each worker, RSS of every process;
- traffic decision time p50/p99 (the service's histogram, between its bucket bounds);
- µs of worker CPU per robot-period.

A layout's ramp goes on past 1000 robots while 99 % of the periods are on time.
"""

from __future__ import annotations

import math
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import msgspec

from cli.benchmarks.service import _pct, _rss_mib, _serve, _unix, periods_on_time
from cli.benchmarks.traffic import crossing_fleet
from cli.benchmarks.viewers import _api_rss_mib as _rss_own_mib
from cli.benchmarks.viewers import _cpu_s

RAMP = (100, 300, 1000)
FURTHER = (2000,)  # tried while the step before held (and the layout fits the map)
BOUND_M = 148.0  # [m] every start and goal within this of the open map's centre
HOLDS_PCT = 99.0  # [%] of control periods on time for a step to hold
WARMUP_S = 5.0  # [s] wall, after every robot runs
WINDOW_S = 20.0  # [s] wall
PROBES = 4
LEG_S = 30.0  # [s] planned per leg of the lanes' missions

Fleet = list[tuple[str, dict[str, float], list[dict[str, Any]]]]


def lanes_fleet(n: int) -> Fleet:
    """`n` robots in parallel lanes 1.4 m apart (side by side, a chassis is 0.55 m wide),
    in blocks 25 m long across the open map, each driving 20 m east and back (up to 2,145
    robots)."""
    out: Fleet = []
    for i in range(n):
        block, lane = divmod(i, 195)
        x, y = -140.0 + 25.0 * block, -136.0 + 1.4 * lane
        ends = [(x + 20.0, y), (x, y)]
        wps = [{"x": ex, "y": ey, "theta": 0.0, "duration_s": LEG_S} for ex, ey in ends]
        out.append((f"l{i:04d}", {"x": x, "y": y, "theta": 0.0}, wps))
    return out


def probes() -> Fleet:
    """Robots far from both layouts, each on a 20 m leg planned at 1 m/s that an obstacle
    stepping in 2 s after the start holds for 20 s: its margin goes negative."""
    out: Fleet = []
    for k in range(PROBES):
        x, y = -140.0 + 30.0 * k, 140.0
        wps = [{"x": x + 20.0, "y": y, "theta": 0.0, "duration_s": 20.0}]
        out.append((f"probe{k}", {"x": x, "y": y, "theta": 0.0}, wps))
    return out


PROBE_OBSTACLE = {"at_s": 2.0, "ahead_m": 1.5, "width_m": 8.0, "depth_m": 1.0, "lifetime_s": 20.0}

LAYOUTS: dict[str, Callable[[int], Fleet]] = {"crossing": crossing_fleet, "lanes": lanes_fleet}


def _histogram(metrics: str, name: str) -> list[tuple[float, float]]:
    """The cumulative buckets (upper bound, count) of a histogram in a /metrics text."""
    out = []
    for line in metrics.splitlines():
        if line.startswith(name + "_bucket{"):
            le = line.split('le="', 1)[1].split('"', 1)[0]
            out.append((math.inf if le == "+Inf" else float(le), float(line.rsplit(" ", 1)[1])))
    return out


def hist_quantile(before: list[tuple[float, float]], after: list[tuple[float, float]],
                  q: float) -> float | None:  # fmt: skip
    """The q-quantile of what a histogram counted between two readings, linear within its
    bucket (the upper bound for the last, open one); None if it counted nothing."""
    counts = [(le, a - b) for (le, a), (_, b) in zip(after, before, strict=True)]
    total = counts[-1][1] if counts else 0.0
    if total <= 0:
        return None
    rank, lo, below = q * total, 0.0, 0.0
    for le, n in counts:
        if n >= rank:
            if math.isinf(le):
                return lo
            return lo + (le - lo) * (rank - below) / max(n - below, 1e-12)
        lo, below = le, n
    return lo


def fits(fleet: Fleet) -> bool:
    """Whether every start and goal of the fleet is on the open map."""
    points = [(p["x"], p["y"]) for _, p, _ in fleet]
    points += [(w["x"], w["y"]) for _, _, wps in fleet for w in wps]
    return all(abs(x) <= BOUND_M and abs(y) <= BOUND_M for x, y in points)


def _spawned(api_pid: int) -> int | None:
    """The traffic decider: the API process's child started by multiprocessing's spawn
    (the workers and the forecast pool come from the fork server)."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmd = (stat.parent / "cmdline").read_bytes()
        except (OSError, ValueError):
            continue
        if ppid == api_pid and b"spawn_main" in cmd:
            return int(stat.parent.name)
    return None


def run_step(
    layout: str, n: int, window_s: float = WINDOW_S, workers_on: str = "processes"
) -> dict[str, Any]:
    """One step of the ramp: `n` robots of `layout` on workers of `workers_on` (`ray`: a
    local Ray instance, which the caller confines to loopback, e.g. `unshare -rn`)."""
    fleet = LAYOUTS[layout](n)
    probe = probes()
    serve_args = ("--speed", "1", "--workers", "2", "--map", "open", "--workers-on", workers_on)
    with (
        tempfile.TemporaryDirectory() as tmp,
        _serve(Path(tmp) / "s.db", *serve_args) as (base, proc),
        httpx.Client(base_url=base, timeout=120) as http,
    ):
        t0 = time.perf_counter()
        _post_all(base, "/robots", [{"id": r, "pose": p} for r, p, _ in fleet + probe])
        _post_all(base, "/missions", [{"robot_id": r, "waypoints": w} for r, _, w in fleet])
        setup_s = time.perf_counter() - t0
        time.sleep(WARMUP_S)
        watch = _Watch(base)
        watch.start()
        time.sleep(1.0)  # the clients are connected before the window opens
        health0 = http.get("/healthz").json()
        metrics0 = http.get("/metrics").text
        pids = {"api": proc.pid} | {f"worker{w['index']}": w["pid"] for w in health0["workers"]}
        decider = _spawned(proc.pid)
        if decider is not None:
            pids["decider"] = decider
        cpu0 = {k: _cpu_s(p) for k, p in pids.items()}
        w0 = time.perf_counter()
        for rid, _, wps in probe:
            body = {"robot_id": rid, "waypoints": wps, "disturbances": [PROBE_OBSTACLE]}
            http.post("/missions", json=body).raise_for_status()
        time.sleep(window_s)
        wall = time.perf_counter() - w0
        cpu1 = {k: _cpu_s(p) for k, p in pids.items()}
        health1 = http.get("/healthz").json()
        metrics1 = http.get("/metrics").text
        rss = {k: round(_rss_own_mib(p), 1) for k, p in pids.items()}
        rss_all = round(_rss_mib(proc.pid), 1)
        watch.stop()
    steps, on_time = periods_on_time(health0["workers"], health1["workers"])
    worker_cpu = sum(cpu1[k] - cpu0[k] for k in pids if k.startswith("worker"))
    name = "ontime_traffic_decision_seconds"
    h0, h1 = _histogram(metrics0, name), _histogram(metrics1, name)
    p50, p99 = hist_quantile(h0, h1, 0.5), hist_quantile(h0, h1, 0.99)
    return {
        "layout": layout,
        "robots": n,
        "workers_on": workers_on,
        "setup_s": round(setup_s, 1),
        "window_s": round(wall, 1),
        "control_periods": steps,
        "on_time_pct": on_time,
        "periods_due_stepped_pct": round(100.0 * steps / ((n + PROBES) * 100.0 * wall), 1),
        "telemetry_p50_ms": round(_pct(watch.telemetry_ms, 50), 1),
        "telemetry_p99_ms": round(_pct(watch.telemetry_ms, 99), 1),
        "telemetry_messages": len(watch.telemetry_ms),
        "alerts": len(watch.alert_ms),
        "alert_p99_ms": round(_pct(watch.alert_ms, 99), 1),
        "cpu_pct": {k: round(100.0 * (cpu1[k] - cpu0[k]) / wall, 1) for k in pids},
        # the share of the window each worker spent writing to its pipe (the API not
        # reading its records fast enough holds the worker there)
        "send_blocked_pct": {
            f"worker{w1['index']}": round(
                100.0 * (w1["send_blocked_s"] - w0["send_blocked_s"]) / wall, 1
            )
            for w0, w1 in zip(health0["workers"], health1["workers"], strict=True)
        },
        "rss_mib": rss,
        "rss_all_mib": rss_all,
        "decision_p50_ms": None if p50 is None else round(1000 * p50, 1),
        "decision_p99_ms": None if p99 is None else round(1000 * p99, 1),
        "us_per_robot_period": round(1e6 * worker_cpu / steps, 1) if steps else None,
    }


def _post_all(base: str, path: str, bodies: list[dict[str, Any]], clients: int = 8) -> None:
    def post(chunk: list[dict[str, Any]]) -> None:
        with httpx.Client(base_url=base, timeout=300) as http:
            for b in chunk:
                http.post(path, json=b).raise_for_status()

    with ThreadPoolExecutor(clients) as pool:
        list(pool.map(post, [bodies[k::clients] for k in range(clients)]))


class _Watch:
    """Two WebSocket clients: the poses' latencies [ms] and the margin alerts' [ms]."""

    def __init__(self, base: str) -> None:
        self.ws = base.replace("http", "ws")
        self.telemetry_ms: list[float] = []
        self.alert_ms: list[float] = []
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._listen, args=(p, k), daemon=True)
            for p, k in (("/ws/telemetry", "pose"), ("/ws/alerts", "margin_negative"))
        ]

    def start(self) -> None:
        for t in self._threads:
            t.start()

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(5)

    def _listen(self, path: str, kind: str) -> None:
        from websockets.sync.client import connect

        out = self.telemetry_ms if kind == "pose" else self.alert_ms
        decode = msgspec.json.Decoder().decode
        with connect(self.ws + path, max_size=None) as ws:
            while not self._stop.is_set():
                try:
                    raw = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                now = time.time()
                for line in (raw if isinstance(raw, str) else raw.decode()).split("\n"):
                    msg = decode(line)
                    if msg.get("type") == kind and msg.get("time"):
                        out.append((now - _unix(msg["time"])) * 1000)


def bench_scale() -> dict[str, Any]:
    out: dict[str, Any] = {}
    for layout in LAYOUTS:
        steps: list[dict[str, Any]] = []
        for n in (*RAMP, *FURTHER):
            if n in FURTHER and (not steps or (steps[-1]["on_time_pct"] or 0) < HOLDS_PCT):
                break
            if not fits(LAYOUTS[layout](n)):
                steps.append({"layout": layout, "robots": n, "skipped": "does not fit the map"})
                break
            print(f"scale: {layout} {n} robots ...", flush=True)
            steps.append(run_step(layout, n))
            print(f"  {steps[-1]}", flush=True)
        held = [s["robots"] for s in steps if (s.get("on_time_pct") or 0) >= HOLDS_PCT]
        out[layout] = {"steps": steps, "largest_holding": max(held) if held else None}
    return out
