"""Two robots through `ontime serve`, on the process pool or on a 2-node local Ray cluster.

`drive` runs the paper's scenario 4 on one robot and a mission of another kind (back and
forth at the far end of the floor, held up by a blocking obstacle) on a second, and
reports what the service said. Run as a script, this module starts the Ray cluster (a head
node and a second node), `ontime serve --workers-on ray` on it, places the second robot on
the second node's shard, removes that node while the robot runs, and prints the report as
JSON: test_ray_backend.py runs it inside a network namespace with loopback alone.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tests.service.conftest import wait_for
from tests.service.test_e2e import ServeProcess, scenario_body

SPEED = 1.0  # the relay's wall latency costs a robot its product with the speed
SCENARIO_ROBOT = "amr-4"
OTHER_ROBOT = "amr-b"
OTHER_START = {"x": 110.0, "y": 50.0, "theta": 0.0}
# [s] mission time of the other robot at which its node is removed: before its obstacle
KILL_AT_S = 40.0
HEAD_IP = "127.0.0.1"
SECOND_NODE_IP = "127.0.0.2"  # on loopback too


def other_mission() -> dict[str, Any]:
    """Back and forth between x = 110 and 150 m along y = 50 m, far from scenario 4's route;
    a person with a trolley blocks the way for 30 s at t = 100 s (it ends about 10 s late)."""
    ends = [(150.0, 50.0), (110.0, 50.0), (150.0, 50.0), (110.0, 50.0)]
    return {
        "robot_id": OTHER_ROBOT,
        "waypoints": [{"x": x, "y": y, "theta": 0.0, "duration_s": 40.0} for x, y in ends],
        "disturbances": [
            {"at_s": 100.0, "ahead_m": 3.0, "width_m": 8.0, "depth_m": 1.0, "lifetime_s": 30.0}
        ],
    }


def add_robots(srv: ServeProcess, other_first: bool) -> None:
    """The two robots; a new robot goes to the least loaded worker, so the first added runs
    on worker 0 and the second on worker 1."""
    robots = [
        {"id": SCENARIO_ROBOT, "pose": {"x": 0.0, "y": 0.0}},
        {"id": OTHER_ROBOT, "pose": OTHER_START},
    ]
    for body in reversed(robots) if other_first else robots:
        created = srv.http.post("/robots", json=body)
        assert created.status_code == 201, created.text


def drive(srv: ServeProcess, while_running: Callable[[], None] | None = None) -> dict[str, Any]:
    """Both missions to their end; `while_running` is called once the other robot's mission
    has run `KILL_AT_S` seconds. The missions' details, the worker_failed alerts (GET
    /alerts) and /healthz at the end.

    One telemetry stream for both robots, read all along: a stream left unread fills the
    client's queue, and its keepalive then closes it."""
    with srv.ws("/ws/telemetry") as tel:
        assert wait_for(tel, lambda m: True)["type"] == "snapshot"
        first = srv.http.post("/missions", json=scenario_body(4, SCENARIO_ROBOT))
        other = srv.http.post("/missions", json=other_mission())
        assert first.status_code == 201 and other.status_code == 201, (first.text, other.text)
        ids = {SCENARIO_ROBOT: first.json()["id"], OTHER_ROBOT: other.json()["id"]}
        pending = set(ids.values())
        health_before = None

        def step(msg: dict[str, Any]) -> bool:
            nonlocal health_before, while_running
            m = msg.get("mission") if msg["type"] == "mission" else None
            if m and m["status"] == "completed":
                pending.discard(m["id"])
            if (
                while_running is not None
                and msg["type"] == "pose"
                and msg.get("robot_id") == OTHER_ROBOT
                and (msg["t_s"] or 0) > KILL_AT_S
            ):
                health_before = srv.http.get("/healthz").json()
                while_running()
                while_running = None
            return not pending

        wait_for(tel, step, timeout_s=600)
    faults = srv.http.get("/alerts", params={"type": "worker_failed"}).json()
    return {
        "missions": {rid: srv.http.get(f"/missions/{mid}").json() for rid, mid in ids.items()},
        "faults": faults["alerts"],
        "health_before": health_before,
        "health_after": srv.http.get("/healthz").json(),
    }


def _ppid(pid: int) -> int:
    """The parent of process `pid` (Linux /proc)."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat.rsplit(")", 1)[1].split()[1])


def _wait_ready(srv: ServeProcess, timeout_s: float = 120.0) -> dict[str, Any]:
    """/healthz once every shard actor answered (has a pid): a bound, not a measurement."""
    deadline = time.monotonic() + timeout_s
    while True:
        health: dict[str, Any] = srv.http.get("/healthz").json()
        if all(w["pid"] is not None for w in health["workers"]):
            return health
        if time.monotonic() > deadline:
            raise RuntimeError(f"the shard actors never answered: {health}")
        time.sleep(0.2)  # the actors start in Ray's own time; nothing here to drive


def run_on_ray(db: Path) -> dict[str, Any]:
    """The Ray half of the test (see the module's docstring); call it inside a network
    namespace with loopback alone."""
    import ray
    from ray.cluster_utils import Cluster

    memory = 100 * 1024**2  # [B] each node's object store: records are small
    # the head has room for both shards, the second node for one: SPREAD puts one shard on
    # each, and the second node's shard comes back on the head once that node is gone. The
    # second node has an address of its own on loopback (127.0.0.2), as a second machine
    # would; `ontime serve`, a Ray driver, is told its own (--ray-node-ip), the head's, and
    # attaches to the head's raylet (it would go down with the second node's).
    cluster = Cluster(
        initialize_head=True,
        head_node_args={
            "num_cpus": 2,
            "resources": {"head": 1},
            "include_dashboard": False,
            "object_store_memory": memory,
        },
    )
    try:
        second = cluster.add_node(
            num_cpus=1,
            resources={"second": 1},
            object_store_memory=memory,
            node_ip_address=SECOND_NODE_IP,
        )
        cluster.wait_for_nodes()
        raylets = {
            "head": cluster.head_node.all_processes["raylet"][0].process.pid,
            "second": second.all_processes["raylet"][0].process.pid,
        }
        srv = ServeProcess(
            db,
            speed=SPEED,
            extra=[
                "--workers-on",
                "ray",
                "--ray-address",
                cluster.address,
                "--ray-node-ip",
                HEAD_IP,
            ],
        )
        try:
            health = _wait_ready(srv)
            node_of = {_ppid(w["pid"]): w["index"] for w in health["workers"]}
            on_second = node_of.get(raylets["second"])
            placement = {
                "workers": [
                    {"index": w["index"], "pid": w["pid"], "raylet": _ppid(w["pid"])}
                    for w in health["workers"]
                ],
                "raylets": raylets,
            }
            add_robots(srv, other_first=on_second == 0)

            def remove_second() -> None:
                cluster.remove_node(second, allow_graceful=False)

            report = drive(srv, remove_second)
            report["placement"] = placement
            report["restarted_raylet"] = [
                _ppid(w["pid"])
                if w["pid"] is not None and Path(f"/proc/{w['pid']}").exists()
                else None
                for w in report["health_after"]["workers"]
            ]
            report["serve_exit"] = srv.stop()
        finally:
            srv.stop()
    finally:
        ray.shutdown()
        cluster.shutdown()
    return report


if __name__ == "__main__":
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    with tempfile.TemporaryDirectory() as tmp:
        out = run_on_ray(Path(tmp) / "ray.db")
    json.dump(out, sys.stdout)
