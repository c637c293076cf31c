"""VDA 5050 vehicles served: N virtual vehicles of vda-5050-lib at the library's default
rates (a visualization every 1 s, a state at least every 30 s), each driving an order, and
the latency from a vehicle's message to its pose on /ws/telemetry, and the API's CPU.

Needs what `make test` installs for the VDA 5050 tests: Debian's mosquitto and the npm
packages of tests/vda5050 (`npm ci --prefix tests/vda5050`)."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion
from websockets.sync.client import connect

from cli.benchmarks.service import _free_port, _pct, _serve, stop_server

REPO = Path(__file__).resolve().parents[2]
PEER = REPO / "tests" / "vda5050"
MOSQUITTO = Path("/usr/sbin/mosquitto")
VEHICLES = 50
WINDOW_S = 60.0  # [s] wall, measured while every vehicle drives
ROUTE_M = 130.0  # [m] each drives north this far: 72 s at 1.8 m/s, past the window
MANUFACTURER = "acme"  # the virtual vehicles'


def launcher_config(
    broker_url: str, vehicles: list[dict[str, Any]], **options: Any
) -> dict[str, Any]:
    """The file of tests/vda5050/agents.js: `vehicles` (dicts of serialNumber, x, y, theta,
    mapId) on the broker at `broker_url`, with the factsheet chosen for them (1.8 m/s,
    0.5 m/s² both ways) and a state every 1 s, a visualization every 0.2 s; `options`
    (the launcher's keys) override."""
    return {
        "brokerUrl": broker_url,
        "interfaceName": "uagv",
        "manufacturer": MANUFACTURER,
        "vehicles": vehicles,
        "speedMps": 1.8,
        "accelerationMax": 0.5,
        "decelerationMax": 0.5,
        "stateIntervalMs": 1000,
        "visualizationIntervalMs": 200,
        **options,
    }


def vehicle_robot(serial: str, x: float, y: float) -> dict[str, Any]:
    """The body of `POST /robots` for the launcher's vehicle `serial` standing at (x, y)."""
    return {
        "id": serial,
        "pose": {"x": x, "y": y},
        "source": "vda5050",
        "vehicle": {"manufacturer": MANUFACTURER, "serial_number": serial},
    }


def _cpu_s(pid: int) -> float:
    """[s] user and system CPU time of `pid` so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks


def _wait_port(port: int) -> None:
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError("mosquitto did not come up")


def bench_vda5050(n: int = VEHICLES, window_s: float = WINDOW_S) -> dict[str, Any]:
    node = shutil.which("node")
    if not MOSQUITTO.exists() or node is None or not (PEER / "node_modules").is_dir():
        raise RuntimeError(
            "the VDA 5050 bench needs mosquitto, node and tests/vda5050/node_modules: run "
            "`make vda5050`"
        )
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        port = _free_port()
        (folder / "mosquitto.conf").write_text(
            f"listener {port} 127.0.0.1\nallow_anonymous true\nmax_queued_messages 100000\n"
        )
        broker = subprocess.Popen(
            [str(MOSQUITTO), "-c", str(folder / "mosquitto.conf")],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            _wait_port(port)
            return _run(folder, port, node, n, window_s)
        finally:
            stop_server(broker, 10.0)


def _run(folder: Path, port: int, node: str, n: int, window_s: float) -> dict[str, Any]:
    serials = [f"agv-{i}" for i in range(n)]
    config = launcher_config(
        f"mqtt://127.0.0.1:{port}",
        [
            {"serialNumber": s, "x": 3.0 * i, "y": 0, "theta": 0, "mapId": "open"}
            for i, s in enumerate(serials)
        ],
        stateIntervalMs=30000,  # vda-5050-lib's defaults
        visualizationIntervalMs=1000,
    )
    (folder / "vehicles.json").write_text(json.dumps(config))
    agents = subprocess.Popen(
        [node, str(PEER / "agents.js"), str(folder / "vehicles.json")],
        cwd=PEER,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    said: dict[tuple[str, float, float], float] = {}  # (serial, x, y) -> first unix time
    lock = threading.Lock()

    def on_message(_c: object, _u: object, msg: mqtt.MQTTMessage) -> None:
        body = json.loads(msg.payload)
        pos = body.get("agvPosition")
        if pos is None:
            return
        key = (body["serialNumber"], float(pos["x"]), float(pos["y"]))
        at = datetime.fromisoformat(body["timestamp"].replace("Z", "+00:00")).timestamp()
        with lock:
            said[key] = min(at, said.get(key, at))

    sub = mqtt.Client(CallbackAPIVersion.VERSION2)
    sub.on_message = on_message
    try:
        assert agents.stdout is not None
        for _ in serials:
            if not agents.stdout.readline().startswith("ready"):
                raise RuntimeError("the virtual vehicles did not start")
        sub.connect("127.0.0.1", port)
        sub.subscribe([("uagv/+/+/+/visualization", 0), ("uagv/+/+/+/state", 0)])
        sub.loop_start()
        with _serve(
            folder / "ontime.db",
            "--map", "open", "--workers", "1", "--forecast-workers", "0",
            "--mqtt-url", f"mqtt://127.0.0.1:{port}",
        ) as (base, proc):  # fmt: skip
            return _measure(base, proc.pid, serials, said, lock, window_s)
    finally:
        sub.loop_stop()
        stop_server(agents, 10.0)  # type: ignore[arg-type]
        if agents.stdout is not None:
            agents.stdout.close()


def _measure(
    base: str,
    pid: int,
    serials: list[str],
    said: dict[tuple[str, float, float], float],
    lock: threading.Lock,
    window_s: float,
) -> dict[str, Any]:
    http = httpx.Client(base_url=base, timeout=30)
    for i, s in enumerate(serials):
        http.post("/robots", json=vehicle_robot(s, 3.0 * i, 0.0)).raise_for_status()
    deadline = time.monotonic() + 60
    while any(r["vehicle"]["limits_source"] != "factsheet" for r in http.get("/robots").json()):
        if time.monotonic() > deadline:
            raise RuntimeError("the vehicles' factsheets did not come")
        time.sleep(0.2)
    for i, s in enumerate(serials):
        wp = {"x": 3.0 * i, "y": ROUTE_M, "theta": 0, "duration_s": 200}
        r = http.post("/missions", json={"robot_id": s, "waypoints": [wp]})
        if r.status_code != 201:
            raise RuntimeError(f"POST /missions for {s}: {r.status_code} {r.text}")
    shown: dict[tuple[str, float, float], float] = {}  # (robot, x, y) -> first unix shown
    stop = threading.Event()
    ws = connect(base.replace("http", "ws", 1) + "/ws/telemetry", open_timeout=10)

    def listen() -> None:
        while not stop.is_set():
            try:
                frame = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            except Exception:
                return
            now = time.time()
            for line in str(frame).split("\n"):
                msg = json.loads(line)
                if msg.get("type") == "pose":
                    shown.setdefault((msg["robot_id"], msg["x"], msg["y"]), now)

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    time.sleep(5.0)  # every vehicle has taken its order and drives
    shown.clear()
    cpu0, t0 = _cpu_s(pid), time.monotonic()
    time.sleep(window_s)
    cpu1, t1 = _cpu_s(pid), time.monotonic()
    stop.set()
    thread.join(5)
    ws.close()
    http.close()
    with lock:
        latencies = [(when - said[key]) * 1000 for key, when in shown.items() if key in said]
    return {
        "vehicles": len(serials),
        "window_s": window_s,
        "poses_matched": len(latencies),
        "message_to_websocket_p50_ms": round(_pct(latencies, 50), 1),
        "message_to_websocket_p99_ms": round(_pct(latencies, 99), 1),
        "api_cpu_percent_of_one_core": round(100 * (cpu1 - cpu0) / (t1 - t0), 1),
    }
