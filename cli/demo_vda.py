"""`make demo-vda`: the demo's simulated robots beside three VDA 5050 vehicles over MQTT.

Starts Debian's mosquitto on a free loopback port, three virtual vehicles of vda-5050-lib
(tests/vda5050/agents.js, `make vda5050` installs them), `ontime serve --demo --speed 1
--map open --mqtt-url ...` on the API's default port with its dashboard, adds the vehicles
and sends each back and forth along its own lane, until Ctrl-C."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

from cli.benchmarks.service import _free_port, stop_server, wait_up
from cli.benchmarks.vda5050 import MOSQUITTO, PEER, _wait_port, launcher_config, vehicle_robot

PORT = 8000  # the API's, as `make demo`
LANE_Y = (-20.0, -24.0, -28.0)  # [m] each vehicle's lane, south of the demo's robots
LANE_X = (0.0, 60.0)  # [m] the two ends of every lane
LEG_S = 60.0  # [s] planned duration of a lane's run (60 m: 33 s at the vehicles' 1.8 m/s)


def main() -> int:
    node = shutil.which("node")
    if not MOSQUITTO.exists() or node is None or not (PEER / "node_modules").is_dir():
        print("make demo-vda needs mosquitto, node and `make vda5050`", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        port = _free_port()
        (folder / "mosquitto.conf").write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\n")
        procs: list[subprocess.Popen[bytes]] = []
        try:
            procs.append(subprocess.Popen([str(MOSQUITTO), "-c", str(folder / "mosquitto.conf")]))
            _wait_port(port)
            vehicles = [
                {
                    "serialNumber": f"agv-{i + 1}",
                    "x": LANE_X[0],
                    "y": y,
                    "theta": 0,
                    "mapId": "open",
                }
                for i, y in enumerate(LANE_Y)
            ]
            config = launcher_config(f"mqtt://127.0.0.1:{port}", vehicles)
            (folder / "vehicles.json").write_text(json.dumps(config))
            procs.append(
                subprocess.Popen(
                    [node, str(PEER / "agents.js"), str(folder / "vehicles.json")], cwd=PEER
                )
            )
            serve = subprocess.Popen(
                [sys.executable, "-m", "cli.main", "serve", "--demo", "--speed", "1",
                 "--map", "open", "--port", str(PORT), "--db", str(folder / "demo.db"),
                 "--mqtt-url", f"mqtt://127.0.0.1:{port}"]
            )  # fmt: skip
            procs.append(serve)
            _drive(vehicles, serve)
        except KeyboardInterrupt:
            pass
        finally:
            for proc in reversed(procs):
                stop_server(proc, 10.0)
    return 0


def _drive(vehicles: list[dict[str, Any]], serve: subprocess.Popen[bytes]) -> None:
    base = f"http://127.0.0.1:{PORT}"
    wait_up(base, serve)
    http = httpx.Client(base_url=base, timeout=30)
    for v in vehicles:
        http.post("/robots", json=vehicle_robot(str(v["serialNumber"]), v["x"], v["y"]))
    print(f"dashboard at http://127.0.0.1:{PORT}/dashboard/ (Ctrl-C stops)", flush=True)
    end = {str(v["serialNumber"]): 1 for v in vehicles}
    while True:
        for v in vehicles:
            serial = str(v["serialNumber"])
            robot = http.get(f"/robots/{serial}").json()
            if robot.get("mission_id") is None and robot["mode"] == "idle":
                wp = {"x": LANE_X[end[serial]], "y": v["y"], "theta": 0, "duration_s": LEG_S}
                if http.post("/missions", json={"robot_id": serial, "waypoints": [wp]}).is_success:
                    end[serial] = 1 - end[serial]
        time.sleep(2.0)


if __name__ == "__main__":
    sys.exit(main())
